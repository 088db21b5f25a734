/* The gpiod light and output line against a GPIO chip emulated at libgpiod's API: this executable
 * defines the libgpiod functions hal/gpiod/ calls, of the API the build uses (1.6 or 2.x, by
 * HAL_GPIOD_API from hal/hal.mk), so the dynamic linker binds the backends to them instead of
 * libgpiod.so (there is no chip and no gpio-sim module on a build machine).
 * The emulated chip keeps each line's physical level across release, as the kernel does, and
 * fails requests on demand. Checked: levels for active-high and active-low wiring, nothing held
 * after every failing init, the beam off after close, exit and a fatal signal, and
 * `phasecam light off` switching a beam a dead process left on; the output line's levels and
 * failures, beside the light on one chip, and serve's RS-485 driver enable on it (up around each
 * RTU answer). The real libgpiod's failure paths (no chip) are tests/test_hw_gpiod.c's. */
/* posix_openpt */
#define _GNU_SOURCE
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <errno.h>
#include <fcntl.h>
#include <gpiod.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <termios.h>
#include <sys/mman.h>
#include <unistd.h>
#include "commands.h"
#include "gpiod/gpiod_light.h"
#include "gpiod/gpiod_lines.h"
#include "gpiod/gpiod_output.h"
#include "testutil.h"

/* ---- the emulated chip: gpiochip0, label pinctrl-rp1, 54 lines (the Pi 5's header chip) ----
 * libgpiod 1.6's API (a struct gpiod_line per line) or 2.x's (a struct gpiod_line_request per
 * request, from settings, line and request config objects), the one the build uses; one line
 * struct serves both (v2: each request is of one line, the backends' way). */
#define NLINES 54
#if HAL_GPIOD_API == 2
#define FAKE_LINE gpiod_line_request
#else
#define FAKE_LINE gpiod_line
#endif
struct FAKE_LINE {
    unsigned offset;
    int requested, active_low;
    int level;            /* physical: 1 high */
    char consumer[32];    /* a kernel driver or another program holding it, or ours */
    int busy;             /* held by someone else: a request fails with EBUSY */
};
struct gpiod_chip {
    int open;             /* handles open on it (the light's and each output line's) */
    struct FAKE_LINE line[NLINES];
};
static struct gpiod_chip chip;
static int chips_opened, fail_request_at = -1, requests_made;
static int config_objects; /* v2: settings, configs and infos not yet freed */
static int beam_sets, fail_beam_set_at = -1; /* the n-th set of line 17 fails with EIO */
static int level_pipe = -1; /* each level set on line level_line written as one byte, '0' or '1' */
static unsigned level_line = 17;

static struct gpiod_chip *open_chip(void)
{
    chip.open++;
    chips_opened++;
    for (unsigned i = 0; i < NLINES; i++)
        chip.line[i].offset = i;
    return &chip;
}

void gpiod_chip_close(struct gpiod_chip *c)
{
    assert_ptr_equal(c, &chip);
    assert_true(chip.open > 0);
    if (--chip.open == 0)
        for (unsigned i = 0; i < NLINES; i++)
            assert_false(chip.line[i].requested); /* the backends release before they close */
    chips_opened--;
}

static void set_level(struct FAKE_LINE *l, int level)
{
    l->level = level;
    if (l->offset == level_line && level_pipe >= 0) {
        char b = level ? '1' : '0';
        if (write(level_pipe, &b, 1) != 1)
            _exit(99);
    }
}

static int request_line(struct FAKE_LINE *l, const char *consumer, int active_low, int value)
{
    requests_made++;
    if (l->busy || l->requested || requests_made == fail_request_at) {
        errno = EBUSY;
        return -1;
    }
    l->requested = 1;
    l->active_low = active_low;
    snprintf(l->consumer, sizeof l->consumer, "%s", consumer);
    set_level(l, (value != 0) != l->active_low);
    return 0;
}

static int set_line(struct FAKE_LINE *l, int value)
{
    if (!l->requested) {
        errno = EPERM;
        return -1;
    }
    if (l->offset == 17 && ++beam_sets == fail_beam_set_at) {
        errno = EIO;
        return -1;
    }
    set_level(l, (value != 0) != l->active_low);
    return 0;
}

static int get_line(struct FAKE_LINE *l)
{
    if (!l->requested) {
        errno = EPERM;
        return -1;
    }
    return l->level != l->active_low;
}

static void release_line(struct FAKE_LINE *l)
{
    assert_true(l->requested);
    l->requested = 0; /* the level stays, as a released output's does */
    l->consumer[0] = '\0';
}

#if HAL_GPIOD_API == 1
struct gpiod_chip *gpiod_chip_open_lookup(const char *descr)
{
    if (strcmp(descr, "gpiochip0") && strcmp(descr, "/dev/gpiochip0") && strcmp(descr, "0") &&
        strcmp(descr, "pinctrl-rp1")) {
        errno = ENOENT;
        return NULL;
    }
    return open_chip();
}

const char *gpiod_chip_label(struct gpiod_chip *c) { (void)c; return "pinctrl-rp1"; }
unsigned int gpiod_chip_num_lines(struct gpiod_chip *c) { (void)c; return NLINES; }

struct gpiod_line *gpiod_chip_get_line(struct gpiod_chip *c, unsigned int offset)
{
    assert_true(c->open);
    if (offset >= NLINES) {
        errno = EINVAL;
        return NULL;
    }
    return &c->line[offset];
}

int gpiod_line_request_output_flags(struct gpiod_line *l, const char *consumer, int flags,
                                    int default_val)
{
    return request_line(l, consumer, (flags & GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW) != 0,
                        default_val);
}

int gpiod_line_request_output(struct gpiod_line *l, const char *consumer, int default_val)
{
    return gpiod_line_request_output_flags(l, consumer, 0, default_val);
}

bool gpiod_line_is_used(struct gpiod_line *l) { return l->busy || l->requested; }
const char *gpiod_line_consumer(struct gpiod_line *l) { return l->busy || l->requested ? l->consumer : NULL; }
int gpiod_line_set_value(struct gpiod_line *l, int value) { return set_line(l, value); }
int gpiod_line_get_value(struct gpiod_line *l) { return get_line(l); }
void gpiod_line_release(struct gpiod_line *l) { release_line(l); }

#else /* libgpiod 2.x: chips by path only (gpiod_lines.c looks names, numbers, labels up) */
struct gpiod_chip *gpiod_chip_open(const char *path)
{
    const char *base = strrchr(path, '/');
    if (!base || strcmp(base + 1, "gpiochip0")) {
        errno = ENOENT;
        return NULL;
    }
    return open_chip();
}

struct gpiod_chip_info { int unused; };
struct gpiod_line_info { struct gpiod_line_request *line; };
struct gpiod_line_settings { int output, value; bool active_low; };
struct gpiod_line_config { int n; unsigned offset; struct gpiod_line_settings s; };
struct gpiod_request_config { char consumer[32]; };
static struct gpiod_chip_info the_chip_info;
static struct gpiod_line_info the_line_info;
static struct gpiod_line_settings the_settings;
static struct gpiod_line_config the_line_config;
static struct gpiod_request_config the_request_config;

struct gpiod_chip_info *gpiod_chip_get_info(struct gpiod_chip *c)
{
    assert_true(c->open);
    config_objects++;
    return &the_chip_info;
}
void gpiod_chip_info_free(struct gpiod_chip_info *i) { assert_ptr_equal(i, &the_chip_info); config_objects--; }
const char *gpiod_chip_info_get_label(struct gpiod_chip_info *i) { (void)i; return "pinctrl-rp1"; }
size_t gpiod_chip_info_get_num_lines(struct gpiod_chip_info *i) { (void)i; return NLINES; }

struct gpiod_line_info *gpiod_chip_get_line_info(struct gpiod_chip *c, unsigned int offset)
{
    assert_true(c->open);
    if (offset >= NLINES) {
        errno = EINVAL;
        return NULL;
    }
    config_objects++;
    the_line_info.line = &c->line[offset];
    return &the_line_info;
}
void gpiod_line_info_free(struct gpiod_line_info *i) { assert_ptr_equal(i, &the_line_info); config_objects--; }
bool gpiod_line_info_is_used(struct gpiod_line_info *i) { return i->line->busy || i->line->requested; }
const char *gpiod_line_info_get_consumer(struct gpiod_line_info *i)
{
    return gpiod_line_info_is_used(i) ? i->line->consumer : NULL;
}

struct gpiod_line_settings *gpiod_line_settings_new(void)
{
    config_objects++;
    memset(&the_settings, 0, sizeof the_settings);
    return &the_settings;
}
void gpiod_line_settings_free(struct gpiod_line_settings *s) { assert_ptr_equal(s, &the_settings); config_objects--; }
int gpiod_line_settings_set_direction(struct gpiod_line_settings *s, enum gpiod_line_direction d)
{
    s->output = d == GPIOD_LINE_DIRECTION_OUTPUT;
    return 0;
}
void gpiod_line_settings_set_active_low(struct gpiod_line_settings *s, bool active_low) { s->active_low = active_low; }
int gpiod_line_settings_set_output_value(struct gpiod_line_settings *s, enum gpiod_line_value v)
{
    s->value = v == GPIOD_LINE_VALUE_ACTIVE;
    return 0;
}

struct gpiod_line_config *gpiod_line_config_new(void)
{
    config_objects++;
    memset(&the_line_config, 0, sizeof the_line_config);
    return &the_line_config;
}
void gpiod_line_config_free(struct gpiod_line_config *c) { assert_ptr_equal(c, &the_line_config); config_objects--; }
int gpiod_line_config_add_line_settings(struct gpiod_line_config *c, const unsigned int *offsets,
                                        size_t num_offsets, struct gpiod_line_settings *s)
{
    assert_int_equal(num_offsets, 1);
    if (offsets[0] >= NLINES) {
        errno = EINVAL;
        return -1;
    }
    c->n = 1;
    c->offset = offsets[0];
    c->s = *s; /* copied, as libgpiod does */
    return 0;
}

struct gpiod_request_config *gpiod_request_config_new(void)
{
    config_objects++;
    memset(&the_request_config, 0, sizeof the_request_config);
    return &the_request_config;
}
void gpiod_request_config_free(struct gpiod_request_config *c) { assert_ptr_equal(c, &the_request_config); config_objects--; }
void gpiod_request_config_set_consumer(struct gpiod_request_config *c, const char *consumer)
{
    snprintf(c->consumer, sizeof c->consumer, "%s", consumer ? consumer : "");
}

struct gpiod_line_request *gpiod_chip_request_lines(struct gpiod_chip *c,
                                                    struct gpiod_request_config *rc,
                                                    struct gpiod_line_config *lc)
{
    assert_true(c->open);
    assert_int_equal(lc->n, 1);
    assert_true(lc->s.output);
    struct gpiod_line_request *l = &c->line[lc->offset];
    if (request_line(l, rc ? rc->consumer : "?", lc->s.active_low, lc->s.value) != 0)
        return NULL;
    return l;
}

void gpiod_line_request_release(struct gpiod_line_request *r) { release_line(r); }
int gpiod_line_request_set_value(struct gpiod_line_request *r, unsigned int offset,
                                 enum gpiod_line_value v)
{
    assert_int_equal(offset, r->offset);
    return set_line(r, v == GPIOD_LINE_VALUE_ACTIVE);
}
enum gpiod_line_value gpiod_line_request_get_value(struct gpiod_line_request *r, unsigned int offset)
{
    assert_int_equal(offset, r->offset);
    int v = get_line(r);
    return v < 0 ? GPIOD_LINE_VALUE_ERROR : v ? GPIOD_LINE_VALUE_ACTIVE : GPIOD_LINE_VALUE_INACTIVE;
}
#endif

/* ---- helpers ---- */
static int held(void)
{
    int n = 0;
    for (unsigned i = 0; i < NLINES; i++)
        n += chip.line[i].requested;
    return n + chips_opened + config_objects;
}

static void reset_chip(void)
{
    memset(&chip, 0, sizeof chip);
    level_line = 17;
    chips_opened = 0;
    config_objects = 0;
    fail_request_at = -1;
    requests_made = 0;
    beam_sets = 0;
    fail_beam_set_at = -1;
}

static struct hal_gpiod_config pi5(int active_low)
{
    return (struct hal_gpiod_config){"pinctrl-rp1", 17, active_low, 27, 22, NULL};
}

static void test_levels_active_high(void **state)
{
    (void)state;
    reset_chip();
    struct hal_light light = {0};
    struct hal_gpiod_config c = pi5(0);
    char err[512];
    assert_int_equal(hal_gpiod_light_init(&light, &c, err, sizeof err), 0);
    assert_string_equal(light.name, "pinctrl-rp1");
    assert_int_equal(held(), 4); /* chip and three lines */
    assert_string_equal(chip.line[17].consumer, "phasecam");
    assert_int_equal(chip.line[17].level, 0); /* requested off */
    assert_int_equal(chip.line[27].level, 0); /* trigger held inactive */
    assert_int_equal(chip.line[22].level, 1); /* status LED on while held */
    int on = -1;
    assert_int_equal(hal_light_get(&light, &on), 0);
    assert_int_equal(on, 0);
    assert_int_equal(hal_light_set(&light, 1), 0);
    assert_int_equal(chip.line[17].level, 1);
    assert_int_equal(hal_light_get(&light, &on), 0);
    assert_int_equal(on, 1);
    /* a second instance is refused and leaves the first alone */
    struct hal_light other = {0};
    assert_int_equal(hal_gpiod_light_init(&other, &c, err, sizeof err), -EBUSY);
    assert_string_equal(err, "gpiod: the lines are already held in this process");
    assert_int_equal(chip.line[17].level, 1);
    hal_light_close(&light); /* with the beam on: forced off */
    assert_int_equal(chip.line[17].level, 0);
    assert_int_equal(chip.line[22].level, 0);
    assert_int_equal(held(), 0);
    assert_int_equal(hal_light_set(&light, 1), -ENODEV); /* closed */
    hal_light_close(&light);                              /* twice is harmless */
}

static void test_levels_active_low(void **state)
{
    (void)state;
    reset_chip();
    struct hal_light light = {0};
    struct hal_gpiod_config c = pi5(1);
    c.trigger_line = c.status_led_line = HAL_GPIOD_NO_LINE;
    char err[512];
    assert_int_equal(hal_gpiod_light_init(&light, &c, err, sizeof err), 0);
    assert_int_equal(held(), 2);
    assert_int_equal(chip.line[17].level, 1); /* off is high */
    assert_int_equal(hal_light_set(&light, 1), 0);
    assert_int_equal(chip.line[17].level, 0);
    int on = -1;
    assert_int_equal(hal_light_get(&light, &on), 0);
    assert_int_equal(on, 1);
    hal_light_close(&light);
    assert_int_equal(chip.line[17].level, 1);
    assert_int_equal(held(), 0);
}

/* Every way init can fail after the chip opened: the message names chip and line, nothing
 * stays held, the beam (when it was requested) is off, and the next init works. */
static void test_every_failing_init_releases(void **state)
{
    (void)state;
    char err[512];
    struct {
        int32_t beam, trigger, led;
        int fail_at, busy; /* the n-th request fails; a line a kernel driver holds */
        int rc;
        const char *msg;
    } cases[] = {
        {60, 27, 22, -1, -1, -EINVAL,
         "gpio chip 'pinctrl-rp1' (pinctrl-rp1): beam_line = 60 does not exist, expected a line "
         "offset 0 to 53"},
        {17, 54, 22, -1, -1, -EINVAL,
         "gpio chip 'pinctrl-rp1' (pinctrl-rp1): trigger_line = 54 does not exist, expected a "
         "line offset 0 to 53"},
        {17, 27, 99, -1, -1, -EINVAL,
         "gpio chip 'pinctrl-rp1' (pinctrl-rp1): status_led_line = 99 does not exist, expected a "
         "line offset 0 to 53"},
        {17, 27, 22, -1, 17, -EBUSY,
         "gpio chip 'pinctrl-rp1': beam_line = 17: cannot request it as an output: Device or "
         "resource busy (held by 'spi0')"},
        {17, 27, 22, -1, 27, -EBUSY,
         "gpio chip 'pinctrl-rp1': trigger_line = 27: cannot request it as an output: Device or "
         "resource busy (held by 'spi0')"},
        {17, 27, 22, 3, -1, -EBUSY,
         "gpio chip 'pinctrl-rp1': status_led_line = 22: cannot request it as an output: Device "
         "or resource busy"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        reset_chip();
        chip.line[17].level = 1; /* as a crashed run left it */
        fail_request_at = cases[i].fail_at;
        if (cases[i].busy >= 0) {
            chip.line[cases[i].busy].busy = 1;
            snprintf(chip.line[cases[i].busy].consumer, sizeof chip.line[0].consumer, "spi0");
        }
        struct hal_light light = {0};
        struct hal_gpiod_config c = {"pinctrl-rp1", cases[i].beam, 0, cases[i].trigger,
                                     cases[i].led, NULL};
        int rc = hal_gpiod_light_init(&light, &c, err, sizeof err);
        if (rc != cases[i].rc || strcmp(err, cases[i].msg))
            fail_msg("case %zu: rc %d '%s'", i, rc, err);
        assert_null(light.api);
        assert_int_equal(held(), 0);
        if (cases[i].beam == 17 && cases[i].busy != 17)
            assert_int_equal(chip.line[17].level, 0); /* requested off, left off */
        /* nothing was left held: the same chip opens now */
        chip.line[27].busy = chip.line[17].busy = 0;
        fail_request_at = -1;
        c = pi5(0);
        assert_int_equal(hal_gpiod_light_init(&light, &c, err, sizeof err), 0);
        hal_light_close(&light);
        assert_int_equal(held(), 0);
    }
}

/* A process that exits, or dies of a signal, with the beam on leaves it off: the signals that end
 * a process by default and the faults (SIGSEGV, SIGBUS, SIGFPE, SIGILL: raised, and SIGSEGV also
 * from a real invalid write, which recurs after the handler returns). */
#define REAL_SEGFAULT (-1)
static void test_exit_and_signal_leave_the_beam_off(void **state)
{
    (void)state;
    const int sigs[] = {0 /* exit() */, SIGTERM, SIGINT, SIGHUP, SIGQUIT, SIGABRT,
                        SIGSEGV, SIGBUS, SIGFPE, SIGILL, REAL_SEGFAULT};
    for (size_t i = 0; i < sizeof sigs / sizeof sigs[0]; i++) {
        reset_chip();
        int fds[2];
        assert_int_equal(pipe(fds), 0);
        fflush(NULL);
        pid_t pid = fork();
        assert_true(pid >= 0);
        if (pid == 0) {
            close(fds[0]);
            level_pipe = fds[1];
            struct rlimit no_core = {0, 0};
            setrlimit(RLIMIT_CORE, &no_core);
            struct hal_light light = {0};
            struct hal_gpiod_config c = pi5(0);
            char err[512];
            for (size_t k = 1; k < sizeof sigs / sizeof sigs[0]; k++)
                if (sigs[k] > 0)
                    signal(sigs[k], SIG_DFL);
            if (hal_gpiod_light_init(&light, &c, err, sizeof err) || hal_light_set(&light, 1))
                _exit(98);
            if (sigs[i] == REAL_SEGFAULT) {
                /* a page no access is allowed to (not NULL: UBSan would stop a null store first) */
                volatile int *nowhere = mmap(NULL, 4096, PROT_NONE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
                if (nowhere == MAP_FAILED)
                    _exit(97);
                *nowhere = 1;
            } else if (sigs[i]) {
                raise(sigs[i]);
            }
            exit(0);
        }
        close(fds[1]);
        char levels[16] = "";
        ssize_t got = 0, r;
        while ((r = read(fds[0], levels + got, sizeof levels - 1 - (size_t)got)) > 0)
            got += r;
        close(fds[0]);
        levels[got > 0 ? got : 0] = '\0';
        int status = 0;
        assert_int_equal(waitpid(pid, &status, 0), pid);
        int want = sigs[i] == REAL_SEGFAULT ? SIGSEGV : sigs[i];
        if (want) {
            if (!WIFSIGNALED(status) || WTERMSIG(status) != want) /* it still died of it */
                fail_msg("case %zu: status %#x, expected death by signal %d", i, status, want);
        } else {
            assert_true(WIFEXITED(status));
            assert_int_equal(WEXITSTATUS(status), 0);
        }
        /* requested off, switched on, switched off on the way out */
        if (strcmp(levels, "010"))
            fail_msg("case %zu (signal %d): beam levels '%s', expected 010", i, want, levels);
    }
    /* a handler the program has is left alone (serve installs its own after opening) */
    reset_chip();
    struct sigaction mine = {0}, now;
    mine.sa_handler = SIG_IGN;
    sigaction(SIGHUP, &mine, NULL);
    struct hal_light light = {0};
    struct hal_gpiod_config c = pi5(0);
    char err[512];
    assert_int_equal(hal_gpiod_light_init(&light, &c, err, sizeof err), 0);
    sigaction(SIGHUP, NULL, &now);
    assert_true(now.sa_handler == SIG_IGN);
    sigaction(SIGTERM, NULL, &now);
    assert_true(now.sa_handler != SIG_DFL); /* guarded while held */
    hal_light_close(&light);
    sigaction(SIGTERM, NULL, &now);
    assert_true(now.sa_handler == SIG_DFL); /* and given back */
    signal(SIGHUP, SIG_DFL);
}

static char dir[64];
static void write_file(const char *name, const char *text)
{
    char path[256];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *fp = fopen(path, "w");
    assert_non_null(fp);
    fputs(text, fp);
    fclose(fp);
}

/* The ExecStopPost of board/phasecam.service: a beam left on by a dead process is switched off. */
static void test_light_off_command(void **state)
{
    (void)state;
    reset_chip();
    char board[128], outs[1024], errs[1024];
    snprintf(board, sizeof board, "%s/b.conf", dir);
    write_file("b.conf", "name = t\ncamera = libcamera\nlight = gpiod\nclock = system\n"
                         "sensor_width_px = 4056\nsensor_height_px = 3040\nbit_depth = 12\n"
                         "depth_mm = 50\npixel_mm = 0.025\ngpio_chip = pinctrl-rp1\n"
                         "beam_line = 17\nbeam_active_low = 1\nstatus_led_line = 22\n");
    chip.line[17].level = 0; /* active low: on */
    char *const argv[] = {"phasecam", "light", "off", "--board", board, NULL};
    assert_int_equal(tu_fw_main_out(argv, outs, errs, sizeof outs), 0);
    assert_string_equal(outs, "light off: pinctrl-rp1 line 17 switched off and released\n");
    assert_string_equal(errs, "");
    assert_int_equal(chip.line[17].level, 1);
    assert_int_equal(held(), 0);
    /* the line is held elsewhere: said so, exit 1 (a device failure) */
    chip.line[17].busy = 1;
    snprintf(chip.line[17].consumer, sizeof chip.line[17].consumer, "phasecam");
    assert_int_equal(tu_fw_main_out(argv, outs, errs, sizeof outs), 1);
    assert_string_equal(errs, "phasecam: gpio chip 'pinctrl-rp1': beam_line = 17: cannot request "
                              "it as an output: Device or resource busy (held by 'phasecam')\n");
    chip.line[17].busy = 0;
    /* usage */
    char *const bad[] = {"phasecam", "light", "on", "--board", board, NULL};
    assert_int_equal(tu_fw_main_out(bad, outs, errs, sizeof outs), 2);
    assert_string_equal(errs, "phasecam light: 'on', expected off\n");
    char *const nob[] = {"phasecam", "light", "off", NULL};
    assert_int_equal(tu_fw_main_out(nob, outs, errs, sizeof outs), 2);
    assert_string_equal(errs, "phasecam light off: expected --board B.conf and nothing else\n");
    /* a board whose light has no beam to switch */
    char *const sim[] = {"phasecam", "light", "off", "--board=board/sim.conf", NULL};
    assert_int_equal(tu_fw_main_out(sim, outs, errs, sizeof outs), 0);
    assert_string_equal(outs, "light off: light = sim has no beam line to switch\n");
    assert_int_equal(held(), 0);
}

/* A run through the whole firmware that fails mid-way (the recording disagrees with the light):
 * the beam ends off and every line is released. */
static void test_run_that_fails_leaves_the_beam_off(void **state)
{
    (void)state;
    reset_chip();
    char path[256];
    snprintf(path, sizeof path, "%s/f.pgm", dir);
    FILE *fp = fopen(path, "wb");
    assert_non_null(fp);
    fputs("P5 4 4 255\n", fp);
    for (int i = 0; i < 16; i++)
        fputc(i, fp);
    fclose(fp);
    /* the second capture is the frame, with the light on; the recording says off */
    write_file("index.txt", "f.pgm off 1000\nf.pgm off 1000\n");
    char text[512], board[128], outs[2048], errs[2048];
    snprintf(text, sizeof text, "name = t\ncamera = replay\ncamera_id = %s\nlight = gpiod\n"
             "clock = system\nsensor_width_px = 4\nsensor_height_px = 4\nbit_depth = 8\n"
             "depth_mm = 50\npixel_mm = 0.05\nexposure_us = 1000\ngpio_chip = gpiochip0\n"
             "beam_line = 17\ntrigger_line = 27\n", dir);
    write_file("r.conf", text);
    snprintf(board, sizeof board, "%s/r.conf", dir);
    char *const argv[] = {"phasecam", "run", "--board", board, "--out", dir, NULL};
    assert_int_equal(tu_fw_main_out(argv, outs, errs, sizeof outs), 1);
    assert_non_null(strstr(errs, "camera 'replay': capture of the frame (light on) failed"));
    assert_int_equal(chip.line[17].level, 0);
    assert_int_equal(held(), 0);
    /* and with a recording that agrees, the same board measures (4x4: no beam found, but the
     * devices did their part) and ends with the beam off */
    write_file("index.txt", "f.pgm off 1000\nf.pgm on 1000\n");
    tu_fw_main_out(argv, outs, errs, sizeof outs);
    assert_null(strstr(errs, "capture"));
    assert_int_equal(chip.line[17].level, 0);
    assert_int_equal(held(), 0);
}

/* A recording of the simulated bench (400x300, HG 0.9) and a board replaying it with the
 * beam on line 17; the board's path into board. */
static void recorded_board(char *board, size_t n)
{
    char scene[128], outs[2048], errs[2048];
    write_file("small.scene", "medium = hg 0.9\nsensor_width_px = 400\nsensor_height_px = 300\n"
                              "exposure_us = 1000\n");
    snprintf(scene, sizeof scene, "%s/small.scene", dir);
    char *const sim[] = {"phasecam", "simulate", "--scene", scene, "--out", dir, NULL};
    if (tu_fw_main_out(sim, outs, errs, sizeof outs) != 0)
        fail_msg("simulate: %s", errs);
    write_file("index.txt", "dark.pgm off file\nframe.pgm on file\n");
    char text[512];
    snprintf(text, sizeof text, "name = t\ncamera = replay\ncamera_id = %s\nlight = gpiod\n"
             "clock = system\nsensor_width_px = 400\nsensor_height_px = 300\nbit_depth = 12\n"
             "depth_mm = 50\npixel_mm = 0.05\nexposure_us = 1000\ngpio_chip = gpiochip0\n"
             "beam_line = 17\n", dir);
    write_file("rec.conf", text);
    snprintf(board, n, "%s/rec.conf", dir);
}

/* The beam's switch-off fails after a run that measured: exit 1, said with the beam's risk
 * (not 0 and silence); and serve refuses to start when it cannot switch the beam off. */
static void test_failed_switch_off_is_reported(void **state)
{
    (void)state;
    reset_chip();
    char board[128], outs[4096], errs[4096];
    recorded_board(board, sizeof board);
    char out_dir[128];
    snprintf(out_dir, sizeof out_dir, "%s/out", dir);
    char *const argv[] = {"phasecam", "run", "--board", board, "--out", out_dir, NULL};
    if (tu_fw_main_out(argv, outs, errs, sizeof outs) != 0) /* the recording measures */
        fail_msg("run: %s", errs);
    assert_int_equal(beam_sets, 5); /* off, on, off for the pair; the last off; at close */
    reset_chip();
    fail_beam_set_at = 4;
    int code = tu_fw_main_out(argv, outs, errs, sizeof outs);
    if (code != 1 || !strstr(errs, "light 'gpiochip0': cannot switch off after the measurement: "
                             "Input/output error (-5); the beam may be on"))
        fail_msg("run with the last switch-off failing: exit %d, '%s'", code, errs);
    assert_int_equal(chip.line[17].level, 0); /* closing forced it off */
    assert_int_equal(held(), 0);
    /* serve: the first switch-off, at start, fails (a child: a serve that started would stay) */
    reset_chip();
    fail_beam_set_at = 1;
    char log[160];
    snprintf(log, sizeof log, "%s/serve.log", dir);
    fflush(NULL);
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        alarm(10);
        FILE *out = fopen("/dev/null", "w"), *e = fopen(log, "w");
        if (!out || !e)
            _exit(97);
        char *const sv[] = {"phasecam", "serve", "--board", board, "--listen", "127.0.0.1:0", NULL};
        int c = fw_main(6, sv, out, e);
        fclose(e);
        _exit(c);
    }
    int st = 0;
    assert_int_equal(waitpid(pid, &st, 0), pid);
    tu_slurp(log, errs, sizeof errs);
    if (!WIFEXITED(st) || WEXITSTATUS(st) != 1 ||
        !strstr(errs, "light 'gpiochip0': cannot switch off at start: Input/output error (-5); "
                      "the beam may be on"))
        fail_msg("serve with the switch-off failing: status %d, '%s'", st, errs);
}

/* ---- the output line (gpiod_output.h): serve's RS-485 driver enable ---- */
#define DE_SOURCE "--rtu-de gpio:CHIP:LINE"
static struct hal_gpiod_output_config de_line(const char *chip, uint32_t line, int idle)
{
    return (struct hal_gpiod_output_config){chip, line, idle, "RS-485 driver enable", DE_SOURCE,
                                            "phasecam-rs485-de"};
}

static void test_output_levels(void **state)
{
    (void)state;
    reset_chip();
    struct hal_gpiod_output o;
    struct hal_gpiod_output_config c = de_line("pinctrl-rp1", 5, 0);
    char err[512];
    chip.line[5].level = 1; /* as a crashed run left it */
    assert_int_equal(hal_gpiod_output_open(&o, &c, err, sizeof err), 0);
    assert_int_equal(held(), 2); /* chip and line */
    assert_string_equal(chip.line[5].consumer, "phasecam-rs485-de");
    assert_int_equal(chip.line[5].level, 0); /* requested at its idle value */
    assert_int_equal(hal_gpiod_output_set(&o, 1), 0);
    assert_int_equal(chip.line[5].level, 1);
    assert_int_equal(hal_gpiod_output_set(&o, 0), 0);
    assert_int_equal(chip.line[5].level, 0);
    assert_int_equal(hal_gpiod_output_set(&o, 7), 0); /* any non-zero is 1 */
    assert_int_equal(chip.line[5].level, 1);
    hal_gpiod_output_close(&o); /* left at 1: back to idle, then released */
    assert_int_equal(chip.line[5].level, 0);
    assert_int_equal(held(), 0);
    assert_int_equal(hal_gpiod_output_set(&o, 1), -ENODEV);
    hal_gpiod_output_close(&o); /* twice is harmless */
    /* idle high */
    c = de_line("gpiochip0", 6, 1);
    assert_int_equal(hal_gpiod_output_open(&o, &c, err, sizeof err), 0);
    assert_int_equal(chip.line[6].level, 1);
    assert_int_equal(hal_gpiod_output_set(&o, 0), 0);
    assert_int_equal(chip.line[6].level, 0);
    hal_gpiod_output_close(&o);
    assert_int_equal(chip.line[6].level, 1);
    assert_int_equal(held(), 0);
}

/* Every way open can fail: the message names the job, chip and line, nothing stays held, the
 * next open works. */
static void test_output_failures(void **state)
{
    (void)state;
    char err[512];
    struct {
        const char *chip;
        uint32_t line;
        int fail_at, busy;
        int rc;
        const char *msg;
    } cases[] = {
        {"pinctrl-rp1", 54, -1, -1, -EINVAL,
         "RS-485 driver enable: gpio chip 'pinctrl-rp1' (pinctrl-rp1): line 54 does not exist, "
         "expected a line offset 0 to 53 in " DE_SOURCE},
        {"gpiochip0", 5, -1, 5, -EBUSY,
         "RS-485 driver enable: gpio chip 'gpiochip0': line 5: cannot request it as an output: "
         "Device or resource busy (held by 'spi0'), expected a line no driver or program holds"},
        {"gpiochip0", 5, 1, -1, -EBUSY,
         "RS-485 driver enable: gpio chip 'gpiochip0': line 5: cannot request it as an output: "
         "Device or resource busy, expected a line no driver or program holds"},
        {"gpiochip9", 5, -1, -1, -ENOENT,
         "RS-485 driver enable: gpio chip 'gpiochip9' (line 5): cannot open it: No such file or "
         "directory; GPIO chips here: gpiochip0, expected one of them"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        reset_chip();
        fail_request_at = cases[i].fail_at;
        if (cases[i].busy >= 0) {
            chip.line[cases[i].busy].busy = 1;
            snprintf(chip.line[cases[i].busy].consumer, sizeof chip.line[0].consumer, "spi0");
        }
        struct hal_gpiod_output o;
        struct hal_gpiod_output_config c = de_line(cases[i].chip, cases[i].line, 0);
        int rc = hal_gpiod_output_open(&o, &c, err, sizeof err);
        if (rc != cases[i].rc || strncmp(err, cases[i].msg, strlen(cases[i].msg)))
            fail_msg("case %zu: rc %d '%s'", i, rc, err);
        assert_null(o.chip);
        assert_int_equal(held(), 0);
        assert_int_equal(hal_gpiod_output_set(&o, 1), -ENODEV);
        chip.line[5].busy = 0;
        fail_request_at = -1;
        c = de_line("gpiochip0", 5, 0);
        assert_int_equal(hal_gpiod_output_open(&o, &c, err, sizeof err), 0);
        hal_gpiod_output_close(&o);
        assert_int_equal(held(), 0);
    }
}

/* On the light's chip: both held at once, each switching its own line; the beam's line is
 * refused, said whose it is. */
static void test_output_beside_the_light(void **state)
{
    (void)state;
    reset_chip();
    struct hal_light light = {0};
    struct hal_gpiod_config lc = pi5(0);
    char err[512];
    assert_int_equal(hal_gpiod_light_init(&light, &lc, err, sizeof err), 0);
    struct hal_gpiod_output o;
    struct hal_gpiod_output_config c = de_line("pinctrl-rp1", 17, 0);
    assert_int_equal(hal_gpiod_output_open(&o, &c, err, sizeof err), -EBUSY);
    assert_string_equal(err, "RS-485 driver enable: gpio chip 'pinctrl-rp1': line 17: cannot "
                             "request it as an output: Device or resource busy (held by "
                             "'phasecam'), expected a line no driver or program holds");
    assert_int_equal(held(), 4);
    c = de_line("pinctrl-rp1", 5, 0);
    assert_int_equal(hal_gpiod_output_open(&o, &c, err, sizeof err), 0);
    assert_int_equal(held(), 6); /* two chip handles, four lines */
    assert_int_equal(hal_light_set(&light, 1), 0);
    assert_int_equal(hal_gpiod_output_set(&o, 1), 0);
    assert_true(chip.line[17].level == 1 && chip.line[5].level == 1);
    hal_light_close(&light);
    assert_int_equal(chip.line[17].level, 0);
    assert_int_equal(chip.line[5].level, 1); /* not the light's */
    assert_int_equal(hal_gpiod_output_set(&o, 0), 0);
    assert_int_equal(chip.line[5].level, 0);
    assert_int_equal(held(), 2);
    hal_gpiod_output_close(&o);
    assert_int_equal(held(), 0);
}


/* Reads fd (non-blocking) into buf[*have..] until it holds `until` (NULL: end of file) or
 * timeout_ms passes; 1 if it did. */
static int read_until(int fd, char *buf, size_t cap, size_t *have, const char *until,
                      int timeout_ms)
{
    for (int t = 0; t < timeout_ms; t++) {
        buf[*have] = '\0';
        if (until && strstr(buf, until))
            return 1;
        struct pollfd p = {fd, POLLIN, 0};
        if (poll(&p, 1, 1) <= 0)
            continue;
        ssize_t r = read(fd, buf + *have, cap - 1 - *have);
        if (r == 0 && !until)
            return 1;
        if (r > 0)
            *have += (size_t)r;
    }
    buf[*have] = '\0';
    return until && strstr(buf, until) != NULL;
}

/* A recorded camera and the gpiod light (beam 17, trigger 27 on gpiochip0): dir/s.conf. */
static void write_serve_board(char *board, size_t n)
{
    char path[256], text[512];
    snprintf(path, sizeof path, "%s/f.pgm", dir);
    FILE *fp = fopen(path, "wb");
    assert_non_null(fp);
    fputs("P5 4 4 255\n", fp);
    for (int i = 0; i < 16; i++)
        fputc(i, fp);
    fclose(fp);
    write_file("index.txt", "f.pgm off 1000\nf.pgm on 1000\n");
    snprintf(text, sizeof text, "name = t\ncamera = replay\ncamera_id = %s\nlight = gpiod\n"
             "clock = system\nsensor_width_px = 4\nsensor_height_px = 4\nbit_depth = 8\n"
             "depth_mm = 50\npixel_mm = 0.05\nexposure_us = 1000\ngpio_chip = gpiochip0\n"
             "beam_line = 17\ntrigger_line = 27\n", dir);
    write_file("s.conf", text);
    snprintf(board, n, "%s/s.conf", dir);
}

/* serve --rtu-de gpio:5 with the gpiod light on the same chip: the firmware requests the line low
 * (receive), the server raises it before each RTU answer is written and drops it after, the
 * line is back at receive and released when serve stops. */
static void test_serve_switches_the_de_line(void **state)
{
    (void)state;
    reset_chip();
    char board[128], log[128];
    write_serve_board(board, sizeof board);
    snprintf(log, sizeof log, "%s/serve.log", dir);

    int master = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
    assert_true(master >= 0);
    assert_int_equal(grantpt(master), 0);
    assert_int_equal(unlockpt(master), 0);
    struct termios t;
    assert_int_equal(tcgetattr(master, &t), 0);
    cfmakeraw(&t);
    assert_int_equal(tcsetattr(master, TCSANOW, &t), 0);
    char tty[64];
    snprintf(tty, sizeof tty, "%s", ptsname(master));
    int levels[2], outp[2];
    assert_int_equal(pipe(levels), 0);
    assert_int_equal(pipe(outp), 0);
    fflush(NULL);
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        close(levels[0]);
        close(outp[0]);
        close(master);
        level_pipe = levels[1];
        level_line = 5;
        FILE *out = fdopen(outp[1], "w"), *errs = fopen(log, "w");
        if (!out || !errs)
            _exit(97);
        char *const argv[] = {"phasecam", "serve", "--board", board, "--listen", "127.0.0.1:0",
                              "--rtu", tty, "--rtu-parity", "none", "--rtu-de", "gpio:5", NULL};
        int code = fw_main(12, argv, out, errs);
        fclose(out);
        fclose(errs);
        _exit(code);
    }
    close(levels[1]);
    close(outp[1]);
    fcntl(levels[0], F_SETFL, O_NONBLOCK);
    fcntl(outp[0], F_SETFL, O_NONBLOCK);
    char out[1024], lv[64], errs[4096];
    size_t n_out = 0, n_lv = 0;
    if (!read_until(outp[0], out, sizeof out, &n_out, "driver enable gpio\n", 5000)) {
        kill(pid, SIGKILL);
        waitpid(pid, NULL, 0);
        tu_slurp(log, errs, sizeof errs);
        fail_msg("serve did not start: '%s' '%s'", out, errs);
    }
    /* requested low, set to receive when the serial line opened */
    assert_true(read_until(levels[0], lv, sizeof lv, &n_lv, "00", 2000));
    assert_string_equal(lv, "00");
    for (int round = 0; round < 2; round++) {
        uint8_t q[8] = {1, 0x04, 0, 0, 0, 6};
        uint16_t c = tu_crc16(q, 6);
        q[6] = (uint8_t)(c & 0xFF);
        q[7] = (uint8_t)(c >> 8);
        assert_int_equal(write(master, q, sizeof q), (ssize_t)sizeof q);
        uint8_t a[64];
        size_t got = 0;
        for (int ms = 0; ms < 3000 && got < 17; ms++) {
            struct pollfd p = {master, POLLIN, 0};
            if (poll(&p, 1, 1) > 0) {
                ssize_t r = read(master, a + got, sizeof a - got);
                if (r > 0)
                    got += (size_t)r;
            }
        }
        assert_int_equal(got, 17);
        assert_true(a[0] == 1 && a[1] == 0x04 && a[2] == 12);
        /* the line rose before the answer was written (the byte is in the pipe before the
         * answer is on the line), and falls once it is out */
        ssize_t r = read(levels[0], lv + n_lv, sizeof lv - 1 - n_lv);
        if (r > 0)
            n_lv += (size_t)r;
        lv[n_lv] = '\0';
        if (strncmp(lv, round ? "00101" : "001", round ? 5 : 3))
            fail_msg("round %d: levels '%s' when the answer had come, expected the line up", round,
                     lv);
        assert_true(read_until(levels[0], lv, sizeof lv, &n_lv, round ? "001010" : "0010", 2000));
    }
    assert_int_equal(kill(pid, SIGTERM), 0);
    int status = 0;
    assert_int_equal(waitpid(pid, &status, 0), pid);
    assert_true(read_until(levels[0], lv, sizeof lv, &n_lv, NULL, 2000));
    tu_slurp(log, errs, sizeof errs);
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
        fail_msg("serve ended with status %d: %s", status, errs);
    assert_string_equal(lv, "0010100"); /* and back to receive when released */
    assert_null(strstr(errs, "driver enable gpio:"));
    close(levels[0]);
    close(outp[0]);
    close(master);
}

/* serve with the driver-enable line on the beam's line, or past the chip's last: said, the exit
 * status of the light's own errors, nothing left held, the beam off. */
static void test_serve_refuses_a_bad_de_line(void **state)
{
    (void)state;
    char board[128], outs[2048], errs[2048];
    write_serve_board(board, sizeof board);
    struct {
        const char *de;
        int code;
        const char *msg;
    } cases[] = {
        {"gpio:17", 1,
         "phasecam serve: RS-485 driver enable: gpio chip 'gpiochip0': line 17: cannot request it "
         "as an output: Device or resource busy (held by 'phasecam'), expected a line no driver "
         "or program holds\n"},
        {"gpio:pinctrl-rp1:60", 2,
         "phasecam serve: RS-485 driver enable: gpio chip 'pinctrl-rp1' (pinctrl-rp1): line 60 "
         "does not exist, expected a line offset 0 to 53 in --rtu-de gpio:CHIP:LINE (without "
         "CHIP, the board's gpio_chip)\n"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        reset_chip();
        chip.line[17].level = 1; /* as a crashed run left it */
        char *const argv[] = {"phasecam", "serve", "--board", board, "--listen", "127.0.0.1:0",
                              "--rtu", "/dev/null", "--rtu-de", (char *)cases[i].de, NULL};
        int code = tu_fw_main_out(argv, outs, errs, sizeof errs);
        if (code != cases[i].code || strcmp(errs, cases[i].msg))
            fail_msg("--rtu-de %s: exit %d, '%s'", cases[i].de, code, errs);
        assert_string_equal(outs, "");
        assert_int_equal(held(), 0);
        assert_int_equal(chip.line[17].level, 0);
    }
}

static int setup(void **state)
{
    (void)state;
    if (tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-gpiod-lines-XXXXXX"))
        return -1;
    /* the chips the backends look up and list: gpiochip0 alone (libgpiod 2.x has no lookup by
     * label; gpiod_lines.c opens each chip of this folder and asks its label) */
    static char dev[96];
    snprintf(dev, sizeof dev, "%s/dev", dir);
    if (mkdir(dev, 0755) != 0)
        return -1;
    write_file("dev/gpiochip0", "");
    hal_gpiod_test_set_dev_dir(dev);
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_levels_active_high),
        cmocka_unit_test(test_levels_active_low),
        cmocka_unit_test(test_every_failing_init_releases),
        cmocka_unit_test(test_exit_and_signal_leave_the_beam_off),
        cmocka_unit_test(test_light_off_command),
        cmocka_unit_test(test_run_that_fails_leaves_the_beam_off),
        cmocka_unit_test(test_failed_switch_off_is_reported),
        cmocka_unit_test(test_output_levels),
        cmocka_unit_test(test_output_failures),
        cmocka_unit_test(test_output_beside_the_light),
        cmocka_unit_test(test_serve_switches_the_de_line),
        cmocka_unit_test(test_serve_refuses_a_bad_de_line),
    };
    /* qemu-user 7.2 aborts a forked child that starts a thread (qemu_plugin_vcpu_init_hook:
     * assertion failed), and serve starts its worker: under emulation that one test cannot run
     * (tests/cross_test.sh sets PHASECAM_EMULATION); natively it always runs */
    if (getenv("PHASECAM_EMULATION")) {
        fprintf(stderr, "test_hw_gpiod_lines: under %s, test_serve_switches_the_de_line is not run "
                        "(a forked child that starts a thread aborts in qemu-user)\n",
                getenv("PHASECAM_EMULATION"));
        cmocka_set_skip_filter("test_serve_switches_the_de_line");
    }
    return cmocka_run_group_tests_name("hw_gpiod_lines", tests, setup, teardown);
}
