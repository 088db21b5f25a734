/* The clear-water reference on disk (firmware/reference_file.c): what is written reads back
 * exactly (%.17g round-trips a double), and every malformed file is refused with its line and
 * what was expected, leaving the reference zeroed, never half filled. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>
#include "pc.h"
#include "reference_file.h"
#include "testutil.h"

static char dir[256];
static pc_reference ref, back;
static char text[1 << 16];

static int setup(void **state)
{
    (void)state;
    return tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-ref-XXXXXX");
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

static void fill(pc_reference *r)
{
    memset(r, 0, sizeof *r);
    r->valid = 1;
    r->bins = 64;
    r->r_max_px = 149.3;
    r->profile.bins = 64;
    r->profile.dr_px = r->r_max_px / 64;
    for (uint32_t k = 0; k < 64; k++) {
        r->profile.psi[k] = 1.0 / (3.0 + k) + 1e-17 * k; /* digits a short format would lose */
        r->profile.psi_err[k] = 0.01 / (7.0 + k);
        r->profile.exposure_us[k] = k < 5 ? 5 : 20000;
        r->profile.count[k] = 10 + 6 * k;
        r->profile.flags[k] = k < 2 ? PC_FLAG_FEW_PIXELS : 0;
    }
    r->spot_dn_per_us = 2187.123456789012;
    r->spot_err_dn_per_us = 3.3;
    r->aperture_px = 9.2;
    r->spot_exposure_us = 5;
    r->center_x_px = 201.311;
    r->center_y_px = 148.578;
}

static void test_round_trip_is_exact(void **state)
{
    (void)state;
    fill(&ref);
    char path[300], err[512] = "";
    snprintf(path, sizeof path, "%s/clear.ref", dir);
    if (fw_reference_save(path, &ref, err, sizeof err)) fail_msg("%s", err);
    if (fw_reference_load(path, &back, err, sizeof err)) fail_msg("%s", err);
    assert_int_equal(back.valid, 1);
    assert_int_equal(back.bins, ref.bins);
    assert_true(back.r_max_px == ref.r_max_px);
    assert_true(back.spot_dn_per_us == ref.spot_dn_per_us);
    assert_true(back.spot_err_dn_per_us == ref.spot_err_dn_per_us);
    assert_true(back.aperture_px == ref.aperture_px);
    assert_int_equal(back.spot_exposure_us, ref.spot_exposure_us);
    assert_true(back.center_x_px == ref.center_x_px && back.center_y_px == ref.center_y_px);
    assert_int_equal(back.profile.bins, ref.bins);
    assert_true(back.profile.dr_px == ref.r_max_px / ref.bins);
    assert_memory_equal(back.profile.psi, ref.profile.psi, 64 * sizeof(double));
    assert_memory_equal(back.profile.psi_err, ref.profile.psi_err, 64 * sizeof(double));
    assert_memory_equal(back.profile.exposure_us, ref.profile.exposure_us, 64 * sizeof(uint32_t));
    assert_memory_equal(back.profile.count, ref.profile.count, 64 * sizeof(uint32_t));
    assert_memory_equal(back.profile.flags, ref.profile.flags, 64 * sizeof(uint16_t));
    /* and the pipeline takes it */
    pc_settings s;
    pc_settings_default(&s);
    pc_bracket b;
    pc_bracket_single(&b, 1000);
    static pc_workspace ws;
    assert_int_equal(pc_measurement_init(tu_measurement(), &s, &b, &back, &ws, err, sizeof err), PC_OK);
    /* an invalid reference is not written */
    ref.valid = 0;
    snprintf(path, sizeof path, "%s/none.ref", dir);
    assert_int_equal(fw_reference_save(path, &ref, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "no valid reference"));
    assert_int_equal(access(path, F_OK), -1);
}

/* A colour sensor's reference (issue 11): format 2, every channel's spot and profile read back
 * exactly; the pipeline takes it for a colour measurement and refuses it for a mono one (and a
 * mono reference for a colour one), saying so; a channel out of turn is refused. */
static void test_colour_round_trip(void **state)
{
    (void)state;
    fill(&ref);
    ref.channels = 3;
    for (int c = 0; c < 2; c++) {
        pc_reference_channel *ch = &ref.colour[c];
        ch->profile = ref.profile;
        for (uint32_t k = 0; k < 64; k++) ch->profile.psi[k] *= 0.5 + c + 1e-3 * k;
        ch->spot_dn_per_us = ref.spot_dn_per_us * (1.7 + c);
        ch->spot_err_dn_per_us = 2.1 + c;
    }
    char path[300], err[512] = "";
    snprintf(path, sizeof path, "%s/colour.ref", dir);
    if (fw_reference_save(path, &ref, err, sizeof err)) fail_msg("%s", err);
    assert_true(tu_slurp(path, text, sizeof text) > 0);
    assert_int_equal(strncmp(text, "# phasecam clear-water reference, format 2\nchannels = 3\n", 55), 0);
    if (fw_reference_load(path, &back, err, sizeof err)) fail_msg("%s", err);
    assert_true(back.valid == 1 && back.channels == 3 && back.bins == 64);
    assert_true(back.spot_dn_per_us == ref.spot_dn_per_us && back.aperture_px == ref.aperture_px);
    assert_true(back.center_x_px == ref.center_x_px && back.spot_exposure_us == ref.spot_exposure_us);
    assert_memory_equal(back.profile.psi, ref.profile.psi, 64 * sizeof(double));
    for (int c = 0; c < 2; c++) {
        assert_true(back.colour[c].spot_dn_per_us == ref.colour[c].spot_dn_per_us);
        assert_true(back.colour[c].spot_err_dn_per_us == ref.colour[c].spot_err_dn_per_us);
        assert_int_equal(back.colour[c].profile.bins, 64);
        assert_memory_equal(back.colour[c].profile.psi, ref.colour[c].profile.psi, 64 * sizeof(double));
        assert_memory_equal(back.colour[c].profile.psi_err, ref.colour[c].profile.psi_err, 64 * sizeof(double));
        assert_memory_equal(back.colour[c].profile.flags, ref.colour[c].profile.flags, 64 * sizeof(uint16_t));
    }
    pc_settings s;
    pc_settings_default(&s);
    pc_bracket b;
    pc_bracket_single(&b, 1000);
    static pc_workspace ws;
    s.cfa = PC_CFA_BGGR;
    assert_int_equal(pc_measurement_init(tu_measurement(), &s, &b, &back, &ws, err, sizeof err), PC_OK);
    s.cfa = PC_CFA_MONO;
    assert_int_equal(pc_measurement_init(tu_measurement(), &s, &b, &back, &ws, err, sizeof err),
                     PC_ERR_ARGUMENT);
    assert_non_null(strstr(err, "reference has 3 channels, the measurement 1"));
    fill(&ref);
    s.cfa = PC_CFA_RGGB;
    assert_int_equal(pc_measurement_init(tu_measurement(), &s, &b, &ref, &ws, err, sizeof err),
                     PC_ERR_ARGUMENT);
    assert_non_null(strstr(err, "reference has 1 channel, the measurement 3"));
    /* g's section given as b: refused at its line */
    char *g = strstr(text, "channel = g\n");
    assert_non_null(g);
    g[10] = 'b';
    assert_non_null(tu_write_file(dir, "swapped.ref", text, strlen(text)));
    snprintf(path, sizeof path, "%s/swapped.ref", dir);
    assert_int_equal(fw_reference_load(path, &back, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "channel = b, expected g (r, g, b in turn)"));
}

/* The good file's text with one line replaced (1-based; 0: appended). */
static const char *variant(unsigned line_no, const char *replacement)
{
    char path[300], err[512];
    snprintf(path, sizeof path, "%s/good.ref", dir);
    fill(&ref);
    if (fw_reference_save(path, &ref, err, sizeof err)) fail_msg("%s", err);
    char good[1 << 16];
    long n = tu_slurp(path, good, sizeof good);
    assert_true(n > 0);
    text[0] = '\0';
    unsigned line = 1;
    for (char *p = good, *nl; *p; p = nl + 1, line++) {
        nl = strchr(p, '\n');
        if (!nl) break;
        size_t len = strlen(text);
        if (line == line_no) {
            if (replacement) snprintf(text + len, sizeof text - len, "%s\n", replacement);
        } else {
            snprintf(text + len, sizeof text - len, "%.*s\n", (int)(nl - p + 1) - 1, p);
        }
    }
    if (line_no == 0) strncat(text, replacement, sizeof text - strlen(text) - 1);
    return tu_write_file(dir, "bad.ref", text, strlen(text));
}

static void expect_refused(unsigned line_no, const char *replacement, const char *needle)
{
    const char *path = variant(line_no, replacement);
    assert_non_null(path);
    char err[512] = "";
    memset(&back, 0x5a, sizeof back);
    int rc = fw_reference_load(path, &back, err, sizeof err);
    if (rc != -EINVAL || !strstr(err, needle))
        fail_msg("line %u as '%s': got %d '%s', expected -EINVAL with '%s'", line_no,
                 replacement ? replacement : "(removed)", rc, err, needle);
    static const pc_reference zero;
    assert_memory_equal(&back, &zero, sizeof back); /* nothing half filled */
}

static void test_malformed_files_are_refused(void **state)
{
    (void)state;
    expect_refused(1, "# phasecam clear-water reference, format 3", ":1: not a phasecam reference (format 1, or 2 for a colour sensor)");
    expect_refused(1, "# phasecam clear-water reference, format 2", ":2: expected 'channels = <a number from 3 to 3>'");
    expect_refused(2, "bins = 7", ":2: expected 'bins = <a number from 8 to 1024>'");
    expect_refused(2, "bins = 64.5", ":2: bins = 64.5, expected a whole number");
    expect_refused(2, "bins = nan", ":2: expected 'bins");
    expect_refused(3, "r_max_px = 0", ":3: expected 'r_max_px = <a number from 1 to 16384>'");
    expect_refused(3, "spot_total_dn_per_us = 1", ":3: expected 'r_max_px"); /* keys in order */
    expect_refused(4, "spot_total_dn_per_us = -2", ":4: expected 'spot_total_dn_per_us");
    expect_refused(4, "spot_total_dn_per_us = inf", ":4: expected 'spot_total_dn_per_us");
    expect_refused(7, "spot_exposure_us = 0", ":7: expected 'spot_exposure_us = <a number from 1 to 6e+07>'");
    expect_refused(7, "spot_exposure_us = 2.5", ":7: spot_exposure_us = 2.5, expected a whole number");
    expect_refused(9, "center_y_px = 2e6", ":9: expected 'center_y_px");
    expect_refused(10, "theta,p", ":10: expected the column header line");
    expect_refused(11, "1,0.5,0.01,5,10,0", ":11: expected 'bin,psi,psi_err,exposure_us,count,flags' for bin 0");
    expect_refused(12, "1,0.5,-0.01,5,10,0", ":12: expected 'bin,psi,psi_err,exposure_us,count,flags' for bin 1");
    expect_refused(12, "1,nan,0.01,5,10,0", ":12: expected");
    expect_refused(12, "1,0.5,0.01,5,10", ":12: expected 'bin,psi"); /* five fields */
    expect_refused(12, "1,0.5,0.01,5,10,0,0", ":12: expected 'bin,psi"); /* seven */
    expect_refused(12, "-1,0.5,0.01,5,10,0", ":12: expected 'bin,psi");
    /* whole numbers in range, no sign: sscanf's %u took -1 as 4294967295 */
    const char *exposure = ":12: bin 1: exposure_us '%s', expected 0 (none) or whole microseconds "
                           "1 to 60000000";
    const char *count = ":12: bin 1: count '%s', expected a whole number 0 to 4294967295";
    const char *flags = ":12: bin 1: flags '%s', expected 0 or a sum of 8 (few_pixels) and 32 "
                        "(saturated)";
    struct { const char *row, *fmt, *field; } bad[] = {
        {"1,0.5,0.01,-1,10,0", exposure, "-1"},
        {"1,0.5,0.01,60000001,10,0", exposure, "60000001"},
        {"1,0.5,0.01,4294967295,10,0", exposure, "4294967295"},
        {"1,0.5,0.01,5.5,10,0", exposure, "5.5"},
        {"1,0.5,0.01,5,-1,0", count, "-1"},
        {"1,0.5,0.01,5,4294967296,0", count, "4294967296"},
        {"1,0.5,0.01,5,+3,0", count, "+3"},
        {"1,0.5,0.01,5,10,-1", flags, "-1"},
        {"1,0.5,0.01,5,10,70000", flags, "70000"},
        {"1,0.5,0.01,5,10,1", flags, "1"}, /* in_spot: a result's flag, not a profile's */
        {"1,0.5,0.01,5,10,0x8", flags, "0x8"},
        {"1,0.5,0.01,5,10,", flags, ""},
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        char needle[256];
        snprintf(needle, sizeof needle, bad[i].fmt, bad[i].field);
        expect_refused(12, bad[i].row, needle);
    }
    /* the edges are taken: no exposure, both flags, the largest count */
    char err[512] = "";
    const char *edge = variant(12, "1,0.5,0.01,0,4294967295,40\r");
    assert_non_null(edge);
    if (fw_reference_load(edge, &back, err, sizeof err))
        fail_msg("the edge row refused: %s", err);
    assert_true(back.profile.exposure_us[1] == 0 && back.profile.count[1] == 4294967295u &&
                back.profile.flags[1] == 40);
    expect_refused(74, NULL, "for bin 63"); /* the last bin's row missing */
    expect_refused(0, "64,1,1,1,1,0\n", ":75: data after the last bin");
    char missing[300];
    snprintf(missing, sizeof missing, "%s/nowhere.ref", dir);
    assert_int_equal(fw_reference_load(missing, &back, err, sizeof err), -ENOENT);
    assert_non_null(strstr(err, "cannot read reference"));
}

/* From the command line: a bad reference stops measure with exit 2 and the file's line. */
static void test_measure_refuses_a_bad_reference(void **state)
{
    (void)state;
    const char *path = variant(2, "bins = 3");
    assert_non_null(path);
    assert_int_equal(tu_sh("%s simulate --scene %s --out %s/sim >/dev/null", tu_phasecam(),
                           tu_path("tests/scenes/hg09_12bit.scene"), dir), 0);
    char errs[4096];
    char *const argv[] = {"phasecam", "measure", "--frame", NULL, "--dark", NULL, "--depth-mm", "50",
                          "--pixel-mm", "0.05", "--reference-in", (char *)path, NULL};
    char frame[300], dark[300];
    snprintf(frame, sizeof frame, "%s/sim/frame.pgm", dir);
    snprintf(dark, sizeof dark, "%s/sim/dark.pgm", dir);
    char *const *a = argv;
    ((char **)a)[3] = frame;
    ((char **)a)[5] = dark;
    assert_int_equal(tu_fw_main(argv, errs, sizeof errs), 2);
    if (!strstr(errs, "bad.ref:2: expected 'bins = <a number from 8 to 1024>'")) fail_msg("%s", errs);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_round_trip_is_exact),
        cmocka_unit_test(test_colour_round_trip),
        cmocka_unit_test(test_malformed_files_are_refused),
        cmocka_unit_test(test_measure_refuses_a_bad_reference),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
