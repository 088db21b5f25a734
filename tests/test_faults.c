/* Device faults reached from outside, by the scene's fault keys (tests/scenes/README.md
 * "Faults"): a camera that times out, a short frame, a corrupt frame, a camera that vanishes
 * mid-bracket, a light that refuses to switch or reads back wrong. Each through `run` (exit 1,
 * the fault named, the light read back off, no result set) and through `serve` (fault state, the
 * fault's own error_code, a log line with the light read back off, no result published and no
 * set written, then reset and a good measurement in the same process). And a storage failure
 * through serve: the result published with error_code storage, the next one too. And serve's
 * reload of the newest set at start, checked line by line. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>
#include <sys/resource.h>

#include "modbus/harness.h"
#include "regmap.h"
#include "set_check.h"

static char dir[256], errs[8192];

struct fault_case {
    const char *key;      /* fault_<key>_after */
    unsigned after;       /* captures before it strikes */
    const char *name;     /* fw_fault_name */
    uint16_t code;        /* error_code over Modbus */
    const char *message;  /* in run's error */
};

/* 2 exposures: dark, frame at 1000 us, dark, frame at 100 us. after = 1: the first frame, or the
 * switch (read) of the light for it. after = 3 for the vanish: mid-bracket, the second pair. */
static const struct fault_case cases[] = {
    {"camera_timeout", 1, "camera_timeout", MB_ERR_TIMEOUT, "Connection timed out (-110)"},
    {"short_frame", 1, "short_frame", MB_ERR_SHORT_FRAME, "short frame: the frame (light on) has 150 of 300 rows"},
    {"corrupt_frame", 1, "corrupt_frame", MB_ERR_CORRUPT_FRAME, "corrupt frame: the frame (light on) has"},
    {"camera_vanish", 3, "camera_gone", MB_ERR_CAMERA_GONE, "No such device (-19)"},
    {"light_switch", 1, "light_switch", MB_ERR_LIGHT_SWITCH, "light 'sim': cannot switch on: Input/output error"},
    {"light_readback", 1, "light_readback", MB_ERR_LIGHT_READBACK, "light 'sim': switched on but reads back off"},
};
#define N_CASES (sizeof cases / sizeof cases[0])

static int setup(void **state)
{
    (void)state;
    if (tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-faults-XXXXXX"))
        return -1;
    sc_write_bench(dir, "small", NULL);
    char extra[128], name[64];
    for (size_t i = 0; i < N_CASES; i++) {
        snprintf(extra, sizeof extra, "fault_%s_after = %u\n", cases[i].key, cases[i].after);
        snprintf(name, sizeof name, "f_%s", cases[i].key);
        sc_write_bench(dir, name, extra);
    }
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

static void path_in(char *p, size_t n, const char *name) { snprintf(p, n, "%s/%s", dir, name); }

static void run_case(const struct fault_case *c)
{
    char board[512], scene[512], out[512], name[80];
    path_in(board, sizeof board, "small.conf");
    snprintf(name, sizeof name, "f_%s.scene", c->key);
    path_in(scene, sizeof scene, name);
    snprintf(name, sizeof name, "run_%s", c->key);
    path_in(out, sizeof out, name);
    char *const argv[] = {"phasecam", "run", "--board", board, "--scene", scene, "--out", out, NULL};
    int code = tu_fw_main(argv, errs, sizeof errs);
    char want[256];
    snprintf(want, sizeof want, "phasecam: fault %s: light 'sim' off (read back); no result set "
             "written\n", c->name);
    if (code != 1 || !strstr(errs, c->message) || !strstr(errs, want))
        fail_msg("%s: exit %d, stderr:\n%s", c->key, code, errs);
    struct sc_count sc;
    sc_check(out, &sc);
    assert_int_equal(sc.sets + sc.temps + sc.other, 0);
}

static struct mh_server srv;

static void start_server(const char *scene_name, const char *out)
{
    char board[512], scene[512];
    path_in(board, sizeof board, "small.conf");
    path_in(scene, sizeof scene, scene_name);
    const char *args[] = {"--board", board, "--scene", scene, "--out", out, NULL};
    if (mh_start(&srv, args) != 0)
        fail_msg("server did not start");
}

/* status, error_code, result_seq */
static void read_state(int fd, uint16_t *status, uint16_t *error, uint16_t *seq)
{
    uint16_t v[2];
    assert_int_equal(mh_read(fd, 4, 10, 2, v), 0);
    *status = v[0];
    *error = v[1];
    assert_int_equal(mh_read(fd, 4, 100, 1, seq), 0);
}

static void measure_until(int fd, uint16_t seq, uint16_t mask)
{
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, seq), 0);
    int st = mh_wait_status(fd, mask, 20000);
    if (st < 0) {
        mh_dump_log(&srv);
        fail_msg("status never showed 0x%x", mask);
    }
}

/* the worker logs just after it publishes the state: wait for the line (server CPU time) */
static int log_has(const char *a, const char *b)
{
    struct mh_deadline end = mh_deadline_ms(5000);
    while (!(mh_log_contains(&srv, a) && (!b || mh_log_contains(&srv, b))))
        if (mh_expired(&end))
            return 0;
        else
            mh_sleep_ms(10);
    return 1;
}

static void serve_case(const struct fault_case *c)
{
    char out[512], name[80];
    snprintf(name, sizeof name, "serve_%s", c->key);
    path_in(out, sizeof out, name);
    snprintf(name, sizeof name, "f_%s.scene", c->key);
    start_server(name, out);
    int fd = mh_connect(srv.port);
    assert_true(fd >= 0);
    measure_until(fd, 1, MB_STATUS_FAULT);
    uint16_t status, error, seq;
    read_state(fd, &status, &error, &seq);
    assert_int_equal(status & MB_STATUS_STATE_MASK, MB_STATE_FAULT);
    assert_int_equal(error, c->code);
    assert_int_equal(status & MB_STATUS_RESULT_VALID, 0); /* nothing published */
    assert_int_equal(seq, 0);
    struct sc_count sc;
    sc_check(out, &sc);
    assert_int_equal(sc.sets + sc.temps, 0);
    char want[160];
    snprintf(want, sizeof want, "(error_code %u)", c->code);
    char want2[160];
    snprintf(want2, sizeof want2, "; fault %s, light off (read back)", c->name);
    if (!log_has(want, want2)) {
        mh_dump_log(&srv);
        fail_msg("%s: no log line with '%s' and '%s'", c->key, want, want2);
    }
    /* reset: idle, no error; then the same process measures */
    assert_int_equal(mh_command(fd, MB_CMD_RESET, 2), 0);
    read_state(fd, &status, &error, &seq);
    assert_int_equal(status & MB_STATUS_STATE_MASK, MB_STATE_IDLE);
    assert_int_equal(error, MB_ERR_NONE);
    measure_until(fd, 3, MB_STATUS_DONE | MB_STATUS_FAULT);
    read_state(fd, &status, &error, &seq);
    if ((status & MB_STATUS_STATE_MASK) != MB_STATE_DONE || error != MB_ERR_NONE || seq != 1) {
        mh_dump_log(&srv);
        fail_msg("%s: after reset status 0x%x error %u result_seq %u", c->key, status, error, seq);
    }
    sc_check(out, &sc);
    assert_int_equal(sc.whole, 1);
    assert_int_equal(sc.temps, 0);
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    mh_cleanup(&srv);
}

static int teardown_server(void **state)
{
    (void)state;
    mh_cleanup(&srv);
    return 0;
}

static void test_run(void **state) { run_case(*state); }
static void test_serve(void **state) { serve_case(*state); }

/* The disk refuses the set (files capped at 32 kB: RLIMIT_FSIZE, inherited by the server; the
 * tabphase export is 52 kB, the SVG 17.6 or 23.7 kB as the two-term fit is drawn or not, see
 * test_result_sets): the result is still published, error_code says storage, the log
 * says why, nothing of the set stays; and the next measurement is published too. */
static void test_serve_storage_failure(void **state)
{
    (void)state;
    char out[512];
    path_in(out, sizeof out, "serve_storage");
    struct rlimit was, cap;
    assert_int_equal(getrlimit(RLIMIT_FSIZE, &was), 0);
    cap = was;
    cap.rlim_cur = 32000;
    void (*xfsz)(int) = signal(SIGXFSZ, SIG_IGN);
    assert_int_equal(setrlimit(RLIMIT_FSIZE, &cap), 0);
    char board[512], scene[512];
    path_in(board, sizeof board, "small.conf");
    path_in(scene, sizeof scene, "small.scene");
    const char *args[] = {"--board", board, "--scene", scene, "--out", out, NULL};
    int started = mh_start(&srv, args);
    setrlimit(RLIMIT_FSIZE, &was);
    signal(SIGXFSZ, xfsz);
    assert_int_equal(started, 0);
    int fd = mh_connect(srv.port);
    assert_true(fd >= 0);
    uint16_t status, error, seq;
    for (uint16_t k = 1; k <= 2; k++) {
        measure_until(fd, k, MB_STATUS_DONE | MB_STATUS_FAULT);
        read_state(fd, &status, &error, &seq);
        assert_int_equal(status & MB_STATUS_STATE_MASK, MB_STATE_DONE);
        assert_true(status & MB_STATUS_RESULT_VALID);
        assert_int_equal(error, MB_ERR_STORAGE);
        assert_int_equal(seq, k);
    }
    if (!log_has("result.tabphase.xml: File too large", "error_code 8"))
        fail_msg("no storage failure in the log");
    struct sc_count sc;
    sc_check(out, &sc);
    assert_int_equal(sc.sets + sc.temps, 0);
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    mh_cleanup(&srv);
}

/* serve --out reads the newest set back at start, checking it: a damaged result.state is
 * logged and refused (no result), a good one is what the registers show, and the next result
 * is numbered above it. */
static void test_serve_reload_checks_the_set(void **state)
{
    (void)state;
    char out[512], board[512], scene[512];
    path_in(out, sizeof out, "reload");
    path_in(board, sizeof board, "small.conf");
    path_in(scene, sizeof scene, "small.scene");
    char *const argv[] = {"phasecam", "run", "--board", board, "--scene", scene, "--out", out, NULL};
    assert_int_equal(tu_fw_main(argv, errs, sizeof errs), 0);
    struct sc_count sc;
    sc_check(out, &sc);
    char state_path[1024];
    snprintf(state_path, sizeof state_path, "%s/%s/result.state", out, sc.newest);
    static char good[1 << 16];
    assert_true(tu_slurp(state_path, good, sizeof good) > 0);
    FILE *f = fopen(state_path, "w");
    fputs("phasecam_result_state 1\nmeasurement_id nonsense\n", f);
    fclose(f);
    start_server("small.scene", out);
    int fd = mh_connect(srv.port);
    uint16_t status, error, seq;
    read_state(fd, &status, &error, &seq);
    assert_int_equal(status & MB_STATUS_RESULT_VALID, 0);
    if (!mh_log_contains(&srv, "cannot reload the newest result set: ") ||
        !mh_log_contains(&srv, "result.state:2: measurement_id differs"))
        fail_msg("no refusal in the log");
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    mh_cleanup(&srv);
    f = fopen(state_path, "w");
    fputs(good, f);
    fclose(f);
    start_server("small.scene", out);
    fd = mh_connect(srv.port);
    read_state(fd, &status, &error, &seq);
    assert_true(status & MB_STATUS_RESULT_VALID);
    assert_int_equal(seq, 1);
    measure_until(fd, 1, MB_STATUS_DONE | MB_STATUS_FAULT);
    read_state(fd, &status, &error, &seq);
    assert_int_equal(error, MB_ERR_NONE);
    assert_int_equal(seq, 2);
    sc_check(out, &sc);
    assert_int_equal(sc.whole, 2);
    assert_int_equal(sc_id_seq(sc.newest), 2);
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    mh_cleanup(&srv);
}

/* A scene's fault key with a bad value is refused with its line. */
static void test_fault_key_checked(void **state)
{
    (void)state;
    sc_write_bench(dir, "bad", "fault_short_frame_after = -1\n");
    char scene[512], out[512];
    path_in(scene, sizeof scene, "bad.scene");
    path_in(out, sizeof out, "bad_out");
    char *const argv[] = {"phasecam", "simulate", "--scene", scene, "--out", out, NULL};
    assert_int_equal(tu_fw_main(argv, errs, sizeof errs), 2);
    assert_non_null(strstr(errs, "bad.scene:20: fault_short_frame_after = -1, expected a whole "
                                 "number of captures, 0 to 1000000"));
}

int main(void)
{
    struct CMUnitTest tests[2 * N_CASES + 3];
    static char names[2 * N_CASES][64];
    size_t n = 0;
    for (size_t i = 0; i < N_CASES; i++) {
        snprintf(names[2 * i], sizeof names[0], "test_run_%s", cases[i].key);
        snprintf(names[2 * i + 1], sizeof names[0], "test_serve_%s", cases[i].key);
        tests[n++] = (struct CMUnitTest){names[2 * i], test_run, NULL, NULL, (void *)&cases[i]};
        tests[n++] = (struct CMUnitTest){names[2 * i + 1], test_serve, NULL, teardown_server,
                                         (void *)&cases[i]};
    }
    tests[n++] = (struct CMUnitTest)cmocka_unit_test_teardown(test_serve_storage_failure,
                                                               teardown_server);
    tests[n++] = (struct CMUnitTest)cmocka_unit_test_teardown(test_serve_reload_checks_the_set,
                                                               teardown_server);
    tests[n++] = (struct CMUnitTest)cmocka_unit_test(test_fault_key_checked);
    return _cmocka_run_group_tests("faults", tests, n, setup, teardown);
}
