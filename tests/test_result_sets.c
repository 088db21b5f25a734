/* Result sets (firmware/result_set.c) through `run` and directly: one folder per measurement,
 * numbered, every file carrying its id, latest at the newest; leftovers of interrupted writes
 * removed at start; a full disk or a read-only folder fails the whole set with the errno's own
 * words and keeps the earlier sets; result.state read back exactly and refused when malformed;
 * the single-file flags of `measure` still atomic, their stale temporaries removed. */
#include <errno.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>
#include <math.h>
#include <sys/mount.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include "commands.h"
#include "measurement.h"
#include "set_check.h"

static char dir[256], errs[8192];

static int setup(void **state)
{
    (void)state;
    if (tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-sets-XXXXXX"))
        return -1;
    sc_write_bench(dir, "small", NULL);
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

static const char *in_dir(const char *name)
{
    static char p[4][512];
    static int k;
    k = (k + 1) % 4;
    snprintf(p[k], sizeof p[k], "%s/%s", dir, name);
    return p[k];
}

/* phasecam run of the small bench into out; its exit code, stderr in errs */
static int run_into(const char *out)
{
    char board[512], scene[512];
    snprintf(board, sizeof board, "%s/small.conf", dir);
    snprintf(scene, sizeof scene, "%s/small.scene", dir);
    char *const argv[] = {"phasecam", "run", "--board", board, "--scene", scene, "--out",
                          (char *)out, NULL};
    return tu_fw_main(argv, errs, sizeof errs);
}

static void expect_sets(const char *out, unsigned n, const char *why)
{
    struct sc_count c;
    sc_check(out, &c);
    if (c.sets != n || c.whole != n || c.temps || c.other || !c.latest_ok)
        fail_msg("%s: %u sets (%u whole), %u temporaries, %u others, latest %s: %s", why, c.sets,
                 c.whole, c.temps, c.other, c.latest_ok ? "ok" : "wrong", c.problem);
}

/* Two runs: two sets numbered 1 and 2, latest at the second; each of its files carries its id
 * (and no file carries the other's). */
static void test_each_run_its_own_set(void **state)
{
    (void)state;
    const char *out = in_dir("o1");
    assert_int_equal(run_into(out), 0);
    expect_sets(out, 1, "after one run");
    struct sc_count c1;
    sc_check(out, &c1);
    assert_int_equal(sc_id_seq(c1.newest), 1);
    assert_int_equal(run_into(out), 0);
    expect_sets(out, 2, "after two runs");
    struct sc_count c2;
    sc_check(out, &c2);
    assert_int_equal(sc_id_seq(c2.newest), 2);
    static const char *const files[] = {"result.csv", "result.json", "result.svg",
                                        "result.tabphase.xml", "result.state"};
    char p[700];
    for (size_t i = 0; i < 5; i++) {
        snprintf(p, sizeof p, "%s/latest/%s", out, files[i]);
        if (!sc_file_has(p, c2.newest) || sc_file_has(p, c1.newest))
            fail_msg("%s does not carry %s alone", p, c2.newest);
    }
    /* the CSV's first line says which measurement it is */
    static char text[1 << 16];
    snprintf(p, sizeof p, "%s/latest/result.csv", out);
    tu_slurp(p, text, sizeof text);
    char want[512];
    snprintf(want, sizeof want, "# measurement_id=%s\ntheta_deg,p,p_err,valid,resolution_deg\n",
             c2.newest);
    assert_int_equal(strncmp(text, want, strlen(want)), 0);
}

/* result.state gives back exactly what the measurement held, in every field the registers
 * carry. */
static void test_state_reads_back_exactly(void **state)
{
    (void)state;
    const char *out = in_dir("o2");
    assert_int_equal(run_into(out), 0);
    const pc_result *r = fw_result(); /* the run's, in this process */
    struct sc_count c;
    sc_check(out, &c);
    static pc_result back;
    struct fw_set_meta m;
    char err[FW_ERR_MAX];
    if (fw_set_load(out, c.newest, &back, &m, err, sizeof err))
        fail_msg("%s", err);
    assert_int_equal(m.seq, 1);
    assert_int_equal(back.bins, r->bins);
    assert_int_equal(back.n_valid, r->n_valid);
    assert_int_equal(back.global_flags, r->global_flags);
    assert_int_equal(back.fit.ok, r->fit.ok);
    assert_true(back.fit.g == r->fit.g && back.fit.g_err == r->fit.g_err &&
                back.fit.chi2_red == r->fit.chi2_red);
    assert_true(back.center.x_px == r->center.x_px && back.center.y_px == r->center.y_px);
    unsigned differ = 0;
    for (uint32_t i = 0; i < r->bins; i++)
        differ += back.theta_deg[i] != r->theta_deg[i] || back.p[i] != r->p[i] ||
                  back.p_err[i] != r->p_err[i] || back.p_sys_ms[i] != r->p_sys_ms[i] ||
                  back.flags[i] != r->flags[i] || back.valid[i] != r->valid[i];
    assert_int_equal(differ, 0);
    assert_true(r->n_valid > 20); /* a real measurement */
}

/* A malformed result.state is refused with its line, never half read. */
static void test_state_malformed_refused(void **state)
{
    (void)state;
    const char *out = in_dir("o3");
    assert_int_equal(run_into(out), 0);
    struct sc_count c;
    sc_check(out, &c);
    char path[700], err[FW_ERR_MAX];
    snprintf(path, sizeof path, "%s/%s/result.state", out, c.newest);
    static char good[1 << 16], bad[1 << 16];
    long n = tu_slurp(path, good, sizeof good);
    assert_true(n > 0);
    struct { const char *find, *put, *expect; } cases[] = {
        {"\nbins 64\n", "\nbins 65\n", "expected the key 'bin'"},  /* a bin missing */
        {"\nbin 3 ", "\nbin 4 ", "expected 'bin 3"},                /* out of order */
        {"\nfit_ok 1\n", "\nfit_ok 2\n", "fit_ok '2', expected a whole number 0 to 1"},
        {"\nhg_g 0x", "\nhg_g inf0x", "hg_g 'inf0x"},
        {"\nbins 64\n", "\nbins 9999\n", "expected a whole number 0 to"},
        {"\nend ", "\nend X", "end line names another set"},
        {"measurement_id 2", "measurement_id 1", "measurement_id differs"},
        {"\nend ", " 7\nend ", "expected 'bin 63"},                  /* a token more */
    };
    static pc_result r;
    struct fw_set_meta m;
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        const char *at = strstr(good, cases[k].find);
        assert_non_null(at);
        size_t pre = (size_t)(at - good);
        snprintf(bad, sizeof bad, "%.*s%s%s", (int)pre, good, cases[k].put,
                 at + strlen(cases[k].find));
        FILE *f = fopen(path, "w");
        fputs(bad, f);
        fclose(f);
        int rc = fw_set_load(out, c.newest, &r, &m, err, sizeof err);
        if (rc != -EINVAL || !strstr(err, cases[k].expect) || !strstr(err, "result.state:"))
            fail_msg("case %zu: %d '%s', expected -EINVAL with '%s'", k, rc, err, cases[k].expect);
        assert_int_equal(r.bins, 0); /* nothing half read */
    }
    /* cut short */
    FILE *f = fopen(path, "w");
    fwrite(good, 1, (size_t)n / 2, f);
    fclose(f);
    assert_int_equal(fw_set_load(out, c.newest, &r, &m, err, sizeof err), -EINVAL);
    /* restored: read again */
    f = fopen(path, "w");
    fputs(good, f);
    fclose(f);
    if (fw_set_load(out, c.newest, &r, &m, err, sizeof err))
        fail_msg("%s", err);
}

/* A colour result's result.state (a light sequence green, blue: two channels named g and b)
 * holds every channel (version 2) and reads back exactly, each channel its own; a channels
 * line naming a channel twice, or the blocks out of the channels' order, is refused. A mono
 * set stays version 1. */
static void test_state_channels(void **state)
{
    (void)state;
    const char *out = in_dir("o_channels");
    assert_int_equal(run_into(out), 0);
    struct sc_count c;
    sc_check(out, &c);
    char path[700], err[FW_ERR_MAX];
    static char text[1 << 17], bad[1 << 17];
    snprintf(path, sizeof path, "%s/%s/result.state", out, c.newest);
    assert_true(tu_slurp(path, text, sizeof text) > 0);
    assert_int_equal(strncmp(text, "phasecam_result_state 1\n", 24), 0);
    static pc_result g_res, b_res, back, more[PC_MAX_CHANNELS - 1];
    g_res = *fw_result();
    b_res = g_res;
    b_res.fit.g = 0.93; /* another channel's numbers */
    b_res.p[3] *= 1.5;
    b_res.valid[5] = 0;
    b_res.n_valid--;
    struct fw_channels chs = {2, PC_CFA_RGGB, {&g_res, &b_res, NULL}, 1, {PC_CH_G, PC_CH_B, 0}, 0};
    pc_settings s;
    pc_settings_default(&s);
    s.depth_mm = 50;
    s.pixel_mm = 0.1;
    struct fw_set_content content = {.r = &g_res, .s = &s, .report = {.command = "test"},
                                     .channels = &chs};
    char id[FW_SET_ID_MAX];
    uint64_t seq;
    if (fw_set_write(out, 0, &content, id, sizeof id, &seq, err, sizeof err))
        fail_msg("%s", err);
    snprintf(path, sizeof path, "%s/%s/result.state", out, id);
    long n = tu_slurp(path, text, sizeof text);
    assert_true(n > 0);
    assert_int_equal(strncmp(text, "phasecam_result_state 2\n", 24), 0);
    assert_non_null(strstr(text, "\nchannels 2 g b\nchannel g\nbins "));
    struct fw_set_meta m;
    if (fw_set_load_channels(out, id, &back, more, &m, err, sizeof err))
        fail_msg("%s", err);
    assert_int_equal(m.channels, 2);
    assert_int_equal(m.channel[0], PC_CH_G);
    assert_int_equal(m.channel[1], PC_CH_B);
    const pc_result *want[2] = {&g_res, &b_res}, *got[2] = {&back, &more[0]};
    for (int ch = 0; ch < 2; ch++) {
        assert_int_equal(got[ch]->bins, want[ch]->bins);
        assert_int_equal(got[ch]->n_valid, want[ch]->n_valid);
        assert_true(got[ch]->fit.g == want[ch]->fit.g);
        unsigned differ = 0;
        for (uint32_t i = 0; i < want[ch]->bins; i++)
            differ += got[ch]->p[i] != want[ch]->p[i] || got[ch]->valid[i] != want[ch]->valid[i] ||
                      got[ch]->p_err[i] != want[ch]->p_err[i];
        assert_int_equal(differ, 0);
    }
    /* fw_set_load: the first channel alone, every line still checked */
    if (fw_set_load(out, id, &back, &m, err, sizeof err))
        fail_msg("%s", err);
    assert_true(back.fit.g == g_res.fit.g);
    struct { const char *find, *put, *expect; } cases[] = {
        {"\nchannels 2 g b\n", "\nchannels 2 g g\n", "one twice"},
        {"\nchannels 2 g b\n", "\nchannels 2 b g\n", "channel 'g', expected channel b"},
        {"\nchannels 2 g b\n", "\nchannels 4 g b\n", "expected 2 or 3"},
        {"\nchannels 2 g b\n", "\nchannels 2 g b x\n", "more after the names"},
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        const char *at = strstr(text, cases[k].find);
        assert_non_null(at);
        snprintf(bad, sizeof bad, "%.*s%s%s", (int)(at - text), text, cases[k].put,
                 at + strlen(cases[k].find));
        FILE *f = fopen(path, "w");
        fputs(bad, f);
        fclose(f);
        int rc = fw_set_load_channels(out, id, &back, more, &m, err, sizeof err);
        if (rc != -EINVAL || !strstr(err, cases[k].expect))
            fail_msg("case %zu: %d '%s', expected -EINVAL with '%s'", k, rc, err, cases[k].expect);
        assert_int_equal(back.bins, 0);
        assert_int_equal(m.channels, 1);
    }
}

/* a pid no process has now: a child's, once reaped */
static long dead_pid(void)
{
    pid_t p = fork();
    if (p == 0)
        _exit(0);
    waitpid(p, NULL, 0);
    return (long)p;
}

/* What killed writers leave is gone once the next run starts, and latest is put right. */
static void test_leftovers_removed_at_start(void **state)
{
    (void)state;
    const char *out = in_dir("o4");
    assert_int_equal(run_into(out), 0);
    struct sc_count c;
    sc_check(out, &c);
    char p[700];
    long dead = dead_pid();
    snprintf(p, sizeof p, "%s/.building-20261217T000000Z-0009.%ld", out, dead);
    assert_int_equal(mkdir(p, 0755), 0);
    snprintf(p, sizeof p, "%s/.building-20261217T000000Z-0009.%ld/result.csv", out, dead);
    FILE *f = fopen(p, "w");
    fputs("half", f);
    fclose(f);
    snprintf(p, sizeof p, "%s/.latest.%ld", out, dead);
    assert_int_equal(symlink("nowhere", p), 0);
    snprintf(p, sizeof p, "%s/result.csv.tmp.%ld", out, dead);
    f = fopen(p, "w");
    fputs("old layout's temporary", f);
    fclose(f);
    /* latest one behind: a kill between the set's rename and the link's */
    snprintf(p, sizeof p, "%s/latest", out);
    unlink(p);
    unsigned removed = 0;
    char err[FW_ERR_MAX];
    assert_int_equal(fw_sets_clean(out, &removed, err, sizeof err), 0);
    assert_int_equal(removed, 4); /* three leftovers and latest re-pointed */
    expect_sets(out, 1, "after the clean-up");
    /* and through run, which says so */
    snprintf(p, sizeof p, "%s/.latest.%ld", out, dead);
    assert_int_equal(symlink("nowhere", p), 0);
    assert_int_equal(run_into(out), 0);
    assert_non_null(strstr(errs, "removed 1 leftover of interrupted writes"));
    expect_sets(out, 2, "after the next run");
}

/* Files capped (RLIMIT_FSIZE: a write past it fails with EFBIG as one on a full disk with
 * ENOSPC): the set fails whole, the message has the errno's own words, the earlier set stays. */
static void test_full_disk_fails_the_whole_set(void **state)
{
    (void)state;
    const char *out = in_dir("o5");
    assert_int_equal(run_into(out), 0);
    struct rlimit was, cap;
    assert_int_equal(getrlimit(RLIMIT_FSIZE, &was), 0);
    cap = was;
    /* result.csv (3 kB), .json (13 kB) and .svg fit, the tabphase (52 kB) does not; the SVG is
     * 17.6 kB, or 23.7 kB when the draw lets the two-term fit be determined and drawn (5 of 9
     * seeds): 20000, used before, fell between the two */
    cap.rlim_cur = 32000;
    void (*xfsz)(int) = signal(SIGXFSZ, SIG_IGN);
    /* errs would be capped too: the messages go to a pipe-free memory stream */
    static char out_buf[1 << 16], err_buf[1 << 12];
    FILE *o = fmemopen(out_buf, sizeof out_buf, "w"), *e = fmemopen(err_buf, sizeof err_buf, "w");
    char board[512], scene[512];
    snprintf(board, sizeof board, "%s/small.conf", dir);
    snprintf(scene, sizeof scene, "%s/small.scene", dir);
    char *const argv[] = {"phasecam", "run", "--board", board, "--scene", scene, "--out",
                          (char *)out, NULL};
    assert_int_equal(setrlimit(RLIMIT_FSIZE, &cap), 0);
    int code = fw_main(8, argv, o, e);
    assert_int_equal(setrlimit(RLIMIT_FSIZE, &was), 0);
    signal(SIGXFSZ, xfsz);
    fclose(o);
    fclose(e);
    if (code != 1 || !strstr(err_buf, "result.tabphase.xml: File too large") ||
        !strstr(err_buf, "not written (the earlier sets are kept)"))
        fail_msg("exit %d: %s", code, err_buf);
    expect_sets(out, 1, "after the capped run");
}

/* A real full disk and a read-only folder: a 256 kB tmpfs (as root; elsewhere the folder's mode
 * gives EACCES instead of EROFS). */
static void test_real_full_disk_and_read_only(void **state)
{
    (void)state;
    const char *mnt = in_dir("mnt");
    assert_int_equal(mkdir(mnt, 0755), 0);
    int mounted = geteuid() == 0 && mount("tmpfs", mnt, "tmpfs", 0, "size=256k") == 0;
    if (mounted) {
        assert_int_equal(run_into(mnt), 0); /* the first set fits (about 100 kB) */
    }
    if (mounted) {
        struct sc_count c;
        sc_check(mnt, &c);
        /* fill what is left, then the next set cannot fit */
        char p[700];
        snprintf(p, sizeof p, "%s/filler", mnt);
        FILE *f = fopen(p, "w");
        static char junk[4096];
        while (f && fwrite(junk, 1, sizeof junk, f) == sizeof junk && fflush(f) == 0)
            ;
        if (f)
            fclose(f);
        int code = run_into(mnt);
        if (code != 1 || !strstr(errs, "No space left on device") ||
            !strstr(errs, "the earlier sets are kept"))
            fail_msg("full tmpfs: exit %d: %s", code, errs);
        unlink(p);
        struct sc_count after;
        sc_check(mnt, &after);
        assert_int_equal(after.whole, c.whole);
        assert_int_equal(after.temps, 0);
        assert_string_equal(after.newest, c.newest);
        /* read-only */
        assert_int_equal(mount(NULL, mnt, NULL, MS_REMOUNT | MS_RDONLY, NULL), 0);
        code = run_into(mnt);
        umount2(mnt, MNT_DETACH);
        if (code != 2 || !strstr(errs, "Read-only file system"))
            fail_msg("read-only tmpfs: exit %d: %s", code, errs);
        print_message("  tmpfs: full disk and read-only refused with ENOSPC and EROFS\n");
        return;
    }
    /* not root: a folder without write permission */
    assert_int_equal(run_into(mnt), 0);
    chmod(mnt, 0555);
    int code = run_into(mnt);
    chmod(mnt, 0755);
    if (code != 2 || !strstr(errs, "Permission denied"))
        fail_msg("read-only folder: exit %d: %s", code, errs);
    expect_sets(mnt, 1, "after the refused run");
    print_message("  no tmpfs (not root): a folder without write permission refused\n");
}

/* measure's single files: each atomic, a dead writer's temporary removed when it is written. */
static void test_measure_single_files(void **state)
{
    (void)state;
    char scene[512], sim[512];
    snprintf(scene, sizeof scene, "%s/small.scene", dir);
    snprintf(sim, sizeof sim, "%s/sim", dir);
    char *const simv[] = {"phasecam", "simulate", "--scene", scene, "--out", sim, NULL};
    assert_int_equal(tu_fw_main(simv, errs, sizeof errs), 0);
    char frame[600], dark[600], csv[600], stale[700];
    snprintf(frame, sizeof frame, "%s/frame.pgm", sim);
    snprintf(dark, sizeof dark, "%s/dark.pgm", sim);
    snprintf(csv, sizeof csv, "%s/single.csv", dir);
    snprintf(stale, sizeof stale, "%s.tmp.%ld", csv, dead_pid());
    FILE *f = fopen(stale, "w");
    fputs("left by a kill", f);
    fclose(f);
    char *const mv[] = {"phasecam", "measure", "--frame", frame, "--dark", dark, "--depth-mm",
                        "50", "--pixel-mm", "0.1", "--csv", csv, NULL};
    if (tu_fw_main(mv, errs, sizeof errs) != 0)
        fail_msg("measure: %s", errs);
    assert_int_equal(access(stale, F_OK), -1);
    static char text[1 << 16];
    assert_true(tu_slurp(csv, text, sizeof text) > 0);
    assert_int_equal(strncmp(text, "theta_deg,p,", 12), 0); /* the old format, no id line */
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_each_run_its_own_set),
        cmocka_unit_test(test_state_reads_back_exactly),
        cmocka_unit_test(test_state_malformed_refused),
        cmocka_unit_test(test_state_channels),
        cmocka_unit_test(test_leftovers_removed_at_start),
        cmocka_unit_test(test_full_disk_fails_the_whole_set),
        cmocka_unit_test(test_real_full_disk_and_read_only),
        cmocka_unit_test(test_measure_single_files),
    };
    return cmocka_run_group_tests_name("result_sets", tests, setup, teardown);
}
