/* A soak of build/phasecam serve on loopback: well-behaved clients beside every kind of bad one,
 * with the connection slots full the whole time.
 *
 * Well-behaved: POLLERS pollers (a status read and a 125-register table read every 20 ms) and a
 * trigger client that starts MEASUREMENTS measurements one after the other and follows each to
 * its end. Bad: half-open connections (connect, never send), slow senders (a byte every 100 ms,
 * cut off by the 500 ms byte timeout), random bytes, and a burst of BURST connections at once
 * (twice). 8 slots: the well-behaved hold 4, the bad ones fight over the rest.
 *
 * Asserted: no well-behaved client loses a read or its connection (working clients are never
 * evicted, proto/SECURITY.md), every measurement the server accepted is seen finished by the
 * client that triggered it, evictions did happen, the server's RSS and descriptor count stay flat
 * after warm-up, and the p99 of the well-behaved reads is under 50 ms. The run is bounded by
 * counts (measurements, rounds), not by time; the guard against a hang is the server's CPU time
 * (tests/modbus/harness.h).
 *
 * Why a wall-clock p99 is asserted at all: a read costs the server microseconds, so what a client
 * waits for is the scheduler. On this 2-core machine with both cores busy (two CPU hogs beside the
 * suite) the p99 measured 4 to 12 ms, with a load average of 11 from other builds up to 15 ms
 * (README "Reliability"); 50 ms is the bound. */
#include <pthread.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stddef.h>
#include <cmocka.h>
#include <dirent.h>

#include "modbus/harness.h"
#include "regmap.h"

#define POLLERS 3
/* under a sanitizer (tests/sanitize.mk) a measurement costs 10 times the CPU: one is enough to
 * race the worker against the loop */
#ifdef PHASECAM_SANITIZED
#define MEASUREMENTS 1
#else
#define MEASUREMENTS 3
#endif
#define BURST 300
#define HALF_OPEN 4
#define SLOW 2
#define NOISY 2
#define ROUNDS_MIN 120          /* chaos rounds of 10 ms at least (and until the measurements end) */
#define LAT_CAP 200000
#define P99_LIMIT_US 50000

static struct mh_server srv;
static atomic_int stop_clients;
static atomic_int warmed_up;    /* the first measurement finished */
/* Well-behaved clients whose first request was answered. The bad ones start only then: until a
 * client has been answered once it is a newcomer like any other, which a flood may evict
 * (proto/SECURITY.md "Limits"). */
static atomic_int clients_working;

struct lat_log {
    long us[LAT_CAP];
    size_t n;
    unsigned long failures;     /* a read that failed or a connection that closed */
    char what[160];
};
static struct lat_log poll_lat[POLLERS], trig_lat;

static int teardown(void **state)
{
    (void)state;
    if (getenv("MH_VERBOSE"))
        mh_dump_log(&srv);
    mh_cleanup(&srv);
    return 0;
}

static void note(struct lat_log *l, uint64_t t0)
{
    if (l->n < LAT_CAP)
        l->us[l->n++] = (long)(mh_now_us() - t0);
}

static void fail_once(struct lat_log *l, const char *what)
{
    if (!l->failures++)
        snprintf(l->what, sizeof l->what, "%s (errno %s)", what, strerror(errno));
}

static void *poller(void *arg)
{
    struct lat_log *l = arg;
    int fd = mh_connect(srv.port);
    if (fd < 0) {
        fail_once(l, "connect");
        return NULL;
    }
    uint16_t w[125];
    unsigned k = 0;
    while (!atomic_load(&stop_clients)) {
        uint64_t t0 = mh_now_us();
        int rc = k++ % 2 ? mh_read(fd, 4, 10, 4, w)
                         : mh_read(fd, 4, (uint16_t)(MB_TABLE_P_ADDR + (k % 15) * 125), 125, w);
        if (rc != 0) {
            fail_once(l, "read");
            break;
        }
        note(l, t0);
        if (k == 1)
            atomic_fetch_add(&clients_working, 1);
        mh_sleep_ms(20);
    }
    close(fd);
    return NULL;
}

/* The trigger client: results in trig_* */
static unsigned trig_accepted, trig_finished, trig_busy_refusals;
static char trig_error[200];

static int trig_read(int fd, uint16_t addr, uint16_t n, uint16_t *v)
{
    uint64_t t0 = mh_now_us();
    int rc = mh_read(fd, 4, addr, n, v);
    if (rc == 0)
        note(&trig_lat, t0);
    else
        fail_once(&trig_lat, "read");
    return rc;
}

static void *trigger(void *arg)
{
    (void)arg;
    int fd = mh_connect(srv.port);
    uint16_t v[4];
    /* one 1000 us exposure, one frame: measurements are short, the soak is about the clients */
    if (fd < 0 || mh_write(fd, 15, 4, (const uint16_t[]){1, 1, 0, 1000}) != 0) {
        snprintf(trig_error, sizeof trig_error, "cannot set up the bracket");
        fail_once(&trig_lat, "setup");
        goto out;
    }
    atomic_fetch_add(&clients_working, 1);
    for (unsigned i = 0; i < MEASUREMENTS && !atomic_load(&stop_clients); i++) {
        uint16_t seq = (uint16_t)(200 + i), before;
        if (trig_read(fd, 100, 1, &before))
            goto out;
        int ex = mh_command(fd, MB_CMD_MEASURE, seq);
        if (ex == 6) { /* busy: not accepted, ask again */
            trig_busy_refusals++;
            i--;
            mh_sleep_ms(20);
            continue;
        }
        if (ex != 0) {
            snprintf(trig_error, sizeof trig_error, "measure %u: answer %d", seq, ex);
            fail_once(&trig_lat, "command");
            goto out;
        }
        trig_accepted++;
        struct mh_deadline end = mh_deadline_ms(60000);
        for (;;) {
            if (trig_read(fd, 10, 4, v))
                goto out;
            if (v[3] == seq && (v[0] & (MB_STATUS_DONE | MB_STATUS_FAULT)))
                break;
            if (mh_expired(&end)) {
                snprintf(trig_error, sizeof trig_error, "measure %u: not finished after 60 s of "
                         "server CPU time (status 0x%04x, ack %u)", seq, v[0], v[3]);
                goto out;
            }
            mh_sleep_ms(20);
        }
        uint16_t after;
        if (trig_read(fd, 100, 1, &after))
            goto out;
        if (!(v[0] & MB_STATUS_DONE) || after != (uint16_t)(before + 1)) {
            snprintf(trig_error, sizeof trig_error, "measure %u: status 0x%04x error %u, "
                     "result_seq %u -> %u, expected done and one more", seq, v[0], v[1], before,
                     after);
            goto out;
        }
        trig_finished++;
        atomic_store(&warmed_up, 1);
    }
out:
    if (fd >= 0)
        close(fd);
    return NULL;
}

/* ---- the server's resources ---- */
static long server_rss_kb(void)
{
    char path[64], line[256];
    snprintf(path, sizeof path, "/proc/%ld/status", (long)srv.pid);
    FILE *f = fopen(path, "r");
    long kb = -1;
    if (!f)
        return -1;
    while (fgets(line, sizeof line, f))
        if (sscanf(line, "VmRSS: %ld kB", &kb) == 1)
            break;
    fclose(f);
    return kb;
}

static int server_fds(void)
{
    char path[64];
    snprintf(path, sizeof path, "/proc/%ld/fd", (long)srv.pid);
    DIR *d = opendir(path);
    int n = 0;
    if (!d)
        return -1;
    for (struct dirent *e; (e = readdir(d));)
        if (e->d_name[0] != '.')
            n++;
    closedir(d);
    return n;
}

/* ---- the bad clients ---- */
static uint32_t rng = 2463534242u;
static uint32_t next_rand(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 17;
    rng ^= rng << 5;
    return rng;
}

/* Is fd closed by the server (or reset)? Never blocks. */
static int gone(int fd)
{
    uint8_t b[512];
    for (;;) {
        ssize_t r = recv(fd, b, sizeof b, MSG_DONTWAIT);
        if (r > 0)
            continue; /* answers to random bytes that happened to be requests */
        return r == 0 || (errno != EAGAIN && errno != EWOULDBLOCK);
    }
}

static int reconnect(int fd, unsigned long *opened)
{
    if (fd >= 0)
        close(fd);
    (*opened)++;
    return mh_connect(srv.port);
}

static int cmp_long(const void *a, const void *b)
{
    long x = *(const long *)a, y = *(const long *)b;
    return (x > y) - (x < y);
}

static void test_soak(void **state)
{
    (void)state;
    const char *const args[] = {"--board", MH_BOARD, "--scene", MH_SCENE, "--max-connections",
                                "8", "--byte-timeout-ms", "500", "--idle-timeout-ms", "5000",
                                NULL};
    if (mh_start(&srv, args) != 0)
        fail_msg("server did not start");
    int fds_idle = server_fds();
    atomic_store(&stop_clients, 0);
    atomic_store(&clients_working, 0);
    pthread_t th[POLLERS + 1];
    for (unsigned k = 0; k < POLLERS; k++)
        assert_int_equal(pthread_create(&th[k], NULL, poller, &poll_lat[k]), 0);
    assert_int_equal(pthread_create(&th[POLLERS], NULL, trigger, NULL), 0);
    struct mh_deadline ready = mh_deadline_ms(10000);
    while (atomic_load(&clients_working) < POLLERS + 1 && !mh_expired(&ready))
        mh_sleep_ms(5);
    if (atomic_load(&clients_working) < POLLERS + 1) {
        atomic_store(&stop_clients, 1);
        for (unsigned k = 0; k <= POLLERS; k++)
            pthread_join(th[k], NULL);
        fail_msg("only %d of the %d well-behaved clients were answered once, with no bad client "
                 "yet", atomic_load(&clients_working), POLLERS + 1);
    }

    int half[HALF_OPEN], slow[SLOW], noisy[NOISY];
    unsigned slow_at[SLOW] = {0};
    unsigned long opened = 0, bursts = 0, random_bytes = 0, slow_bytes = 0;
    for (unsigned i = 0; i < HALF_OPEN; i++)
        half[i] = -1;
    for (unsigned i = 0; i < SLOW; i++)
        slow[i] = -1;
    for (unsigned i = 0; i < NOISY; i++)
        noisy[i] = -1;
    long rss_warm = -1, rss_max = 0;
    int fds_max = 0;
    struct mh_deadline guard = mh_deadline_ms(240000);
    unsigned round = 0;
    for (; (round < ROUNDS_MIN || trig_finished + (trig_error[0] != 0) < MEASUREMENTS ||
            trig_finished < trig_accepted) && !mh_expired(&guard); round++) {
        for (unsigned i = 0; i < HALF_OPEN; i++)
            if (half[i] < 0 || gone(half[i]))
                half[i] = reconnect(half[i], &opened);
        for (unsigned i = 0; i < SLOW; i++) {
            if (slow[i] < 0 || gone(slow[i])) {
                slow[i] = reconnect(slow[i], &opened);
                slow_at[i] = 0;
            }
            /* a read request, a byte every 100 ms: 12 bytes would take 1.2 s */
            static const uint8_t rq[] = {0, 9, 0, 0, 0, 6, 1, 0x04, 0, 10, 0, 1};
            if (slow[i] >= 0 && round % 10 == i &&
                send(slow[i], rq + slow_at[i] % sizeof rq, 1, MSG_NOSIGNAL | MSG_DONTWAIT) == 1) {
                slow_at[i]++;
                slow_bytes++;
            }
        }
        for (unsigned i = 0; i < NOISY; i++) {
            if (noisy[i] < 0 || gone(noisy[i]))
                noisy[i] = reconnect(noisy[i], &opened);
            uint8_t junk[64];
            for (size_t b = 0; b < sizeof junk; b++)
                junk[b] = (uint8_t)next_rand();
            if (noisy[i] >= 0 && send(noisy[i], junk, sizeof junk, MSG_NOSIGNAL | MSG_DONTWAIT) > 0)
                random_bytes += sizeof junk;
        }
        if (round == 40 || round == 90) {
            /* the burst: BURST connections as fast as the kernel takes them, then all closed */
            static int burst[BURST];
            for (unsigned i = 0; i < BURST; i++)
                burst[i] = mh_connect(srv.port);
            for (unsigned i = 0; i < BURST; i++)
                if (burst[i] >= 0) {
                    close(burst[i]);
                    opened++;
                }
            bursts++;
        }
        if (atomic_load(&warmed_up)) {
            long rss = server_rss_kb();
            int fds = server_fds();
            if (rss_warm < 0)
                rss_warm = rss;
            if (rss > rss_max)
                rss_max = rss;
            if (fds > fds_max)
                fds_max = fds;
        }
        mh_sleep_ms(10);
    }
    atomic_store(&stop_clients, 1);
    for (unsigned k = 0; k <= POLLERS; k++)
        pthread_join(th[k], NULL);
    for (unsigned i = 0; i < HALF_OPEN; i++)
        if (half[i] >= 0)
            close(half[i]);
    for (unsigned i = 0; i < SLOW; i++)
        if (slow[i] >= 0)
            close(slow[i]);
    for (unsigned i = 0; i < NOISY; i++)
        if (noisy[i] >= 0)
            close(noisy[i]);
    /* every connection closed: the server's descriptors are back to those it started with */
    int fds_end = -1;
    struct mh_deadline settle = mh_deadline_ms(2000);
    while (!mh_expired(&settle) && (fds_end = server_fds()) != fds_idle)
        mh_sleep_ms(20);
    long rss_end = server_rss_kb();

    /* the well-behaved reads, all clients together */
    static long all[(POLLERS + 1) * LAT_CAP];
    size_t n = 0;
    unsigned long failures = trig_lat.failures;
    for (unsigned k = 0; k < POLLERS; k++) {
        memcpy(all + n, poll_lat[k].us, poll_lat[k].n * sizeof all[0]);
        n += poll_lat[k].n;
        failures += poll_lat[k].failures;
        if (poll_lat[k].failures)
            print_message("  poller %u: %s\n", k, poll_lat[k].what);
    }
    memcpy(all + n, trig_lat.us, trig_lat.n * sizeof all[0]);
    n += trig_lat.n;
    if (trig_lat.failures)
        print_message("  trigger: %s\n", trig_lat.what);
    assert_true(n > 0);
    qsort(all, n, sizeof all[0], cmp_long);
    double p50 = all[n / 2] / 1000.0, p99 = all[n * 99 / 100] / 1000.0, pmax = all[n - 1] / 1000.0;
    int rc = mh_stop(&srv, SIGTERM);
    char stop_line[512] = "";
    {
        FILE *f = fopen(srv.log, "r");
        char line[512];
        while (f && fgets(line, sizeof line, f))
            if (strstr(line, "stopped"))
                snprintf(stop_line, sizeof stop_line, "%s", line);
        if (f)
            fclose(f);
    }
    unsigned long long evicted = 0;
    const char *ev = strstr(stop_line, " refused, ");
    if (ev)
        sscanf(ev, " refused, %llu evicted", &evicted);
    print_message("  %u rounds: %lu bad connections opened (%lu bursts of %d), %lu random bytes, "
                  "%lu slow bytes\n", round, opened, bursts, BURST, random_bytes, slow_bytes);
    print_message("  well-behaved: %d pollers + 1 trigger, %zu reads, %lu failed; p50 %.2f ms, "
                  "p99 %.2f ms, max %.2f ms\n", POLLERS, n, failures, p50, p99, pmax);
    print_message("  trigger: %u measurements accepted, %u seen finished, %u busy refusals%s%s\n",
                  trig_accepted, trig_finished, trig_busy_refusals, trig_error[0] ? ": " : "",
                  trig_error);
    print_message("  server: %s", stop_line);
    print_message("  server RSS %ld kB after warm-up, max %ld, at the end %ld; descriptors %d "
                  "idle, max %d with the slots full, %d at the end\n", rss_warm, rss_max, rss_end,
                  fds_idle, fds_max, fds_end);
    assert_int_equal(rc, 0);
    assert_int_equal(failures, 0);
    assert_true(trig_error[0] == 0);
    assert_int_equal(trig_accepted, MEASUREMENTS);
    assert_int_equal(trig_finished, trig_accepted);
    assert_true(evicted > 100);          /* the slots were fought over */
    assert_true(bursts == 2);
    /* flat: the descriptors never past those at the start + 8 slots + the newcomer accepted
     * before its victim is closed, all back at the end; RSS within 256 kB of its value after
     * warm-up (the server allocates nothing while serving) */
    assert_true(fds_max <= fds_idle + 8 + 1);
    assert_int_equal(fds_end, fds_idle);
    assert_true(rss_warm > 0 && rss_max - rss_warm <= 256 && rss_end - rss_warm <= 256);
    assert_true(all[n * 99 / 100] < P99_LIMIT_US);
}

int main(void)
{
    signal(SIGPIPE, SIG_IGN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_teardown(test_soak, teardown),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
