/* build/phasecam serve against real Modbus clients that no one here wrote: mbpoll (Debian,
 * libmodbus underneath) and pymodbus (Debian's python3-pymodbus: 3.0 in Debian 12, 3.8 in
 * Debian 13; run by /usr/bin/python3 from tests/modbus/pymodbus_client.py), over TCP and over RTU
 * on a pseudo-terminal pair made by socat. Each reads the identity, writes settings, starts a
 * measurement on the simulated board, waits for it and reads the whole result back; p is
 * compared here with the scene's truth.
 *
 * Truth: Henyey-Greenstein with the scene's g, normalised to 4 pi over the sphere (the map's
 * normalisation), computed here from the formula, not by the simulator or the pipeline.
 * Tolerances: the core issue's for a 12-bit scene (tests/test_recovery.c): RMS of log p with the
 * scale removed at most 3 % over 1.5-35 degrees, every bin there valid; and the median relative
 * error of p over all valid bins, with the map's own normalisation, at most 3 %.
 *
 * A missing client is a failure that says to run `make deps`, never a skip. Every server listens
 * on 127.0.0.1 port 0 (the kernel picks a free port, which the server prints), so parallel runs
 * cannot collide. Latencies are printed, not asserted beyond liveness bounds. */
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <termios.h>
#include <cmocka.h>

#include "modbus/harness.h"
#include "mb_validate.h"
#include "regmap.h"
#include "testutil.h"

#define PYTHON "/usr/bin/python3"
#define PM_CLIENT "tests/modbus/pymodbus_client.py"
#define SCENE_TCP "tests/scenes/hg09_12bit.scene"
#define SCENE_RTU "tests/scenes/hg08_12bit.scene"
#define RTU_BAUD "19200"
#define TOL 0.03

static struct mh_server srv;
static pid_t socat_pid, client_pid;
static char pty_dir[64], pty_srv[96], pty_cli[96], out_path[96], text[65536];

/* ---- tools: present, or a failure naming the fix ---- */
static int have_program(const char *const *argv)
{
    char log[] = "/tmp/phasecam-tool-XXXXXX";
    int fd = mkstemp(log);
    if (fd < 0)
        return 0;
    close(fd);
    int rc = mh_run(argv, log, 20);
    unlink(log);
    return rc == 0;
}

static void need_clients(int want_socat)
{
    static const char *const mbpoll_v[] = {"mbpoll", "-V", NULL};
    static const char *const pm[] = {PYTHON, "-c", "import pymodbus, serial", NULL};
    static const char *const socat_v[] = {"socat", "-V", NULL};
    if (!have_program(mbpoll_v))
        fail_msg("mbpoll is missing: run `make deps` (DEB_PACKAGES in proto/proto.mk)");
    if (!have_program(pm))
        fail_msg(PYTHON " cannot import pymodbus and serial: run `make deps` (python3-pymodbus, "
                 "python3-serial)");
    if (want_socat && !have_program(socat_v))
        fail_msg("socat is missing: run `make deps`");
}

/* ---- a pseudo-terminal pair: the server opens pty_srv, clients pty_cli ---- */
/* socat with the two pty ends at pty_srv and pty_cli, its output dropped. */
static void socat_spawn(void)
{
    char a[160], b[160];
    snprintf(a, sizeof a, "pty,raw,echo=0,link=%s", pty_srv);
    snprintf(b, sizeof b, "pty,raw,echo=0,link=%s", pty_cli);
    pid_t parent = getpid(), pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        mh_die_with_parent(parent);
        int nul = open("/dev/null", O_RDWR);
        dup2(nul, 0);
        dup2(nul, 1);
        dup2(nul, 2);
        execlp("socat", "socat", a, b, (char *)NULL);
        _exit(127);
    }
    socat_pid = pid;
}

static void socat_start(void)
{
    snprintf(pty_dir, sizeof pty_dir, "/tmp/phasecam-rtu-XXXXXX");
    if (!mkdtemp(pty_dir))
        fail_msg("mkdtemp: %s", strerror(errno));
    snprintf(pty_srv, sizeof pty_srv, "%s/srv", pty_dir);
    snprintf(pty_cli, sizeof pty_cli, "%s/cli", pty_dir);
    socat_spawn();
    uint64_t end = mh_now_ms() + 5000;
    struct stat st;
    while ((stat(pty_srv, &st) != 0 || stat(pty_cli, &st) != 0) && mh_now_ms() < end)
        mh_sleep_ms(10);
    if (stat(pty_srv, &st) != 0 || stat(pty_cli, &st) != 0)
        fail_msg("socat made no pseudo-terminal pair in 5 s");
}

/* socat again on the same paths (the server's device comes back, as a replugged adapter). */
static void socat_restart(void)
{
    if (socat_pid > 0) {
        kill(socat_pid, SIGTERM);
        waitpid(socat_pid, NULL, 0);
        socat_pid = 0;
    }
    unlink(pty_srv);
    unlink(pty_cli);
    socat_spawn();
}

static void socat_stop(void)
{
    if (socat_pid > 0) {
        kill(socat_pid, SIGTERM);
        waitpid(socat_pid, NULL, 0);
        socat_pid = 0;
    }
    if (pty_dir[0]) {
        unlink(pty_srv);
        unlink(pty_cli);
        rmdir(pty_dir);
        pty_dir[0] = '\0';
    }
}

static int teardown(void **state)
{
    (void)state;
    if (getenv("MH_VERBOSE"))
        mh_dump_log(&srv);
    if (client_pid > 0) {
        kill(client_pid, SIGKILL);
        waitpid(client_pid, NULL, 0);
        client_pid = 0;
    }
    mh_cleanup(&srv);
    socat_stop();
    if (out_path[0])
        unlink(out_path);
    out_path[0] = '\0';
    return 0;
}

static void new_out_path(void)
{
    snprintf(out_path, sizeof out_path, "/tmp/phasecam-client-XXXXXX");
    int fd = mkstemp(out_path);
    assert_true(fd >= 0);
    close(fd);
}

/* The server with the simulated board; RTU on pty_srv (no parity: see MODBUS-NOTES) if rtu. */
static void start_server(const char *scene, int rtu, const char *de)
{
    const char *args[16];
    int n = 0;
    args[n++] = "--board";
    args[n++] = MH_BOARD;
    args[n++] = "--scene";
    args[n++] = scene;
    if (rtu) {
        args[n++] = "--rtu";
        args[n++] = pty_srv;
        args[n++] = "--rtu-parity";
        args[n++] = "none";
        if (de) {
            args[n++] = "--rtu-de";
            args[n++] = de;
        }
    }
    args[n] = NULL;
    if (mh_start_ex(&srv, args, 0, rtu, 0) != 0)
        fail_msg("server did not start");
}

static void read_text(const char *path)
{
    FILE *f = fopen(path, "r");
    size_t n = f ? fread(text, 1, sizeof text - 1, f) : 0;
    text[n] = '\0';
    if (f)
        fclose(f);
}

/* ---- the truth ---- */
static double scene_hg_g(const char *scene)
{
    FILE *f = fopen(scene, "r");
    if (!f)
        fail_msg("cannot open %s", scene);
    char line[256];
    double g = NAN;
    while (fgets(line, sizeof line, f))
        if (sscanf(line, "medium = hg %lf", &g) == 1)
            break;
    fclose(f);
    if (!isfinite(g))
        fail_msg("%s: expected a line `medium = hg G`", scene);
    return g;
}

static double hg_truth(double g, double theta_deg)
{
    double c = cos(theta_deg * M_PI / 180.0), d = 1.0 + g * g - 2.0 * g * c;
    return (1.0 - g * g) / (d * sqrt(d));
}

struct result {
    unsigned bins, seq;
    double hg_g;
    double theta[MB_MAX_BINS], p[MB_MAX_BINS];
    int valid[MB_MAX_BINS];
};
static struct result res, res2;

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void expect_truth(const struct result *r, const char *scene, const char *who)
{
    double g = scene_hg_g(scene);
    static double rel[MB_MAX_BINS], truth[MB_MAX_BINS];
    static uint8_t use[MB_MAX_BINS];
    size_t nv = 0, in_range = 0, in_range_valid = 0;
    for (unsigned i = 0; i < r->bins; i++) {
        truth[i] = hg_truth(g, r->theta[i]);
        int in = r->theta[i] >= 1.5 && r->theta[i] <= 35.0;
        use[i] = (uint8_t)(in && r->valid[i]);
        in_range += (size_t)in;
        in_range_valid += use[i];
        if (r->valid[i]) {
            if (!isfinite(r->p[i]))
                fail_msg("%s: valid bin %u has p %g", who, i, r->p[i]);
            rel[nv++] = fabs(r->p[i] / truth[i] - 1.0);
        }
    }
    assert_true(nv > r->bins / 2);
    qsort(rel, nv, sizeof rel[0], cmp_double);
    size_t used = 0;
    double rms = tu_rms_log_error(r->p, truth, use, r->bins, &used);
    print_message("  %s: result %u, %u bins, %zu valid, g %.4f (scene %.2f); median |p/truth - 1| "
                  "%.2f %% over valid bins; RMS log error (scale removed) %.2f %% over 1.5-35 deg, "
                  "%zu/%zu valid (tolerance 3 %%)\n", who, r->seq, r->bins, nv, r->hg_g, g,
                  100.0 * rel[nv / 2], 100.0 * rms, in_range_valid, in_range);
    assert_true(in_range > 10);
    assert_int_equal(in_range_valid, in_range);
    assert_true(rms <= TOL);
    assert_true(rel[nv / 2] <= TOL);
    assert_true(fabs(r->hg_g - g) < 0.02);
}

/* ---- mbpoll ---- */
struct link {
    int rtu;
    uint16_t port;
};

/* One mbpoll run: reads `count` values of `type` from `ref` (PDU addressing, -0), or writes
 * `values` there. Read values into out (cap of them; NAN where none came). mbpoll's exit
 * status; its output is in `text`. */
static int mbpoll(const struct link *l, const char *type, unsigned ref, unsigned count,
                  const char *const *values, double *out, size_t cap)
{
    if (out && count > cap)
        fail_msg("mbpoll -r %u: %u values asked into room for %zu", ref, count, cap);
    char port[16], refs[16], cnt[16];
    snprintf(port, sizeof port, "%u", (unsigned)l->port);
    snprintf(refs, sizeof refs, "%u", ref);
    snprintf(cnt, sizeof cnt, "%u", count);
    const char *argv[64];
    int n = 0;
    argv[n++] = "mbpoll";
    argv[n++] = "-m";
    argv[n++] = l->rtu ? "rtu" : "tcp";
    if (l->rtu) {
        argv[n++] = "-b";
        argv[n++] = RTU_BAUD;
        argv[n++] = "-P";
        argv[n++] = "none";
    } else {
        argv[n++] = "-p";
        argv[n++] = port;
    }
    argv[n++] = "-a";
    argv[n++] = "1";
    argv[n++] = "-0";
    argv[n++] = "-1";
    argv[n++] = "-q";
    argv[n++] = "-o";
    argv[n++] = "2";
    argv[n++] = "-t";
    argv[n++] = type;
    if (strchr(type, ':') && strcmp(type + strlen(type) - 4, ":hex") != 0)
        argv[n++] = "-B"; /* 32-bit values: high word first (ABCD), as the map says */
    argv[n++] = "-r";
    argv[n++] = refs;
    if (!values) {
        argv[n++] = "-c";
        argv[n++] = cnt;
    }
    argv[n++] = l->rtu ? pty_cli : "127.0.0.1";
    for (int i = 0; values && values[i] && n < 62; i++)
        argv[n++] = values[i];
    argv[n] = NULL;
    char log[] = "/tmp/phasecam-mbpoll-XXXXXX";
    int fd = mkstemp(log);
    assert_true(fd >= 0);
    close(fd);
    int rc = mh_run(argv, log, 20);
    read_text(log);
    unlink(log);
    if (values || !out)
        return rc;
    unsigned step = strstr(type, ":float") || strstr(type, ":int") ? 2 : 1;
    for (unsigned i = 0; i < count; i++)
        out[i] = NAN;
    unsigned got = 0;
    for (const char *t = text; (t = strchr(t, '[')) != NULL; t++) {
        unsigned a;
        int used = 0;
        if (sscanf(t, "[%u]:%n", &a, &used) != 1 || used == 0 || a < ref)
            continue;
        unsigned i = (a - ref) / step;
        if (i < count) {
            out[i] = strtod(t + used, NULL);
            got++;
        }
    }
    return rc == 0 && got != count ? -2 : rc;
}

/* out: an array (its length bounds count) */
#define MBPOLL_READ(l, type, ref, count, out) \
    MBPOLL_READ_N(l, type, ref, count, out, sizeof(out) / sizeof((out)[0]))
#define MBPOLL_READ_N(l, type, ref, count, out, cap) \
    do { \
        int rc_ = mbpoll(l, type, ref, count, NULL, out, cap); \
        if (rc_ != 0) \
            fail_msg("mbpoll -t %s -r %u -c %u: exit %d: %s", type, (unsigned)(ref), \
                     (unsigned)(count), rc_, text); \
    } while (0)
#define MBPOLL_WRITE(l, type, ref, ...) \
    do { \
        int rc_ = mbpoll(l, type, ref, 0, (const char *const[]){__VA_ARGS__, NULL}, NULL, 0); \
        if (rc_ != 0) \
            fail_msg("mbpoll write -t %s -r %u: exit %d: %s", type, (unsigned)(ref), rc_, text); \
    } while (0)

/* A write that must fail with this exception, by the name libmodbus gives it. */
static void mbpoll_refused(const struct link *l, const char *type, unsigned ref,
                           const char *value, const char *exception)
{
    int rc = value ? mbpoll(l, type, ref, 0, (const char *const[]){value, NULL}, NULL, 0)
                   : mbpoll(l, type, ref, 1, NULL, NULL, 0);
    if (rc != 1 || !strstr(text, exception))
        fail_msg("mbpoll -t %s -r %u %s: expected exit 1 and \"%s\", got exit %d: %s", type, ref,
                 value ? value : "(read)", exception, rc, text);
}

/* A table of n values (floats: 62 a run, 16-bit and bits: 125) into out. */
static void mbpoll_table(const struct link *l, const char *type, unsigned base, unsigned n,
                         double *out)
{
    unsigned step = strstr(type, ":float") ? 2 : 1, per = step == 2 ? 62 : 125;
    for (unsigned i = 0; i < n; i += per) {
        unsigned k = n - i < per ? n - i : per;
        MBPOLL_READ_N(l, type, base + i * step, k, out + i, n - i);
    }
}

/* The integrator's whole session with mbpoll alone. */
static void mbpoll_session(const struct link *l, unsigned bins, unsigned seq, struct result *r)
{
    double v[8];
    /* identity: magic "PCAM" in two registers, then as one ABCD 32-bit value */
    MBPOLL_READ(l, "3", 0, 6, v);
    assert_true(v[0] == 0x5043 && v[1] == 0x414D);
    assert_true(v[2] == MB_MAP_VERSION && v[5] == MB_MAX_BINS);
    MBPOLL_READ(l, "3:int", 0, 1, v);
    assert_true(v[0] == (double)MB_MAGIC);
    if (l->rtu) {
        /* Report Server ID (mbpoll -u, RTU only): ours, not libmodbus's version */
        assert_int_equal(mbpoll(l, "3", 0, 1, (const char *const[]){"-u", NULL}, NULL, 0), 0);
        if (!strstr(text, "Id    : 0x01") || !strstr(text, "Status: On") ||
            !strstr(text, "phasecam 0.1.0 map 1"))
            fail_msg("mbpoll -u: %s", text);
    }

    /* settings, read back; out-of-range and read-only writes refused with the map's codes */
    MBPOLL_WRITE(l, "4:float", 10, "50", "0.05");
    char b[16];
    snprintf(b, sizeof b, "%u", bins);
    MBPOLL_WRITE(l, "4", 14, b, "1");
    MBPOLL_READ(l, "4:float", 10, 2, v);
    assert_true(v[0] == 50.0 && fabs(v[1] - 0.05) < 1e-7);
    MBPOLL_READ(l, "4", 14, 2, v);
    assert_true(v[0] == bins && v[1] == 1);
    mbpoll_refused(l, "4", 14, "7", "Illegal data value");    /* 7 bins */
    mbpoll_refused(l, "4:float", 10, "0", "Illegal data value"); /* depth 0 */
    mbpoll_refused(l, "4", 2, "1", "Illegal data address");  /* command_ack_h is read-only */
    mbpoll_refused(l, "0", 0, NULL, "Illegal function");     /* no coils */
    MBPOLL_READ(l, "4", 14, 1, v);
    assert_true(v[0] == bins);

    /* measure: command and command_seq in one write; command_ack echoes the sequence */
    MBPOLL_READ(l, "3", 100, 1, v);
    unsigned before = (unsigned)v[0];
    char s[16];
    snprintf(s, sizeof s, "%u", seq);
    MBPOLL_WRITE(l, "4", 0, "1", s);
    MBPOLL_READ(l, "3", 10, 4, v);
    assert_true(v[3] == seq);
    struct mh_deadline end = mh_deadline_ms(60000);
    unsigned status = (unsigned)v[0], polls = 0;
    while (!(status & (MB_STATUS_DONE | MB_STATUS_FAULT)) && !mh_expired(&end)) {
        mh_sleep_ms(50);
        MBPOLL_READ(l, "3", 10, 1, v);
        status = (unsigned)v[0];
        polls++;
    }
    if (!(status & MB_STATUS_DONE))
        fail_msg("status 0x%04x after %u polls: expected done", status, polls);

    /* the result, result_seq before and after */
    for (int attempt = 0;; attempt++) {
        MBPOLL_READ(l, "3", 100, 2, v);
        r->seq = (unsigned)v[0];
        r->bins = (unsigned)v[1];
        assert_true(r->bins == bins);
        MBPOLL_READ(l, "3:float", 106, 1, v);
        r->hg_g = v[0];
        static double t[MB_MAX_BINS];
        mbpoll_table(l, "3:float", MB_TABLE_THETA_ADDR, bins, r->theta);
        mbpoll_table(l, "3:float", MB_TABLE_P_ADDR, bins, r->p);
        mbpoll_table(l, "1", MB_TABLE_VALID_ADDR, bins, t);
        for (unsigned i = 0; i < bins; i++)
            r->valid[i] = t[i] == 1.0;
        MBPOLL_READ(l, "3", 100, 1, v);
        if ((unsigned)v[0] == r->seq)
            break;
        assert_true(attempt < 2);
    }
    assert_int_equal(r->seq, (before + 1) & 0xFFFF);
}

/* ---- pymodbus ---- */
static const char *kv(const char *key)
{
    static char val[256];
    size_t kl = strlen(key);
    for (const char *t = text; *t; t = strchr(t, '\n') ? strchr(t, '\n') + 1 : t + strlen(t)) {
        if (!strncmp(t, key, kl) && t[kl] == '=') {
            size_t n = strcspn(t + kl + 1, "\n");
            if (n >= sizeof val)
                n = sizeof val - 1;
            memcpy(val, t + kl + 1, n);
            val[n] = '\0';
            return val;
        }
    }
    fail_msg("pymodbus_client printed no %s", key);
    return "";
}
static long kv_long(const char *key) { return strtol(kv(key), NULL, 0); }
static double kv_double(const char *key) { return strtod(kv(key), NULL); }

static void pm_args(const char **argv, const char *mode, const char *where, const char *num,
                    const char *bins, const char *seq)
{
    int n = 0;
    argv[n++] = PYTHON;
    argv[n++] = PM_CLIENT;
    argv[n++] = mode;
    argv[n++] = where;
    argv[n++] = num;
    argv[n++] = out_path;
    argv[n++] = "--bins";
    argv[n++] = bins;
    argv[n++] = "--seq";
    argv[n++] = seq;
    argv[n] = NULL;
}

/* What pymodbus_client.py wrote: the protocol checks, then the result into r. */
static void pm_check(unsigned bins, unsigned seq, struct result *r, const char *who)
{
    read_text(out_path);
    assert_string_equal(kv("magic"), "0x5043414D");
    assert_int_equal(kv_long("map_version"), MB_MAP_VERSION);
    assert_int_equal(kv_long("fw_version"), 0x000100);
    assert_int_equal(kv_long("max_bins"), MB_MAX_BINS);
    assert_string_equal(kv("vendor"), MB_ID_VENDOR);
    assert_string_equal(kv("product_code"), MB_ID_PRODUCT_CODE);
    assert_string_equal(kv("revision"), "0.1.0");
    assert_string_equal(kv("server_id"), "phasecam 0.1.0 map 1");
    assert_int_equal(kv_long("server_id_unit"), 1);
    assert_int_equal(kv_long("server_id_run"), 0xFF);
    assert_int_equal(kv_long("ex_coils"), MB_EX_ILLEGAL_FUNCTION);
    assert_int_equal(kv_long("ex_bins_7"), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(kv_long("ex_write_ack"), MB_EX_ILLEGAL_ADDRESS);
    assert_int_equal(kv_long("ex_unmapped"), MB_EX_ILLEGAL_ADDRESS);
    assert_int_equal(kv_long("ex_command_99"), MB_EX_ILLEGAL_VALUE);
    assert_true(kv_double("depth_mm") == 50.0 && kv_double("pixel_mm") == 0.05);
    assert_int_equal(kv_long("bin_count"), bins);
    assert_int_equal(kv_long("frames_averaged"), 1);
    assert_int_equal(kv_long("ex_light_black"), MB_EX_ILLEGAL_VALUE);
    assert_string_equal(kv("light_color_green"), "0x00FF00");
    assert_string_equal(kv("label"), "pymodbus sample #1");
    assert_int_equal(kv_long("ex_label_control"), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(kv_long("command_ack"), seq);
    assert_int_equal(kv_long("busy_after_command"), 1);
    long st = kv_long("status");
    assert_true((st & MB_STATUS_DONE) && (st & MB_STATUS_RESULT_VALID) && !(st & MB_STATUS_FAULT));
    assert_int_equal(kv_long("error_code"), 0);
    r->seq = (unsigned)kv_long("result_seq");
    assert_int_equal(r->seq, (kv_long("result_seq_before") + 1) & 0xFFFF);
    r->bins = (unsigned)kv_long("bins");
    assert_int_equal(r->bins, bins);
    r->hg_g = kv_double("hg_g");
    unsigned rows = 0;
    for (const char *t = strstr(text, "bin="); t; t = strstr(t + 1, "\nbin=")) {
        if (*t == '\n')
            t++;
        unsigned i, valid, flags;
        double th, p, pe;
        if (sscanf(t, "bin=%u,%lf,%lf,%lf,%u,%u", &i, &th, &p, &pe, &valid, &flags) != 6 ||
            i >= MB_MAX_BINS)
            fail_msg("pymodbus_client: bad row %.60s", t);
        r->theta[i] = th;
        r->p[i] = p;
        r->valid[i] = (int)valid;
        rows++;
    }
    assert_int_equal(rows, bins);
    if (strstr(text, "busy_latency_median_ms="))
        print_message("  %s: %ld status reads while busy, round trip median %.3f ms, max %.3f ms "
                      "(pymodbus, Python included)\n", who, kv_long("busy_reads"),
                      kv_double("busy_latency_median_ms"), kv_double("busy_latency_max_ms"));
}

static void pm_session(const char *mode, const char *where, const char *num, unsigned bins,
                       unsigned seq, struct result *r, const char *who)
{
    new_out_path();
    char b[16], s[16];
    snprintf(b, sizeof b, "%u", bins);
    snprintf(s, sizeof s, "%u", seq);
    const char *argv[16];
    pm_args(argv, mode, where, num, b, s);
    char log[] = "/tmp/phasecam-pymodbus-XXXXXX";
    int fd = mkstemp(log);
    assert_true(fd >= 0);
    close(fd);
    int rc = mh_run(argv, log, 120);
    if (rc != 0) {
        mh_dump_file(log, "pymodbus");
        mh_dump_log(&srv);
        unlink(log);
        fail_msg("pymodbus_client.py %s exit %d", mode, rc);
    }
    unlink(log);
    pm_check(bins, seq, r, who);
}

/* ---- the four client sessions ---- */
static void test_mbpoll_tcp(void **state)
{
    (void)state;
    need_clients(0);
    start_server(SCENE_TCP, 0, NULL);
    struct link l = {0, srv.port};
    mbpoll_session(&l, 192, 31, &res);
    expect_truth(&res, SCENE_TCP, "mbpoll tcp");
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

static void test_pymodbus_tcp(void **state)
{
    (void)state;
    need_clients(0);
    start_server(SCENE_TCP, 0, NULL);
    char port[16];
    snprintf(port, sizeof port, "%u", (unsigned)srv.port);
    pm_session("tcp", "127.0.0.1", port, 200, 4242, &res, "pymodbus tcp");
    expect_truth(&res, SCENE_TCP, "pymodbus tcp");
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

static void test_pymodbus_rtu(void **state)
{
    (void)state;
    need_clients(1);
    socat_start();
    start_server(SCENE_RTU, 1, NULL);
    pm_session("rtu", pty_cli, RTU_BAUD, 256, 77, &res, "pymodbus rtu");
    expect_truth(&res, SCENE_RTU, "pymodbus rtu");
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    /* the line stayed open: no "end of file", no reopen */
    assert_false(mh_log_contains(&srv, "opening it again"));
}

static void test_mbpoll_rtu(void **state)
{
    (void)state;
    need_clients(1);
    socat_start();
    start_server(SCENE_RTU, 1, NULL);
    struct link l = {1, 0};
    mbpoll_session(&l, 128, 9, &res);
    expect_truth(&res, SCENE_RTU, "mbpoll rtu");
    assert_int_equal(mh_stop(&srv, SIGINT), 0);
    assert_true(mh_log_contains(&srv, "stopped by SIGINT: light off"));
    assert_false(mh_log_contains(&srv, "opening it again"));
}

/* ---- the map as integrators import it: every row of registers.csv asked of the server ---- */
static void test_pymodbus_imports_map(void **state)
{
    (void)state;
    need_clients(0);
    start_server(SCENE_TCP, 0, NULL);
    new_out_path();
    char port[16];
    snprintf(port, sizeof port, "%u", (unsigned)srv.port);
    const char *argv[] = {PYTHON, PM_CLIENT, "tcp", "127.0.0.1", port, out_path, "--check-map",
                          "proto/registers.csv", "proto/commands.csv", NULL};
    char log[] = "/tmp/phasecam-pymodbus-XXXXXX";
    int fd = mkstemp(log);
    assert_true(fd >= 0);
    close(fd);
    int rc = mh_run(argv, log, 60);
    if (rc != 0) {
        mh_dump_file(log, "pymodbus");
        unlink(log);
        fail_msg("pymodbus_client.py --check-map: exit %d", rc);
    }
    unlink(log);
    read_text(out_path);
    assert_int_equal(kv_long("map_rows"), MB_R_COUNT);
    assert_string_equal(kv("commands"), "measure=1,capture_reference=2,abort=3,reset=4");
    print_message("  registers.csv: %ld rows, %ld reads answered, %ld requests refused as the map "
                  "says, %ld settings written back\n", kv_long("map_rows"), kv_long("map_reads"),
                  kv_long("map_refused"), kv_long("map_writes"));
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* ---- several clients at once, TCP and RTU: all answered, all see the same result ---- */
static void test_clients_together(void **state)
{
    (void)state;
    need_clients(1);
    socat_start();
    start_server(SCENE_TCP, 1, NULL);
    char port[16];
    snprintf(port, sizeof port, "%u", (unsigned)srv.port);
    new_out_path();
    const char *argv[16];
    pm_args(argv, "tcp", "127.0.0.1", port, "256", "500");
    char log[] = "/tmp/phasecam-pymodbus-XXXXXX";
    int lfd = mkstemp(log);
    assert_true(lfd >= 0);
    pid_t parent = getpid(), pm = fork();
    assert_true(pm >= 0);
    if (pm == 0) {
        mh_die_with_parent(parent);
        dup2(lfd, 1);
        dup2(lfd, 2);
        execv(argv[0], (char *const *)argv);
        _exit(127);
    }
    client_pid = pm;
    close(lfd);
    /* meanwhile: mbpoll over TCP and over RTU, and a raw client, each asking again and again */
    struct link tcp = {0, srv.port}, rtu = {1, 0};
    int raw = mh_connect(srv.port);
    assert_true(raw >= 0);
    unsigned n_tcp = 0, n_rtu = 0, n_raw = 0, busy_seen = 0;
    int st = 0;
    pid_t done = 0;
    struct mh_deadline end = mh_deadline_ms(90000);
    while ((done = waitpid(pm, &st, WNOHANG)) == 0 && !mh_expired(&end)) {
        double v[6];
        MBPOLL_READ(&tcp, "3", 0, 6, v);
        assert_true(v[0] == 0x5043 && v[1] == 0x414D);
        n_tcp++;
        MBPOLL_READ(&rtu, "3", 10, 4, v);
        busy_seen += ((unsigned)v[0] & MB_STATUS_BUSY) != 0;
        n_rtu++;
        for (int k = 0; k < 20; k++) {
            uint16_t w[22];
            assert_int_equal(mh_read(raw, 4, 100, 22, w), 0);
            n_raw++;
        }
    }
    if (done == pm)
        client_pid = 0;
    if (done != pm) {
        fail_msg("pymodbus_client.py did not finish within 90 s of the server's CPU time");
    }
    if (!WIFEXITED(st) || WEXITSTATUS(st) != 0) {
        mh_dump_file(log, "pymodbus");
        unlink(log);
        fail_msg("pymodbus_client.py failed while others asked too");
    }
    unlink(log);
    pm_check(256, 500, &res, "pymodbus tcp among mbpoll tcp, mbpoll rtu and a raw client");
    print_message("  meanwhile answered: %u mbpoll tcp, %u mbpoll rtu (%u saw busy), %u raw "
                  "requests\n", n_tcp, n_rtu, busy_seen, n_raw);
    assert_true(n_tcp > 0 && n_rtu > 0 && n_raw > 0);
    /* the same result over RTU by mbpoll, to mbpoll's 6 printed digits */
    double v[2];
    MBPOLL_READ(&rtu, "3", 100, 2, v);
    assert_true((unsigned)v[0] == res.seq && (unsigned)v[1] == res.bins);
    mbpoll_table(&rtu, "3:float", MB_TABLE_P_ADDR, res.bins, res2.p);
    for (unsigned i = 0; i < res.bins; i++)
        if (!(isnan(res.p[i]) && isnan(res2.p[i])) &&
            !(fabs(res2.p[i] - res.p[i]) <= 1e-5 * fabs(res.p[i]) + 1e-30))
            fail_msg("p[%u]: pymodbus over tcp %.9g, mbpoll over rtu %.9g", i, res.p[i],
                     res2.p[i]);
    expect_truth(&res, SCENE_TCP, "pymodbus tcp, shared server");
    close(raw);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* ---- RTU frames by hand: what libmodbus 3.1.6 gets wrong on a serial line ---- */
static int rtu_fd = -1;


static void rtu_open_cli(void)
{
    rtu_fd = open(pty_cli, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    assert_true(rtu_fd >= 0);
    struct termios t;
    assert_int_equal(tcgetattr(rtu_fd, &t), 0);
    cfmakeraw(&t);
    cfsetispeed(&t, B19200);
    cfsetospeed(&t, B19200);
    assert_int_equal(tcsetattr(rtu_fd, TCSANOW, &t), 0);
}

/* Sends an ADU (the CRC appended unless bad_crc), collects the answer for up to wait_ms (or
 * until `expect` bytes came). The bytes received. */
static int rtu_xfer(const uint8_t *adu, size_t n, int bad_crc, uint8_t *rsp, size_t expect,
                    unsigned wait_ms)
{
    uint8_t f[260];
    memcpy(f, adu, n);
    uint16_t c = tu_crc16(adu, n);
    f[n] = (uint8_t)(c & 0xFF);
    f[n + 1] = (uint8_t)((c >> 8) ^ (bad_crc ? 0x5A : 0));
    assert_int_equal(write(rtu_fd, f, n + 2), (ssize_t)(n + 2));
    size_t have = 0;
    uint64_t end = mh_now_ms() + wait_ms;
    while (have < expect && mh_now_ms() < end) {
        struct pollfd pf = {rtu_fd, POLLIN, 0};
        if (poll(&pf, 1, 10) > 0) {
            ssize_t r = read(rtu_fd, rsp + have, 256 - have);
            if (r > 0)
                have += (size_t)r;
        }
    }
    return (int)have;
}
#define RTU(bad, rsp, expect, wait, ...) \
    rtu_xfer((const uint8_t[]){__VA_ARGS__}, sizeof((const uint8_t[]){__VA_ARGS__}), bad, rsp, \
             expect, wait)

static void expect_crc_ok(const uint8_t *r, int n)
{
    assert_true(n >= 4);
    uint16_t c = tu_crc16(r, (size_t)n - 2);
    assert_true(r[n - 2] == (c & 0xFF) && r[n - 1] == (c >> 8));
}

static void test_rtu_frames(void **state)
{
    (void)state;
    need_clients(1);
    socat_start();
    start_server(SCENE_TCP, 1, NULL);
    rtu_open_cli();
    uint8_t r[256];
    /* identity */
    int n = RTU(0, r, 17, 1000, 1, 0x04, 0, 0, 0, 6);
    assert_int_equal(n, 17);
    expect_crc_ok(r, n);
    assert_true(r[0] == 1 && r[1] == 4 && r[2] == 12 && r[3] == 0x50 && r[4] == 0x43);
    /* function 07: an exception 01 at once (libmodbus 3.1.6 would not answer at all) */
    uint64_t t0 = mh_now_us();
    n = RTU(0, r, 5, 1000, 1, 0x07);
    double ms = (double)(mh_now_us() - t0) / 1000.0;
    assert_int_equal(n, 5);
    expect_crc_ok(r, n);
    assert_true(r[1] == 0x87 && r[2] == 1);
    print_message("  rtu: exception 01 to function 07 in %.2f ms\n", ms);
    assert_true(ms < 500.0);
    /* bad quantity: exception 03 at once (libmodbus sleeps before its own) */
    n = RTU(0, r, 5, 1000, 1, 0x04, 0, 0, 0, 200);
    assert_true(n == 5 && r[1] == 0x84 && r[2] == 3);
    /* an unknown function that cannot be framed by its code: framed by the silence after it */
    n = RTU(0, r, 5, 1000, 1, 0x41, 1, 2, 3);
    assert_true(n == 5 && r[1] == 0xC1 && r[2] == 1);
    /* Read Device Identification (libmodbus sees a CRC error here), Report Server ID */
    n = RTU(0, r, 255, 300, 1, 0x2B, 0x0E, 1, 0);
    expect_crc_ok(r, n);
    assert_true(r[1] == 0x2B && r[2] == 0x0E && r[7] == 3 && r[9] == 8);
    assert_memory_equal(r + 10, "phasecam", 8);
    n = RTU(0, r, 255, 300, 1, 0x11);
    expect_crc_ok(r, n);
    assert_true(r[1] == 0x11 && r[3] == 1 && r[4] == 0xFF);
    assert_memory_equal(r + 5, "phasecam 0.1.0 map 1", 20);
    /* another unit and a bad CRC: silence; the next good request is answered */
    assert_int_equal(RTU(0, r, 1, 200, 2, 0x04, 0, 0, 0, 1), 0);
    assert_int_equal(RTU(1, r, 1, 200, 1, 0x04, 0, 0, 0, 1), 0);
    n = RTU(0, r, 7, 1000, 1, 0x04, 0, 2, 0, 1);
    assert_true(n == 7 && r[4] == MB_MAP_VERSION);
    /* broadcast (unit 0): a valid write acts, nothing answers; a bad one does nothing */
    assert_int_equal(RTU(0, r, 1, 200, 0, 0x06, 0, 14, 0, 100), 0);
    assert_int_equal(RTU(0, r, 1, 200, 0, 0x06, 0, 14, 0, 7), 0);
    n = RTU(0, r, 7, 1000, 1, 0x03, 0, 14, 0, 1);
    assert_true(n == 7 && r[3] == 0 && r[4] == 100);
    /* a frame in two pieces 5 ms apart (a USB adapter's burst) is one frame */
    {
        uint8_t f[8] = {1, 0x04, 0, 2, 0, 1};
        uint16_t c = tu_crc16(f, 6);
        f[6] = (uint8_t)(c & 0xFF);
        f[7] = (uint8_t)(c >> 8);
        assert_int_equal(write(rtu_fd, f, 3), 3);
        mh_sleep_ms(5);
        assert_int_equal(write(rtu_fd, f + 3, 5), 5);
        n = 0;
        uint64_t end = mh_now_ms() + 1000;
        while (n < 7 && mh_now_ms() < end) {
            ssize_t k = read(rtu_fd, r + n, sizeof r - (size_t)n);
            if (k > 0)
                n += (int)k;
            else
                mh_sleep_ms(2);
        }
        assert_true(n == 7 && r[4] == MB_MAP_VERSION);
    }
    /* garbage on the line (an incomplete frame), then silence: the silence ends it, and the
     * next request is a frame of its own */
    assert_int_equal(write(rtu_fd, "\x01\x10\xff\xff\xff\xff", 6), 6);
    mh_sleep_ms(100);
    n = RTU(0, r, 7, 1000, 1, 0x04, 0, 2, 0, 1);
    assert_true(n == 7 && r[4] == MB_MAP_VERSION);
    close(rtu_fd);
    rtu_fd = -1;
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* A raw RTU master in a thread (no cmocka asserts here): reads input 4000+125 until told. */
static atomic_int rtu_load_stop; /* the clients' threads read it */
static unsigned long rtu_load_answers, rtu_load_errors;

static void *rtu_loader(void *arg)
{
    (void)arg;
    uint8_t q[8] = {1, 0x04, 0x0F, 0xA0, 0, 125};
    uint16_t c = tu_crc16(q, 6);
    q[6] = (uint8_t)(c & 0xFF);
    q[7] = (uint8_t)(c >> 8);
    while (!atomic_load(&rtu_load_stop)) {
        if (write(rtu_fd, q, 8) != 8) {
            rtu_load_errors++;
            break;
        }
        uint8_t r[300];
        size_t have = 0;
        uint64_t end = mh_now_ms() + 2000;
        while (have < 255 && mh_now_ms() < end) {
            struct pollfd pf = {rtu_fd, POLLIN, 0};
            if (poll(&pf, 1, 10) > 0) {
                ssize_t k = read(rtu_fd, r + have, sizeof r - have);
                if (k > 0)
                    have += (size_t)k;
            }
        }
        uint16_t rc = have == 255 ? tu_crc16(r, 253) : 0; /* only bytes that came */
        if (have == 255 && r[1] == 0x04 && r[2] == 250 && r[253] == (rc & 0xFF) &&
            r[254] == (rc >> 8))
            rtu_load_answers++;
        else
            rtu_load_errors++;
    }
    return NULL;
}

static int cmp_long(const void *a, const void *b)
{
    long x = *(const long *)a, y = *(const long *)b;
    return (x > y) - (x < y);
}

/* ---- the driver-enable modes a pseudo-terminal can show ---- */
static int serve_fails(const char *de, const char *needle)
{
    const char *argv[] = {NULL, "serve", "--board", MH_BOARD, "--scene", SCENE_TCP,
                          "--listen", "127.0.0.1:0", "--rtu", pty_srv, "--rtu-parity", "none",
                          "--rtu-de", de, NULL};
    char exe[256];
    snprintf(exe, sizeof exe, "%s/phasecam", mh_build());
    argv[0] = exe;
    char log[] = "/tmp/phasecam-de-XXXXXX";
    int fd = mkstemp(log);
    assert_true(fd >= 0);
    close(fd);
    int rc = mh_run(argv, log, 20);
    read_text(log);
    unlink(log);
    if (!strstr(text, needle))
        fail_msg("serve --rtu-de %s: expected \"%s\", got exit %d: %s", de, needle, rc, text);
    return rc;
}

static void test_rtu_driver_enable(void **state)
{
    (void)state;
    need_clients(1);
    socat_start();
    /* rs485 required: a pseudo-terminal has no TIOCSRS485, said so, exit 1 */
    assert_int_equal(serve_fails("rs485", "no kernel RS-485 mode (TIOCSRS485"), 1);
    /* a GPIO line on a chip that is not there */
    int rc = serve_fails("gpio:/dev/phasecam-no-such-gpiochip:3", "RS-485 driver enable: gpio "
                         "chip '/dev/phasecam-no-such-gpiochip' (line 3): cannot open it");
    assert_true(rc == 1 || rc == 2);
    /* auto falls back to none on a pseudo-terminal */
    start_server(SCENE_TCP, 1, NULL);
    if (!strstr(srv.startup, "8N1, unit 1, driver enable none"))
        fail_msg("serve --rtu-de auto on a pseudo-terminal: %s", srv.startup);
    struct link rtu = {1, 0};
    double v[6]; /* the identity: 6 registers */
    MBPOLL_READ(&rtu, "3", 2, 1, v);
    assert_true(v[0] == MB_MAP_VERSION);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    /* rts: the server raises RTS around each answer itself (a pseudo-terminal has no RTS line,
     * which it says); every answer still comes, whole */
    start_server(SCENE_TCP, 1, "rts");
    if (!strstr(srv.startup, "driver enable rts"))
        fail_msg("serve --rtu-de rts: %s", srv.startup);
    assert_true(mh_log_contains(&srv, "cannot switch RTS (Inappropriate ioctl for device)"));
    MBPOLL_READ(&rtu, "3", 0, 6, v);
    assert_true(v[0] == 0x5043 && v[1] == 0x414D);
    static double t[256];
    mbpoll_table(&rtu, "3:float", MB_TABLE_THETA_ADDR, 124, t);
    assert_true(isnan(t[0])); /* no result yet */

    /* an RTU master asking for 125 registers as fast as it can, with RTS driver enable, while a
     * TCP client asks for the status: libmodbus's RTS path would sleep through each 255-byte
     * answer (133 ms at 19200 baud) inside the loop; ours switches RTS from the loop's timer */
    rtu_open_cli();
    atomic_store(&rtu_load_stop, 0);
    rtu_load_answers = rtu_load_errors = 0;
    pthread_t th;
    assert_int_equal(pthread_create(&th, NULL, rtu_loader, NULL), 0);
    int fd = mh_connect(srv.port);
    assert_true(fd >= 0);
    static long us[20000];
    size_t nus = 0;
    uint64_t end = mh_now_ms() + 1500;
    while (mh_now_ms() < end && nus < 20000) {
        uint16_t st;
        uint64_t t0 = mh_now_us();
        assert_int_equal(mh_read(fd, 4, 10, 1, &st), 0);
        us[nus++] = (long)(mh_now_us() - t0);
    }
    atomic_store(&rtu_load_stop, 1);
    pthread_join(th, NULL);
    close(fd);
    close(rtu_fd);
    rtu_fd = -1;
    qsort(us, nus, sizeof us[0], cmp_long);
    print_message("  rts driver enable: %lu rtu answers of 125 registers (%lu lost) while %zu tcp "
                  "status reads took median %.3f ms, max %.3f ms\n", rtu_load_answers,
                  rtu_load_errors, nus, us[nus / 2] / 1000.0, us[nus - 1] / 1000.0);
    assert_true(rtu_load_answers > 10 && rtu_load_errors == 0);
    assert_true(us[nus / 2] < 50000); /* a sanity bound: the blocking path gives ~270 ms */
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* The serial device goes away (socat ends: the pseudo-terminal hangs up) and comes back: the
 * server says so, keeps serving TCP meanwhile, and opens the line again by itself. */
static void test_rtu_line_lost_and_back(void **state)
{
    (void)state;
    need_clients(1);
    socat_start();
    /* a device that is not there at the start: refused, with the path and the reason */
    {
        char exe[256];
        snprintf(exe, sizeof exe, "%s/phasecam", mh_build());
        const char *argv[] = {exe, "serve", "--board", MH_BOARD, "--scene", SCENE_TCP, "--listen",
                              "127.0.0.1:0", "--rtu", "/dev/phasecam-no-such-tty", NULL};
        char log[] = "/tmp/phasecam-rtu-XXXXXX";
        int fd = mkstemp(log);
        assert_true(fd >= 0);
        close(fd);
        int rc = mh_run(argv, log, 20);
        read_text(log);
        unlink(log);
        if (rc != 2 || !strstr(text, "RTU: cannot open /dev/phasecam-no-such-tty"))
            fail_msg("serve --rtu on a missing device: exit %d: %s", rc, text);
    }
    start_server(SCENE_TCP, 1, NULL);
    struct link rtu = {1, 0};
    double v[2];
    MBPOLL_READ(&rtu, "3", 2, 1, v);
    assert_true(v[0] == MB_MAP_VERSION);
    kill(socat_pid, SIGTERM);
    waitpid(socat_pid, NULL, 0);
    socat_pid = 0;
    int fd = mh_connect(srv.port);
    assert_true(fd >= 0);
    uint16_t w;
    uint64_t end = mh_now_ms() + 5000;
    while (!mh_log_contains(&srv, "opening it again") && mh_now_ms() < end) {
        assert_int_equal(mh_read(fd, 4, 2, 1, &w), 0); /* TCP answers meanwhile */
        mh_sleep_ms(50);
    }
    assert_true(mh_log_contains(&srv, "opening it again"));
    socat_restart();
    end = mh_now_ms() + 10000;
    int back = 0;
    while (!back && mh_now_ms() < end) {
        assert_int_equal(mh_read(fd, 4, 2, 1, &w), 0);
        back = mbpoll(&rtu, "3", 2, 1, NULL, v, sizeof v / sizeof v[0]) == 0 && v[0] == MB_MAP_VERSION;
        if (!back)
            mh_sleep_ms(200);
    }
    assert_true(back);
    assert_true(mh_log_contains(&srv, "open again"));
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* ---- a suite killed mid-run leaves no server behind ---- */
static void test_server_dies_with_the_suite(void **state)
{
    (void)state;
    /* a child starts a server through the harness, says its pid and is killed; this process
     * adopts the orphan, so its end is waited for here */
    assert_int_equal(prctl(PR_SET_CHILD_SUBREAPER, 1), 0);
    int p[2];
    assert_int_equal(pipe(p), 0);
    pid_t child = fork();
    assert_true(child >= 0);
    if (child == 0) {
        close(p[0]);
        struct mh_server s;
        const char *args[] = {"--board", MH_BOARD, "--scene", SCENE_TCP, NULL};
        pid_t pid = mh_start(&s, args) == 0 ? s.pid : 0;
        if (write(p[1], &pid, sizeof pid) != (ssize_t)sizeof pid)
            _exit(1);
        raise(SIGKILL);
    }
    close(p[1]);
    pid_t server = 0;
    ssize_t got = read(p[0], &server, sizeof server);
    close(p[0]);
    int st = 0;
    waitpid(child, &st, 0);
    int child_killed = WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL;
    pid_t r = 0;
    uint64_t t0 = mh_now_ms();
    while (got == (ssize_t)sizeof server && server > 0 &&
           (r = waitpid(server, &st, WNOHANG)) == 0 && mh_now_ms() < t0 + 2000)
        mh_sleep_ms(10);
    uint64_t ms = mh_now_ms() - t0;
    if (server > 0 && r == 0) { /* still running: end it before failing */
        kill(server, SIGKILL);
        waitpid(server, NULL, 0);
    }
    prctl(PR_SET_CHILD_SUBREAPER, 0);
    if (got != (ssize_t)sizeof server || server <= 0 || !child_killed)
        fail_msg("the child did not start a server and die of SIGKILL");
    if (r != server)
        fail_msg("phasecam serve (pid %d) still running 2 s after the process that started it "
                 "was killed, expected it to die with it", (int)server);
    assert_true(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL);
    print_message("  the server died %llu ms after the process that started it\n",
                  (unsigned long long)ms);
}

int main(void)
{
    signal(SIGPIPE, SIG_IGN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_teardown(test_mbpoll_tcp, teardown),
        cmocka_unit_test_teardown(test_pymodbus_tcp, teardown),
        cmocka_unit_test_teardown(test_pymodbus_rtu, teardown),
        cmocka_unit_test_teardown(test_mbpoll_rtu, teardown),
        cmocka_unit_test_teardown(test_pymodbus_imports_map, teardown),
        cmocka_unit_test_teardown(test_clients_together, teardown),
        cmocka_unit_test_teardown(test_rtu_frames, teardown),
        cmocka_unit_test_teardown(test_rtu_driver_enable, teardown),
        cmocka_unit_test_teardown(test_rtu_line_lost_and_back, teardown),
        cmocka_unit_test_teardown(test_server_dies_with_the_suite, teardown),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
