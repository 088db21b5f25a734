/* The gpiod light (gpiod_light.h). libgpiod allocates its chip and line objects in init only. */
#include "gpiod_light.h"
#include "light_guard.h"

#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "gpiod_lines.h"
#include "gpiod_output.h"

enum { LINE_BEAM, LINE_TRIGGER, LINE_LED, LINES };
static const char *const line_key[LINES] = {"beam_line", "trigger_line", "status_led_line"};

struct gpiod_light_data {
    int in_use;
    struct gpiod_chip *chip;
    struct hal_gpio_line line[LINES]; /* handle NULL: not wired or not requested */
    char chip_name[64];
    int on;
};

static struct gpiod_light_data gl; /* one instance per process */

/* A released output line keeps its level, so a process that dies with the beam on leaves it on:
 * on a signal that ends the process the beam and LED go off first (light_guard.h; an ioctl per
 * line); exit() closes through atexit. */
static void off_on_signal(void)
{
    (void)hal_gpio_set(&gl.line[LINE_BEAM], 0);
    (void)hal_gpio_set(&gl.line[LINE_LED], 0);
}

static void release_all(void);
static int atexit_registered;
static void close_at_exit(void)
{
    if (gl.in_use) {
        hal_light_unguard(off_on_signal);
        release_all();
        gl.in_use = 0;
    }
}

/* Releases every requested line, beam and LED switched off first, and closes the chip. */
static void release_all(void)
{
    (void)hal_gpio_set(&gl.line[LINE_BEAM], 0);
    (void)hal_gpio_set(&gl.line[LINE_LED], 0);
    for (int i = 0; i < LINES; i++)
        hal_gpio_release(&gl.line[i]);
    if (gl.chip) {
        hal_gpio_chip_close(gl.chip);
        gl.chip = NULL;
    }
    gl.on = 0;
}

static int request(int which, int32_t offset, int active_low, int initial, const char *consumer,
                   char *err, size_t n)
{
    if (offset == HAL_GPIOD_NO_LINE)
        return 0;
    unsigned lines = hal_gpio_chip_num_lines(gl.chip);
    if (offset < 0 || (unsigned)offset >= lines) {
        char label[64];
        hal_gpio_chip_label(gl.chip, label, sizeof label);
        return hal_errf(-EINVAL, err, n,
                    "gpio chip '%s' (%s): %s = %d does not exist, expected a line offset 0 to %u",
                    gl.chip_name, label, line_key[which], (int)offset, lines ? lines - 1u : 0u);
    }
    char user[64];
    int rc = hal_gpio_request_output(gl.chip, (unsigned)offset, active_low, initial, consumer,
                                     &gl.line[which], user, sizeof user);
    if (rc)
        return hal_errf(rc, err, n, "gpio chip '%s': %s = %d: cannot request it as an output: %s%s%s%s",
                    gl.chip_name, line_key[which], (int)offset, strerror(-rc),
                    user[0] ? " (held by '" : "", user, user[0] ? "')" : "");
    return 0;
}

static int light_set(const struct hal_light *light, int on)
{
    (void)light;
    if (!gl.in_use || !gl.line[LINE_BEAM].handle)
        return -ENODEV;
    /* the active-low flag makes 1 mean "beam on" whatever the wiring */
    int rc = hal_gpio_set(&gl.line[LINE_BEAM], on ? 1 : 0);
    if (rc)
        return rc;
    gl.on = on ? 1 : 0;
    return 0;
}

static int light_get(const struct hal_light *light, int *on)
{
    (void)light;
    if (!on)
        return -EINVAL;
    if (!gl.in_use || !gl.line[LINE_BEAM].handle)
        return -ENODEV;
    int v = hal_gpio_get(&gl.line[LINE_BEAM]);
    if (v < 0)
        return v;
    *on = v;
    return 0;
}

static void light_close(const struct hal_light *light)
{
    (void)light;
    if (!gl.in_use)
        return;
    hal_light_unguard(off_on_signal);
    release_all();
    gl.in_use = 0;
}

static const struct hal_light_api gpiod_light_api = {
    .set = light_set,
    .get = light_get,
    .close = light_close,
};

int hal_gpiod_light_init(struct hal_light *light, const struct hal_gpiod_config *cfg, char *err,
                         size_t err_len)
{
    if (!light || !cfg || !cfg->chip || !cfg->chip[0])
        return hal_errf(-EINVAL, err, err_len, "gpiod: no GPIO chip named, expected gpio_chip");
    if (cfg->beam_line == HAL_GPIOD_NO_LINE)
        return hal_errf(-EINVAL, err, err_len, "gpiod: no beam line, expected beam_line");
    if (gl.in_use)
        return hal_errf(-EBUSY, err, err_len, "gpiod: the lines are already held in this process");
    memset(&gl, 0, sizeof gl);
    snprintf(gl.chip_name, sizeof gl.chip_name, "%s", cfg->chip);
    const char *consumer = cfg->consumer ? cfg->consumer : "phasecam";

    errno = 0;
    gl.chip = hal_gpio_chip_open(cfg->chip);
    if (!gl.chip) {
        int e = errno ? errno : ENOENT;
        char chips[256];
        hal_gpiod_list_chips(chips, sizeof chips);
        return hal_errf(-e, err, err_len,
                    "gpio chip '%s': cannot open it: %s; GPIO chips here: %s, expected gpio_chip "
                    "to be one of them (name, /dev path, label or number)",
                    cfg->chip, strerror(e), chips);
    }
    int rc = request(LINE_BEAM, cfg->beam_line, cfg->beam_active_low, 0, consumer, err, err_len);
    if (!rc)
        rc = request(LINE_TRIGGER, cfg->trigger_line, 0, 0, consumer, err, err_len);
    if (!rc)
        rc = request(LINE_LED, cfg->status_led_line, 0, 1, consumer, err, err_len);
    if (rc) {
        release_all();
        return rc;
    }
    if (!atexit_registered && atexit(close_at_exit) == 0)
        atexit_registered = 1;
    hal_light_guard(off_on_signal);
    gl.in_use = 1;
    light->name = gl.chip_name;
    light->api = &gpiod_light_api;
    light->data = &gl;
    return 0;
}
