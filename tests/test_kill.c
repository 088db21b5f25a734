/* The kill test: SIGKILL at random moments (seeded) during `run` and during `serve`
 * measurements of a small simulated bench. After each kill a restart (the next run; serve
 * started again) must find every result set whole or absent, no temporary left, latest at the
 * newest set, and, for serve, result registers equal to the newest whole set on disk (encoded
 * here from result.state by the map's own encoder, compared register by register).
 * The kill moments are drawn uniformly over 1.2 times an uninterrupted measurement's wall time,
 * measured first; nothing is asserted on time. KILL_SEED picks another seed, KILL_COUNT another
 * number of kills per command (default 25 + 25). */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "fw_config.h"
#include "mb_image.h"
#include "modbus/harness.h"
#include "regmap.h"
#include "set_check.h"

static char dir[256], board[512], scene[512];
static uint64_t rng_state;
static unsigned kills_per_command = 25;

static int setup(void **state)
{
    (void)state;
    if (tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-kill-XXXXXX"))
        return -1;
    sc_write_bench(dir, "small", NULL);
    snprintf(board, sizeof board, "%s/small.conf", dir);
    snprintf(scene, sizeof scene, "%s/small.scene", dir);
    const char *seed = getenv("KILL_SEED"), *count = getenv("KILL_COUNT");
    rng_state = seed ? strtoull(seed, NULL, 10) : 20261217u;
    if (count && atoi(count) > 0)
        kills_per_command = (unsigned)atoi(count);
    print_message("  seed %llu, %u kills per command\n", (unsigned long long)rng_state,
                  kills_per_command);
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

/* splitmix64: uniform in [0, 1) */
static double uniform(void)
{
    uint64_t z = (rng_state += 0x9E3779B97F4A7C15u);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9u;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBu;
    z ^= z >> 31;
    return (double)(z >> 11) / 9007199254740992.0;
}

static void sleep_us(uint64_t us)
{
    struct timespec ts = {(time_t)(us / 1000000u), (long)(us % 1000000u) * 1000L};
    while (nanosleep(&ts, &ts) != 0 && errno == EINTR)
        ;
}

/* phasecam run into out as a child; killed after kill_after_us unless 0 (then waited for).
 * 1 if the kill came while it ran, 0 if it had ended. */
static int run_child(const char *out, uint64_t kill_after_us, int *exit_code)
{
    pid_t parent = getpid(), pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        mh_die_with_parent(parent);
        int nul = open("/dev/null", O_WRONLY);
        dup2(nul, 1);
        dup2(nul, 2);
        execl(tu_phasecam(), "phasecam", "run", "--board", board, "--scene", scene, "--out", out,
              (char *)NULL);
        _exit(127);
    }
    int st = 0, killed = 0;
    if (kill_after_us) {
        sleep_us(kill_after_us);
        killed = waitpid(pid, &st, WNOHANG) == 0;
        if (killed) {
            kill(pid, SIGKILL);
            waitpid(pid, &st, 0);
        }
    } else {
        waitpid(pid, &st, 0);
    }
    if (exit_code)
        *exit_code = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
    return killed;
}

struct tally {
    unsigned kills, finished_first, leftovers_seen, sets_after_kill, whole_after_kill;
    unsigned temps_after_restart, not_whole_after_restart, latest_wrong, registers_differ;
};

static void check_restart(const char *out, struct tally *t, const char *what, unsigned i)
{
    struct sc_count c;
    sc_check(out, &c);
    t->temps_after_restart += c.temps;
    t->not_whole_after_restart += c.sets - c.whole;
    t->latest_wrong += !c.latest_ok;
    if (c.temps || c.sets != c.whole || !c.latest_ok || c.other)
        fail_msg("%s kill %u: after the restart %u sets, %u whole, %u temporaries, %u others, "
                 "latest %s: %s", what, i, c.sets, c.whole, c.temps, c.other,
                 c.latest_ok ? "ok" : "wrong", c.problem);
}

static void after_kill(const char *out, struct tally *t, const char *what, unsigned i)
{
    struct sc_count c;
    sc_check(out, &c);
    t->leftovers_seen += c.temps > 0;
    t->sets_after_kill += c.sets;
    t->whole_after_kill += c.whole;
    if (c.sets != c.whole || c.other)
        fail_msg("%s kill %u: %u sets but %u whole, %u others: %s", what, i, c.sets, c.whole,
                 c.other, c.problem);
}

static void print_tally(const char *what, const struct tally *t, double window_ms)
{
    print_message("  %s: %u kills over 0 to %.0f ms (%u after the measurement had ended); "
                  "%u left temporaries, all removed at restart; sets whole after every kill: "
                  "%u of %u; after restarts: %u temporaries, %u sets not whole, latest wrong %u, "
                  "registers differing %u\n", what, t->kills, window_ms, t->finished_first,
                  t->leftovers_seen, t->whole_after_kill, t->sets_after_kill,
                  t->temps_after_restart, t->not_whole_after_restart, t->latest_wrong,
                  t->registers_differ);
}

static void test_kill_run(void **state)
{
    (void)state;
    char out[512];
    snprintf(out, sizeof out, "%s/run_out", dir);
    /* an uninterrupted run's wall time: the window the kills fall in */
    uint64_t t0 = mh_now_us();
    int code;
    run_child(out, 0, &code);
    assert_int_equal(code, 0);
    double window_us = 1.2 * (double)(mh_now_us() - t0);
    struct tally t = {0};
    for (unsigned i = 0; i < kills_per_command; i++) {
        uint64_t at = 1 + (uint64_t)(uniform() * window_us);
        t.kills++;
        t.finished_first += !run_child(out, at, NULL);
        after_kill(out, &t, "run", i);
        run_child(out, 0, &code); /* the restart, to its end */
        assert_int_equal(code, 0);
        check_restart(out, &t, "run", i);
    }
    print_tally("run", &t, window_us / 1000.0);
    assert_int_equal(t.temps_after_restart + t.not_whole_after_restart + t.latest_wrong, 0);
}

/* ---- serve ---- */
static struct mh_server srv;

static int teardown_server(void **state)
{
    (void)state;
    mh_cleanup(&srv);
    return 0;
}

static void start_server(const char *out)
{
    const char *args[] = {"--board", board, "--scene", scene, "--out", out, NULL};
    if (mh_start(&srv, args) != 0)
        fail_msg("server did not start");
}

static int read_many(int fd, uint16_t addr, unsigned n, uint16_t *v)
{
    for (unsigned k = 0; k < n; k += 120) {
        unsigned m = n - k < 120 ? n - k : 120;
        if (mh_read(fd, 4, (uint16_t)(addr + k), (uint16_t)m, v + k))
            return -1;
    }
    return 0;
}

/* The running server's result registers against the newest set on disk; 0 if equal. */
static int compare_registers(const char *out, char *why, size_t n)
{
    int fd = mh_connect(srv.port);
    if (fd < 0)
        return (void)snprintf(why, n, "cannot connect"), -1;
    uint16_t status;
    int rc = mh_read(fd, 4, 10, 1, &status);
    char id[FW_SET_ID_MAX];
    uint64_t seq;
    int have = fw_sets_newest(out, id, sizeof id, &seq) == 0;
    if (rc == 0 && !have) {
        close(fd);
        if (status & MB_STATUS_RESULT_VALID)
            return (void)snprintf(why, n, "no set on disk but result_valid"), -1;
        return 0;
    }
    static pc_result r;
    struct fw_set_meta m;
    char err[FW_ERR_MAX];
    if (rc == 0 && fw_set_load(out, id, &r, &m, err, sizeof err)) {
        close(fd);
        snprintf(why, n, "the newest set does not load: %s", err);
        return -1;
    }
    static struct mb_image want;
    mb_image_init(&want, 0);
    struct mb_result_meta meta = {(uint16_t)m.seq, m.reference_used, m.duration_ms, 1, 0};
    mb_image_put_result(&want, &r, &meta);
    static uint16_t got[2 * MB_MAX_BINS];
    const unsigned bins = r.bins;
    struct { uint16_t addr; unsigned count; } ranges[] = {
        {100, 22}, {1000, 2 * bins}, {4000, 2 * bins}, {7000, 2 * bins}, {10000, bins},
    };
    int differ = rc != 0 || !(status & MB_STATUS_RESULT_VALID);
    for (size_t k = 0; k < sizeof ranges / sizeof ranges[0] && !differ; k++) {
        if (read_many(fd, ranges[k].addr, ranges[k].count, got)) {
            differ = 1;
            break;
        }
        for (unsigned i = 0; i < ranges[k].count && !differ; i++)
            if (got[i] != want.input[ranges[k].addr + i]) {
                snprintf(why, n, "input %u is %u, the set %s has %u", ranges[k].addr + i, got[i],
                         id, want.input[ranges[k].addr + i]);
                differ = 2;
            }
    }
    static uint8_t bits[MB_MAX_BINS];
    if (!differ && mh_read_bits(fd, 1000, (uint16_t)bins, bits) == 0)
        for (unsigned i = 0; i < bins && !differ; i++)
            differ = bits[i] != want.discrete[1000 + i] ? 3 : 0;
    close(fd);
    if (differ == 1)
        snprintf(why, n, "status 0x%x or a read failed", status);
    else if (differ == 3)
        snprintf(why, n, "a valid bit differs from the set %s", id);
    return differ ? -1 : 0;
}

static void test_kill_serve(void **state)
{
    (void)state;
    char out[512];
    snprintf(out, sizeof out, "%s/serve_out", dir);
    start_server(out);
    int fd = mh_connect(srv.port);
    assert_true(fd >= 0);
    /* an uninterrupted measurement's wall time, command to done */
    uint64_t t0 = mh_now_us();
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 1), 0);
    assert_true(mh_wait_status(fd, MB_STATUS_DONE, 20000) > 0);
    double window_us = 1.2 * (double)(mh_now_us() - t0);
    close(fd);
    struct tally t = {0};
    char why[2048];
    for (unsigned i = 0; i < kills_per_command; i++) {
        fd = mh_connect(srv.port);
        assert_true(fd >= 0);
        uint64_t at = 1 + (uint64_t)(uniform() * window_us);
        assert_int_equal(mh_command(fd, MB_CMD_MEASURE, (uint16_t)(i + 2)), 0);
        sleep_us(at);
        uint16_t st = 0;
        t.finished_first += mh_read(fd, 4, 10, 1, &st) == 0 && (st & MB_STATUS_DONE);
        close(fd);
        t.kills++;
        mh_stop(&srv, SIGKILL);
        after_kill(out, &t, "serve", i);
        mh_cleanup(&srv);
        start_server(out); /* the restart */
        check_restart(out, &t, "serve", i);
        if (compare_registers(out, why, sizeof why)) {
            t.registers_differ++;
            fail_msg("serve kill %u: after the restart the registers differ from the newest set: "
                     "%s", i, why);
        }
    }
    print_tally("serve", &t, window_us / 1000.0);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    assert_int_equal(t.temps_after_restart + t.not_whole_after_restart + t.latest_wrong +
                     t.registers_differ, 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_kill_run),
        cmocka_unit_test_teardown(test_kill_serve, teardown_server),
    };
    return cmocka_run_group_tests_name("kill", tests, setup, teardown);
}
