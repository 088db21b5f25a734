/* The CLI: argument parsers called directly, the report writers on hand-made results, and
 * build/phasecam run as a process for exit codes, hostile argv and an end-to-end measure. */
#include <errno.h>
#include <fcntl.h>
#include <float.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include <cmocka.h>

#include "cli.h"
#include "measurement.h"
#include "pc_limits.h"

#include "pgm.h"
#include "report.h"
#include "sim/sim.h"
#include "testutil.h"

#define XSTR(x) #x
#define STR(x) XSTR(x)

static char err[1024];
static char dir[64];

static const char *tmp_path(const char *name)
{
    static char p[16][300];
    static int k;
    k = (k + 1) % 16;
    snprintf(p[k], sizeof p[k], "%s/%s", dir, name);
    return p[k];
}

/* ---- parsers ---- */
#define ARGV(...) ((char *const[]){__VA_ARGS__})
#define ARGC(...) ((int)(sizeof((char *const[]){__VA_ARGS__}) / sizeof(char *)))
#define MEASURE(...) fw_cli_parse_measure(ARGC(__VA_ARGS__), ARGV(__VA_ARGS__), &m, err, sizeof err)

static struct fw_measure_args m;

static void expect_measure_error(int argc, char *const argv[], const char *needle)
{
    err[0] = '\0';
    int rc = fw_cli_parse_measure(argc, argv, &m, err, sizeof err);
    if (rc != -EINVAL || !strstr(err, needle) || strncmp(err, "phasecam measure: ", 18))
        fail_msg("got %d '%s', expected -EINVAL with '%s'", rc, err, needle);
}
#define BAD(needle, ...) expect_measure_error(ARGC(__VA_ARGS__), ARGV(__VA_ARGS__), needle)
#define REQ "--frame", "f.pgm", "--dark", "d.pgm", "--depth-mm", "50", "--pixel-mm", "0.05"

static void test_measure_good(void **state)
{
    (void)state;
    assert_int_equal(MEASURE(REQ), 0);
    assert_string_equal(m.frame_path, "f.pgm");
    assert_string_equal(m.dark_path, "d.pgm");
    assert_true(m.depth_mm == 50.0 && m.pixel_mm == 0.05);
    assert_false(m.center_given || m.bins_given || m.st_given);
    assert_null(m.csv_path);
    assert_int_equal(MEASURE("--pixel-mm=0.05", "--depth-mm=12.5", "--dark", "d", "--frame=f",
                             "--center", "1014.5,760", "--bins", "128", "--csv", "o.csv",
                             "--json=o.json", "--svg", "o.svg", "--st-per-mm", "0.004"),
                     0);
    assert_true(m.depth_mm == 12.5);
    assert_true(m.center_given && m.center_px[0] == 1014.5 && m.center_px[1] == 760.0);
    assert_true(m.bins_given && m.bins == 128);
    assert_true(m.st_given && m.st_per_mm == 0.004);
    assert_string_equal(m.csv_path, "o.csv");
    assert_string_equal(m.json_path, "o.json");
    assert_string_equal(m.svg_path, "o.svg");
    assert_int_equal(MEASURE("--frame", "x", "--help"), 0);
    assert_true(m.help);
}

static void test_measure_bracket_inputs(void **state)
{
    (void)state;
    assert_int_equal(MEASURE("--frame", "a.pgm:200", "--frame", "dir:x/b.pgm:20000", "--dark", "d.pgm:200",
                             "--dark", "d2.pgm:20000", "--reference", "w.pgm:200", "--depth-mm", "50",
                             "--pixel-mm", "0.05"), 0);
    assert_int_equal(m.frames.n, 2);
    assert_string_equal(m.frames.item[0].path, "a.pgm");
    assert_int_equal(m.frames.item[0].exposure_us, 200);
    assert_string_equal(m.frames.item[1].path, "dir:x/b.pgm"); /* only a trailing :DIGITS is an exposure */
    assert_int_equal(m.frames.item[1].exposure_us, 20000);
    assert_int_equal(m.darks.n, 2);
    assert_int_equal(m.references.n, 1);
    assert_string_equal(m.frame_path, "a.pgm");
    assert_int_equal(MEASURE("--frame", "odd:name.pgm", "--dark", "d", "--depth-mm", "1", "--pixel-mm", "1"), 0);
    assert_string_equal(m.frames.item[0].path, "odd:name.pgm");
    assert_int_equal(m.frames.item[0].exposure_us, 0);
}

static void test_measure_refusals(void **state)
{
    (void)state;
    BAD("unknown option '--exposure', expected one of: --frame, --dark, --reference", REQ, "--exposure", "5");
    BAD("unexpected argument 'extra'", REQ, "extra");
    BAD("unexpected argument '-'", REQ, "-");
    BAD("unexpected argument '--'", REQ, "--");
    BAD("--bins needs a value, expected a whole number of annular bins, 8 to 1024", REQ, "--bins");
    BAD("--csv needs a value, got the option --json, expected an output file", REQ, "--csv", "--json", "j");
    BAD("--frame is empty", "--frame=", "--dark", "d", "--depth-mm", "1", "--pixel-mm", "1");
    BAD("--depth-mm given twice, expected it once", REQ, "--depth-mm", "3");
    BAD("--frame 'f.pgm:0': exposure '0' is out of range", "--frame", "f.pgm:0", "--dark", "d", "--depth-mm", "1", "--pixel-mm", "1");
    BAD("exposure '99999999999' is out of range", "--frame", "f.pgm:99999999999", "--dark", "d", "--depth-mm", "1", "--pixel-mm", "1");
    BAD("--dark ':500' has no file before ':'", "--frame", "f.pgm", "--dark", ":500", "--depth-mm", "1", "--pixel-mm", "1");
    BAD("--reference-out needs --reference frames", REQ, "--reference-out", "r.txt");
    BAD("--depth-mm is missing, expected the beam's depth in the medium in mm",
        "--frame", "f", "--dark", "d", "--pixel-mm", "1");
    BAD("--frame is missing", "--dark", "d", "--depth-mm", "1", "--pixel-mm", "1");
    BAD("--depth-mm 'abc' is not a number, expected the beam's depth in the medium in mm, above 0",
        "--frame", "f", "--dark", "d", "--depth-mm", "abc", "--pixel-mm", "1");
    BAD("--depth-mm 0 is out of range, expected the beam's depth in the medium in mm, above 0 and at most 10000",
        "--frame", "f", "--dark", "d", "--depth-mm", "0", "--pixel-mm", "1");
    BAD("--depth-mm -50 is out of range", "--frame", "f", "--dark", "d", "--depth-mm", "-50", "--pixel-mm", "1");
    BAD("--depth-mm 'nan' is not a number", "--frame", "f", "--dark", "d", "--depth-mm", "nan", "--pixel-mm", "1");
    BAD("--depth-mm 'inf' is not a number", "--frame", "f", "--dark", "d", "--depth-mm", "inf", "--pixel-mm", "1");
    BAD("--depth-mm '1e999' is not a finite number", "--frame", "f", "--dark", "d", "--depth-mm", "1e999", "--pixel-mm", "1");
    BAD("--depth-mm ' 50' is not a number", "--frame", "f", "--dark", "d", "--depth-mm", " 50", "--pixel-mm", "1");
    BAD("--depth-mm '0x10' is not a number", "--frame", "f", "--dark", "d", "--depth-mm", "0x10", "--pixel-mm", "1");
    BAD("--pixel-mm 0 is out of range, expected the screen length of one pixel in mm, above 0",
        "--frame", "f", "--dark", "d", "--depth-mm", "50", "--pixel-mm", "0");
    BAD("--pixel-mm -0.05 is out of range", "--frame", "f", "--dark", "d", "--depth-mm", "50", "--pixel-mm", "-0.05");
    BAD("--bins '7' is out of range, expected a whole number of annular bins, 8 to 1024", REQ, "--bins", "7");
    BAD("--bins '1025' is out of range", REQ, "--bins", "1025");
    BAD("--bins '-8' is not a whole number", REQ, "--bins", "-8");
    BAD("--bins '12.5' is not a whole number", REQ, "--bins", "12.5");
    BAD("--bins '99999999999999999999999' is out of range", REQ, "--bins", "99999999999999999999999");
    BAD("--center '100' has no comma, expected X,Y", REQ, "--center", "100");
    BAD("--center '1,y' is not two numbers", REQ, "--center", "1,y");
    BAD("--center '1,2,3' is not two numbers", REQ, "--center", "1,2,3");
    BAD("--center ',' is not two numbers", REQ, "--center", ",");
    BAD("--center -1,5 is out of range", REQ, "--center", "-1,5");
    BAD("--st-per-mm -0.1 is out of range, expected the medium's extinction per mm, 0 to 10", REQ,
        "--st-per-mm", "-0.1");
    BAD("unknown option '--fr\\xffme'", REQ, "--fr\xffme", "x");
}

static void test_measure_hostile_long_value(void **state)
{
    (void)state;
    static char big[100000];
    memset(big, '9', sizeof big - 1);
    BAD("--depth-mm '", "--frame", "f", "--dark", "d", "--depth-mm", big, "--pixel-mm", "1");
    assert_true(strlen(err) < 400); /* the value is cut, not copied whole */
    big[0] = '-';
    big[1] = '-';
    BAD("unknown option '--9999", REQ, big);
    /* a NULL inside argv ends it, as execve would */
    assert_int_equal(fw_cli_parse_measure(9, ARGV(REQ, NULL), &m, err, sizeof err), 0);
    assert_int_equal(fw_cli_parse_measure(0, ARGV(NULL), &m, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "--frame is missing"));
}

static void test_simulate_and_run_parsers(void **state)
{
    (void)state;
    struct fw_simulate_args s;
    assert_int_equal(fw_cli_parse_simulate(4, ARGV("--scene", "a.scene", "--out", "o"), &s, err, sizeof err), 0);
    assert_false(s.seed_given);
    assert_int_equal(fw_cli_parse_simulate(6, ARGV("--scene", "a", "--out", "o", "--seed", "18446744073709551615"),
                                           &s, err, sizeof err), 0);
    assert_true(s.seed_given && s.seed == UINT64_MAX);
    assert_int_equal(fw_cli_parse_simulate(6, ARGV("--scene", "a", "--out", "o", "--seed", "18446744073709551616"),
                                           &s, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "phasecam simulate: --seed '18446744073709551616' is out of range"));
    assert_int_equal(fw_cli_parse_simulate(6, ARGV("--scene", "a", "--out", "o", "--seed", "-1"), &s, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "is not a whole number"));
    assert_int_equal(fw_cli_parse_simulate(2, ARGV("--scene", "a"), &s, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "--out is missing, expected an output directory"));

    struct fw_run_args r;
    assert_int_equal(fw_cli_parse_run(2, ARGV("--board", "b.conf"), &r, err, sizeof err), 0);
    assert_null(r.scene_path);
    assert_null(r.out_dir);
    assert_false(r.bins_given);
    assert_int_equal(fw_cli_parse_run(8, ARGV("--board", "b", "--scene", "s", "--out", "o", "--bins", "64"),
                                      &r, err, sizeof err), 0);
    assert_true(r.bins_given && r.bins == 64);
    assert_int_equal(fw_cli_parse_run(2, ARGV("--scene", "s"), &r, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "phasecam run: --board is missing, expected a board file"));
    assert_int_equal(fw_cli_parse_run(3, ARGV("--board", "b", "--frame"), &r, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "unknown option '--frame', expected one of: --board, --scene, --out, --bins"));
}

/* ---- every range of pc_limits.h at its edges ---- */
static char val[4][40], arg[128];

static char *num(int k, double v)
{
    snprintf(val[k], sizeof val[k], "%.17g", v);
    return val[k];
}

/* The value just below lo (0: the smallest normal below, which strtod takes without ERANGE). */
static double below(double lo) { return lo == 0 ? -DBL_MIN : nextafter(lo, -INFINITY); }

/* measure with the required flags and `--flag value`, the flag replacing its default. */
static int measure_with(const char *flag, const char *value)
{
    const char *a[12];
    int n = 0;
    a[n++] = "--frame", a[n++] = "f.pgm", a[n++] = "--dark", a[n++] = "d.pgm";
    if (strcmp(flag, "--depth-mm")) a[n++] = "--depth-mm", a[n++] = "50";
    if (strcmp(flag, "--pixel-mm")) a[n++] = "--pixel-mm", a[n++] = "0.05";
    a[n++] = flag, a[n++] = value;
    err[0] = '\0';
    return fw_cli_parse_measure(n, (char *const *)a, &m, err, sizeof err);
}

static void refused_naming(int rc, const char *value, const char *range)
{
    if (rc != -EINVAL || !strstr(err, value) || !strstr(err, "out of range") || !strstr(err, range))
        fail_msg("'%s': got %d '%s', expected -EINVAL naming it and '%s'", value, rc, err, range);
}

static void test_range_edges(void **state)
{
    (void)state;
    struct { const char *flag; double lo, hi; int lo_open; const char *range; double *field; } d[] = {
        {"--depth-mm", PC_DEPTH_MM_MIN_EXCL, PC_DEPTH_MM_MAX, 1, "above 0 and at most " STR(PC_DEPTH_MM_MAX), &m.depth_mm},
        {"--pixel-mm", PC_PIXEL_MM_MIN_EXCL, PC_PIXEL_MM_MAX, 1, "above 0 and at most " STR(PC_PIXEL_MM_MAX), &m.pixel_mm},
        {"--st-per-mm", PC_ST_PER_MM_MIN, PC_ST_PER_MM_MAX, 0, STR(PC_ST_PER_MM_MIN) " to " STR(PC_ST_PER_MM_MAX), &m.st_per_mm},
    };
    for (size_t i = 0; i < sizeof d / sizeof d[0]; i++) {
        double lo_in = d[i].lo_open ? DBL_MIN : d[i].lo, lo_out = d[i].lo_open ? d[i].lo : below(d[i].lo);
        assert_int_equal(measure_with(d[i].flag, num(0, lo_in)), 0);
        assert_true(*d[i].field == lo_in);
        assert_int_equal(measure_with(d[i].flag, num(0, d[i].hi)), 0);
        assert_true(*d[i].field == d[i].hi);
        refused_naming(measure_with(d[i].flag, num(0, lo_out)), val[0], d[i].range);
        refused_naming(measure_with(d[i].flag, num(0, nextafter(d[i].hi, INFINITY))), val[0], d[i].range);
    }
    /* the centre: each coordinate 0 to PC_CENTER_PX_ABS_MAX */
    const double c = PC_CENTER_PX_ABS_MAX;
    snprintf(arg, sizeof arg, "%s,%s", num(2, c), num(3, c));
    assert_int_equal(measure_with("--center", arg), 0);
    assert_true(m.center_px[0] == c && m.center_px[1] == c);
    assert_int_equal(measure_with("--center", "0,0"), 0);
    snprintf(arg, sizeof arg, "0,%s", num(2, nextafter(c, INFINITY)));
    refused_naming(measure_with("--center", arg), arg, "0 to " STR(PC_CENTER_PX_ABS_MAX));
    snprintf(arg, sizeof arg, "%s,0", num(2, -DBL_MIN));
    refused_naming(measure_with("--center", arg), arg, "0 to " STR(PC_CENTER_PX_ABS_MAX));

    /* whole numbers: bins (measure and run), exposures of every input, simulate's exposure */
    const char *bins_range = "annular bins, " STR(PC_BINS_MIN) " to " STR(PC_BINS_MAX);
    const char *us_range = "exposure " STR(PC_EXPOSURE_US_MIN) " to " STR(PC_EXPOSURE_US_MAX) " us";
    assert_int_equal(measure_with("--bins", num(0, PC_BINS_MIN)), 0);
    assert_int_equal(m.bins, PC_BINS_MIN);
    assert_int_equal(measure_with("--bins", num(0, PC_BINS_MAX)), 0);
    assert_int_equal(m.bins, PC_BINS_MAX);
    refused_naming(measure_with("--bins", num(0, PC_BINS_MIN - 1)), val[0], bins_range);
    refused_naming(measure_with("--bins", num(0, PC_BINS_MAX + 1)), val[0], bins_range);
    const char *inputs[] = {"--frame", "--dark", "--reference"};
    for (size_t i = 0; i < 3; i++) {
        const struct fw_input_list *l = i == 0 ? &m.frames : i == 1 ? &m.darks : &m.references;
        const double us[4] = {PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX, PC_EXPOSURE_US_MIN - 1,
                              PC_EXPOSURE_US_MAX + 1.0};
        for (int k = 0; k < 4; k++) {
            snprintf(arg, sizeof arg, "w.pgm:%s", num(0, us[k]));
            int rc = measure_with(inputs[i], arg);
            if (k < 2) {
                assert_int_equal(rc, 0);
                assert_int_equal(l->item[l->n - 1].exposure_us, (uint32_t)us[k]);
            } else
                refused_naming(rc, arg, us_range);
        }
    }
    struct fw_simulate_args sa;
    struct fw_run_args ra;
    const double sim_us[4] = {PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX, PC_EXPOSURE_US_MIN - 1,
                              PC_EXPOSURE_US_MAX + 1.0};
    const double run_bins[4] = {PC_BINS_MIN, PC_BINS_MAX, PC_BINS_MIN - 1, PC_BINS_MAX + 1};
    for (int k = 0; k < 4; k++) {
        int rc = fw_cli_parse_simulate(6, ARGV("--scene", "s", "--out", "o", "--exposure-us", num(0, sim_us[k])),
                                       &sa, err, sizeof err);
        if (k < 2)
            assert_true(rc == 0 && sa.exposure_given && sa.exposure_us == (uint32_t)sim_us[k]);
        else
            refused_naming(rc, val[0], STR(PC_EXPOSURE_US_MIN) " to " STR(PC_EXPOSURE_US_MAX));
        rc = fw_cli_parse_run(4, ARGV("--board", "b", "--bins", num(0, run_bins[k])), &ra, err, sizeof err);
        if (k < 2)
            assert_true(rc == 0 && ra.bins == (uint32_t)run_bins[k]);
        else
            refused_naming(rc, val[0], bins_range);
    }
}

/* ---- report writers on a hand-made result ---- */
static pc_result res;

static void make_result(void)
{
    memset(&res, 0, sizeof res);
    res.bins = 100;
    res.dr_px = 2.0;
    res.r_max_px = 200.0;
    for (uint32_t i = 0; i < res.bins; i++) {
        res.r_px[i] = (i + 0.5) * res.dr_px;
        res.theta_deg[i] = atan(res.r_px[i] * 0.05 / 50.0) * 180.0 / M_PI;
        res.p[i] = pc_hg(0.85, cos(res.theta_deg[i] * M_PI / 180.0));
        res.resolution_deg[i] = 0.4 + 0.01 * i;
        res.p_err[i] = 0.02 * res.p[i];
        res.valid[i] = i >= 5;
    }
    res.flags[0] = PC_FLAG_IN_SPOT;
    res.flags[1] = PC_FLAG_IN_SPOT | PC_FLAG_SATURATED;
    res.p[0] = NAN;           /* pipeline left junk in an invalid bin */
    res.p_err[1] = INFINITY;
    res.p[50] = NAN;          /* and a "valid" bin with a non-finite value */
    res.p_err[60] = -INFINITY;
    res.theta_deg[70] = NAN;
    res.center = (pc_center){101.25, 99.5, 0.03, 6.5, 4095, 1e6, 120, 1};
    res.fit = (pc_hg_fit){.g = 0.85, .g_err = 0.002, .scale = 1234.5, .scale_err = 1.0, .chi2_red = NAN, .n_bins = 95, .ok = 1};
    res.global_flags = PC_GFLAG_TOO_FEW_RADII | PC_GFLAG_NO_HALO;
    res.pixels_used = 31000;
    res.pixels_saturated = 120;
    res.pixels_outlier = 3;
    res.read_noise_dn = 2.5;
}

/* The whole of a small file into buf. */
static int has_nan_or_inf(const char *s)
{
    for (const char *p = s; *p; p++) {
        char a = (char)(*p | 0x20), b = p[1] ? (char)(p[1] | 0x20) : 0, c = b && p[2] ? (char)(p[2] | 0x20) : 0;
        if ((a == 'n' && b == 'a' && c == 'n') || (a == 'i' && b == 'n' && c == 'f'))
            return 1;
    }
    return 0;
}

static char text[1 << 20];

static void test_csv(void **state)
{
    (void)state;
    make_result();
    const char *p = tmp_path("r.csv");
    assert_int_equal(fw_report_csv(p, &res, err, sizeof err), 0);
    tu_slurp(p, text, sizeof text);
    assert_false(has_nan_or_inf(text));
    assert_int_equal(strncmp(text, "theta_deg,p,p_err,valid,resolution_deg\n", 39), 0);
    int rows = 0, valid = 0;
    for (char *line = strchr(text, '\n') + 1; *line; line = strchr(line, '\n') + 1) {
        double t, pv, e, res_deg;
        int v;
        assert_int_equal(sscanf(line, "%lf,%lf,%lf,%d,%lf", &t, &pv, &e, &v, &res_deg), 5);
        assert_true(v == 0 || v == 1);
        assert_true(res_deg == res.resolution_deg[rows] || fabs(res_deg - res.resolution_deg[rows]) < 1e-8);
        if (rows == 0 || rows == 50 || rows == 70)
            assert_true(v == 0);
        if (rows == 0)
            assert_true(pv == 0.0); /* the NaN, written as 0 */
        if (rows == 60)
            assert_true(e == 0.0 && v == 0);
        if (rows == 10)
            assert_true(v == 1 && fabs(pv - res.p[10]) < 1e-8 * res.p[10]);
        valid += v;
        rows++;
    }
    assert_int_equal(rows, 100);
    assert_int_equal(valid, 95 - 3);
}

static void test_json(void **state)
{
    (void)state;
    make_result();
    struct fw_report_meta meta = {.command = "measure", .frame_path = "dir/frame \"1\".pgm",
                                  .dark_path = "d\xff.pgm", .width_px = 400, .height_px = 300,
                                  .saturation_dn = 4095};
    pc_settings s;
    pc_settings_default(&s);
    const char *p = tmp_path("r.json");
    assert_int_equal(fw_report_json(p, &res, &s, &meta, err, sizeof err), 0);
    tu_slurp(p, text, sizeof text);
    assert_false(has_nan_or_inf(text));
    const char *want[] = {"\"theta_deg\": [", "\"p\": [", "\"p_err\": [", "\"valid\": [0, 0, 0, 0, 0, 1,",
                          "\"flags\": [1, 33, 0,", "\"in_spot\": 1", "\"edge_of_fit\": 64",
                          "\"x_px\": 101.25", "\"err_px\": 0.03", "\"radius_px\": 6.5",
                          "\"g\": 0.85", "\"g_err\": 0.002", "\"chi2_red\": null", "\"n_bins\": 95",
                          "\"ok\": 1", "\"global_flags\": [\"no_halo\", \"too_few_radii\"]",
                          "\"used\": 31000", "\"saturated\": 120", "\"outliers\": 3",
                          "\"normalisation\": \"p is normalised so that the fitted Henyey-Greenstein model integrates to 4*pi",
                          "\"depth_mm\": 50", "\"frame\": \"dir/frame \\\"1\\\".pgm\"",
                          "\"dark\": \"d\\ufffd.pgm\"", "\"board\": null", "\"n_valid\": 92"};
    for (size_t i = 0; i < sizeof want / sizeof want[0]; i++)
        if (!strstr(text, want[i]))
            fail_msg("JSON lacks %s", want[i]);
    /* brackets balance outside strings */
    int depth = 0, in_str = 0;
    for (const char *c = text; *c; c++) {
        if (in_str) {
            if (*c == '\\')
                c++;
            else if (*c == '"')
                in_str = 0;
            continue;
        }
        if (*c == '"')
            in_str = 1;
        else if (*c == '{' || *c == '[')
            depth++;
        else if (*c == '}' || *c == ']')
            assert_true(--depth >= 0);
    }
    assert_int_equal(depth, 0);
}

static void test_svg(void **state)
{
    (void)state;
    make_result();
    const char *p = tmp_path("r.svg");
    assert_int_equal(fw_report_svg(p, &res, NULL, err, sizeof err), 0);
    tu_slurp(p, text, sizeof text);
    assert_false(has_nan_or_inf(text));
    assert_non_null(strstr(text, "<svg xmlns=\"http://www.w3.org/2000/svg\""));
    assert_non_null(strstr(text, "</svg>\n"));
    assert_non_null(strstr(text, "<polyline")); /* the HG curve */
    assert_non_null(strstr(text, "HG: g = 0.8500 ± 0.0020"));
    assert_non_null(strstr(text, "scattering angle"));
    /* one circle per plotted bin plus the legend's */
    int circles = 0;
    for (const char *c = text; (c = strstr(c, "<circle")); c++)
        circles++;
    assert_int_equal(circles, 92 + 1);
    /* no valid bins, failed fit: still a well-formed plot, and no curve */
    memset(res.valid, 0, sizeof res.valid);
    res.fit.ok = 0;
    res.fit.g = NAN;
    assert_int_equal(fw_report_svg(p, &res, NULL, err, sizeof err), 0);
    tu_slurp(p, text, sizeof text);
    assert_false(has_nan_or_inf(text));
    assert_null(strstr(text, "<polyline"));
    assert_non_null(strstr(text, "no valid bins"));
    assert_non_null(strstr(text, "HG fit failed"));
    assert_null(strstr(text, "valid range")); /* nothing to shade */
}

static void test_table(void **state)
{
    (void)state;
    make_result();
    const char *p = tmp_path("table.txt");
    FILE *fp = fopen(p, "w");
    fw_report_table(fp, &res, 40);
    fclose(fp);
    tu_slurp(p, text, sizeof text);
    assert_false(has_nan_or_inf(text));
    int lines = 0;
    for (const char *c = text; *c; c++)
        lines += *c == '\n';
    assert_true(lines <= 40 + 11); /* 11 lines of summary */
    assert_non_null(strstr(text, "centre (101.25, 99.50) px +- 0.03 px"));
    assert_non_null(strstr(text, "HG fit: g = 0.8500 +- 0.0020, chi2_red - over 95 bins"));
    assert_non_null(strstr(text, "global flags: no_halo,too_few_radii"));
    assert_non_null(strstr(text, "in_spot"));
    assert_non_null(strstr(text, "one bin in 3 shown, of 100"));
    /* a corrupted bin count never reads past the arrays */
    res.bins = 0xffffffffu;
    fp = fopen(p, "w");
    fw_report_table(fp, &res, 40);
    assert_int_equal(fw_report_write_csv(fp, &res), 0);
    fclose(fp);
}

static void test_report_write_failure_leaves_nothing(void **state)
{
    (void)state;
    make_result();
    const char *p = tmp_path("missing/r.csv");
    assert_int_equal(fw_report_csv(p, &res, err, sizeof err), -ENOENT);
    assert_non_null(strstr(err, "missing/r.csv"));
    assert_int_equal(access(tmp_path("missing"), F_OK), -1);
}

/* ---- fw_measure through the simulated HAL, with faults injected ---- */
/* A spy wraps the sim camera and light: it records the light's state at each capture and can
 * fail the n-th capture, the switch-on or the n-th switch (with fail_set_errno), as a broken
 * device would. */
static struct {
    struct hal_camera cam;
    struct hal_light light;
    int captures, fail_capture_at, fail_light_on;
    int sets, fail_set_at, fail_set_errno;
    int light_at_capture[4];
} spy;

static int spy_info(const struct hal_camera *c, struct hal_camera_info *i) { (void)c; return hal_camera_get_info(&spy.cam, i); }
static int spy_configure(const struct hal_camera *c, uint32_t w, uint32_t h, hal_pixfmt f) { (void)c; return hal_camera_configure(&spy.cam, w, h, f); }
static int spy_exposure(const struct hal_camera *c, uint32_t us) { (void)c; return hal_camera_set_exposure_us(&spy.cam, us); }
static int spy_gain(const struct hal_camera *c, double g) { (void)c; return hal_camera_set_gain(&spy.cam, g); }
static int spy_capture(const struct hal_camera *c, void *buf, size_t n, uint32_t t, struct hal_frame_info *i)
{
    (void)c;
    int on = -1;
    hal_light_get(&spy.light, &on);
    if (spy.captures < 4)
        spy.light_at_capture[spy.captures] = on;
    if (++spy.captures == spy.fail_capture_at)
        return -EIO;
    return hal_camera_capture(&spy.cam, buf, n, t, i);
}
static int spy_light_set(const struct hal_light *l, int on)
{
    (void)l;
    if (on && spy.fail_light_on)
        return -EIO;
    if (++spy.sets == spy.fail_set_at)
        return spy.fail_set_errno;
    return hal_light_set(&spy.light, on);
}
static int spy_light_get(const struct hal_light *l, int *on) { (void)l; return hal_light_get(&spy.light, on); }

static const struct hal_camera_api spy_cam_api = {spy_info, spy_configure, spy_exposure, spy_gain, spy_capture, NULL};
static const struct hal_light_api spy_light_api = {.set = spy_light_set, .get = spy_light_get};

static struct sim_scene scene;
static struct sim_bench *bench;
static struct fw_devices dev;
static struct fw_capture_plan plan;
static pc_settings settings;

/* A small bench (400x300, HG 0.9, the standard sensor) keeps each capture fast. */
static void bench_up(void)
{
    const char *p = tmp_path("small.scene");
    FILE *fp = fopen(p, "w");
    fputs("medium = hg 0.9\nsensor_width_px = 400\nsensor_height_px = 300\nexposure_us = 1000\n", fp);
    fclose(fp);
    assert_int_equal(sim_scene_load(p, &scene, err, sizeof err), 0);
    assert_int_equal(sim_bench_create(&scene, &bench, err, sizeof err), 0);
    memset(&spy, 0, sizeof spy);
    assert_int_equal(sim_camera_init(&spy.cam, bench), 0);
    assert_int_equal(sim_light_init(&spy.light, bench), 0);
    dev.camera = (struct hal_camera){"spy", &spy_cam_api, NULL};
    dev.light = (struct hal_light){"spy", &spy_light_api, NULL};
    assert_int_equal(sim_clock_init(&dev.clock, bench), 0);
    plan = (struct fw_capture_plan){.width_px = 400, .height_px = 300, .bit_depth = 12, .exposure_us = 1000, .analogue_gain = 1.0, .timeout_ms = 1000};
    pc_settings_default(&settings);
    settings.bins = 64;
}

static void bench_down(void)
{
    sim_bench_destroy(bench);
    bench = NULL;
}

static int light_now(void)
{
    int on = -1;
    assert_int_equal(hal_light_get(&spy.light, &on), 0);
    return on;
}

static void test_fw_measure_sequence(void **state)
{
    (void)state;
    bench_up();
    int rc = fw_measure_devices(&dev, &plan, &settings, NULL, fw_result(), err, sizeof err);
    if (rc)
        fail_msg("fw_measure_devices: %d %s", rc, err);
    assert_int_equal(spy.captures, 2);
    assert_int_equal(spy.light_at_capture[0], 0); /* the dark, light off */
    assert_int_equal(spy.light_at_capture[1], 1); /* the frame, light on */
    assert_int_equal(light_now(), 0);
    const pc_result *r = fw_result();
    assert_int_equal(r->bins, 64);
    assert_true(r->fit.ok);
    /* loose: this checks the wiring (dark subtracted, frame lit), not the pipeline's accuracy */
    assert_true(fabs(r->fit.g - 0.9) < 0.03);
    bench_down();
}

static void test_fw_measure_light_off_on_every_failure(void **state)
{
    (void)state;
    struct { int capture_at, light_on, timeout_ms; uint32_t w; int set_bins_bad; int rc; const char *needle; int captures; } cases[] = {
        {1, 0, 1000, 400, 0, -EIO, "camera 'spy': capture of the dark frame (light off) failed", 1},
        {2, 0, 1000, 400, 0, -EIO, "camera 'spy': capture of the frame (light on) failed", 2},
        {0, 1, 1000, 400, 0, -EIO, "light 'spy': cannot switch on", 1},
        {0, 0, 0, 400, 0, -ETIMEDOUT, "capture of the dark frame (light off) failed: Connection timed out", 1},
        {0, 0, 1000, 300, 0, -EINVAL, "camera 'spy': cannot configure 300x300 MONO16", 0},
        {0, 0, 1000, 400, 1, -EINVAL, "settings: bins is 3", 0},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        bench_up();
        spy.fail_capture_at = cases[i].capture_at;
        spy.fail_light_on = cases[i].light_on;
        if (cases[i].timeout_ms == 0) {
            plan.exposure_us = 5000;
            plan.timeout_ms = 2; /* shorter than the exposure */
        }
        plan.width_px = cases[i].w;
        if (cases[i].set_bins_bad)
            settings.bins = 3;
        err[0] = '\0';
        int rc = fw_measure_devices(&dev, &plan, &settings, NULL, fw_result(), err, sizeof err);
        if (rc != cases[i].rc || !strstr(err, cases[i].needle))
            fail_msg("case %zu: got %d '%s', expected %d '%s'", i, rc, err, cases[i].rc, cases[i].needle);
        assert_int_equal(spy.captures, cases[i].captures);
        assert_int_equal(light_now(), 0);
        bench_down();
    }
    /* the simulator's own fault knob, through the same path */
    bench_up();
    sim_bench_fail_next_capture(bench, -EBUSY);
    assert_int_equal(fw_measure_devices(&dev, &plan, &settings, NULL, fw_result(), err, sizeof err), -EBUSY);
    assert_int_equal(light_now(), 0);
    bench_down();
}

/* The last light-off after the pairs fails (on_devices, shared by measure and reference): a
 * measurement that succeeded fails with the light's error, said with the beam's risk; one that
 * had failed keeps its error and says the light's too. */
static void test_fw_measure_final_light_off_failure(void **state)
{
    (void)state;
    const char *off_failed = "light 'spy': cannot switch off after the measurement: No such "
                             "device (-19); the beam may be on";
    bench_up();
    spy.fail_set_at = 4; /* off, on, off for the pair; then the last */
    spy.fail_set_errno = -ENODEV;
    int rc = fw_measure_devices(&dev, &plan, &settings, NULL, fw_result(), err, sizeof err);
    if (rc != -ENODEV || strcmp(err, off_failed))
        fail_msg("got %d '%s', expected %d '%s'", rc, err, -ENODEV, off_failed);
    assert_int_equal(spy.sets, 4);
    bench_down();
    /* the dark's capture fails first: off, (capture), off after the pair, then the last */
    bench_up();
    spy.fail_capture_at = 1;
    spy.fail_set_at = 3;
    spy.fail_set_errno = -ENODEV;
    rc = fw_measure_devices(&dev, &plan, &settings, NULL, fw_result(), err, sizeof err);
    const char *first = "camera 'spy': capture of the dark frame (light off) failed: Input/output "
                        "error (-5); and light 'spy' cannot switch off either: No such device "
                        "(-19); the beam may be on";
    if (rc != -EIO || strcmp(err, first))
        fail_msg("got %d '%s', expected %d '%s'", rc, err, -EIO, first);
    bench_down();
}

/* ---- the binary ---- */
static char out_text[1 << 16], err_text[1 << 16];

/* Runs phasecam with argv (argv[0] included, NULL-terminated); returns its exit status, or
 * 128 + signal if it died of one. stdout and stderr land in out_text and err_text. */
static int run(char *const argv[])
{
    const char *bin = tu_phasecam();
    if (access(bin, X_OK) != 0)
        fail_msg("%s is not built (make first)", bin);
    char o[300], e[300];
    snprintf(o, sizeof o, "%s/stdout", dir);
    snprintf(e, sizeof e, "%s/stderr", dir);
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        int fo = open(o, O_WRONLY | O_CREAT | O_TRUNC, 0644), fe = open(e, O_WRONLY | O_CREAT | O_TRUNC, 0644);
        if (fo < 0 || fe < 0)
            _exit(120);
        dup2(fo, 1);
        dup2(fe, 2);
        execv(bin, argv);
        _exit(121);
    }
    int st;
    assert_int_equal(waitpid(pid, &st, 0), pid);
    tu_slurp(o, out_text, sizeof out_text);
    tu_slurp(e, err_text, sizeof err_text);
    if (WIFSIGNALED(st))
        return 128 + WTERMSIG(st);
    return WEXITSTATUS(st);
}
#define RUN(...) run((char *const[]){"phasecam", __VA_ARGS__, NULL})

static void test_help_and_version(void **state)
{
    (void)state;
    assert_int_equal(RUN("--help"), 0);
    assert_non_null(strstr(out_text, "phasecam measure --frame F.pgm[:US] --dark D.pgm[:US] --depth-mm Z --pixel-mm P"));
    assert_non_null(strstr(out_text, "phasecam simulate --scene S --out DIR"));
    assert_non_null(strstr(out_text, "phasecam run --board B.conf"));
    assert_int_equal(RUN("help"), 0);
    assert_int_equal(RUN("help", "run"), 0);
    assert_non_null(strstr(out_text, "phasecam run --board"));
    assert_int_equal(RUN("measure", "--help"), 0);
    assert_non_null(strstr(out_text, "phasecam measure"));
    assert_int_equal(RUN("--version"), 0);
    assert_int_equal(strncmp(out_text, "phasecam ", 9), 0);
    assert_int_equal(run((char *const[]){"phasecam", NULL}), 2);
    assert_non_null(strstr(err_text, "usage: phasecam COMMAND"));
    assert_int_equal(RUN("help", "frobnicate"), 2);
    assert_non_null(strstr(err_text, "expected one of: measure, simulate, run, reference, serve, light"));
    assert_int_equal(RUN("frobnicate"), 2);
    assert_non_null(strstr(err_text, "unknown command 'frobnicate'"));
}

static void test_exit_codes_for_bad_flags(void **state)
{
    (void)state;
    assert_int_equal(RUN("measure", "--frame", "f", "--dark", "d", "--depth-mm", "0", "--pixel-mm", "1"), 2);
    assert_non_null(strstr(err_text, "--depth-mm 0 is out of range"));
    assert_int_equal(RUN("measure", "--frame", "f", "--dark", "d", "--depth-mm", "5", "--pixel-mm", "x"), 2);
    assert_non_null(strstr(err_text, "--pixel-mm 'x' is not a number"));
    assert_int_equal(RUN("measure", "--bogus"), 2);
    assert_int_equal(RUN("simulate", "--scene"), 2);
    assert_int_equal(RUN("run"), 2);
    assert_non_null(strstr(err_text, "--board is missing"));
}

static void test_hostile_argv_never_crashes(void **state)
{
    (void)state;
    static char big[100000]; /* under MAX_ARG_STRLEN (128 KiB) */
    memset(big, 'x', sizeof big - 1);
    char *const cases[][8] = {
        {"phasecam", "", NULL},
        {"phasecam", "measure", "", NULL},
        {"phasecam", "measure", "--", NULL},
        {"phasecam", "measure", "--=", NULL},
        {"phasecam", "measure", "--frame=", "--dark=", NULL},
        {"phasecam", "measure", "--center=,", NULL},
        {"phasecam", "measure", big, NULL},
        {"phasecam", big, NULL},
        {"phasecam", "run", "--board", big, NULL},
        {"phasecam", "run", "--board", "/", NULL},
        {"phasecam", "run", "--board", "/dev/null", NULL},
        {"phasecam", "simulate", "--scene", "/nonexistent", "--out", "/nonexistent/x", NULL},
        {"phasecam", "\xff\xfe\x01", NULL},
        {"phasecam", "help", "\x1b[2J", NULL},
        {"phasecam", "measure", "--frame", "/dev/null", "--dark", "/dev/null", NULL},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        int rc = run(cases[i]);
        if (rc != 2)
            fail_msg("case %zu (%.40s %.40s): exit %d, expected 2; stderr: %.300s", i,
                     cases[i][1], cases[i][2] ? cases[i][2] : "", rc, err_text);
        assert_true(strlen(err_text) > 0 && strlen(err_text) < 2000);
    }
    /* argc == 0: the kernel may add an empty argv[0]; either way usage, exit 2 */
    assert_int_equal(run((char *const[]){NULL}), 2);
}

/* A frame of a HG halo rendered by direct quadrature of docs/PHYSICS.md "Exact geometry" (st = 0),
 * with a saturated spot and fixed pseudo-noise: independent of the simulator. */
#define FW 320
#define FH 240
static uint16_t frame[FW * FH], dark[FW * FH];

static double phi_rel(double r_mm, double depth_mm, double g)
{
    /* Int_{atan(r/Z)}^{pi/2} p cos dtheta, midpoint rule */
    double a = atan(r_mm / depth_mm), b = M_PI / 2, s = 0.0;
    const int n = 400;
    for (int k = 0; k < n; k++) {
        double t = a + (b - a) * (k + 0.5) / n;
        s += pc_hg(g, cos(t)) * cos(t);
    }
    return s * (b - a) / n;
}

static void render_pair(const char *frame_path, const char *dark_path, double cx, double cy)
{
    const double depth = 50.0, pix = 0.05, g = 0.8;
    static double psi[512];
    for (int k = 0; k < 512; k++) { /* Psi(r) = Phi(r) / (2 pi r) at 0.5-px radius steps */
        double r_mm = (k + 0.5) * 0.5 * pix;
        psi[k] = phi_rel(r_mm, depth, g) / (2 * M_PI * r_mm);
    }
    double scale = 1500.0 / psi[20];
    uint32_t x = 99;
    for (int j = 0; j < FH; j++)
        for (int i = 0; i < FW; i++) {
            double r = hypot(i + 0.5 - cx, j + 0.5 - cy);
            int k = (int)(r / 0.5);
            double v = r < 6.0 ? 4095.0 : (k < 512 ? scale * psi[k] : 0.0);
            x = x * 1664525u + 1013904223u;
            double nz = ((x >> 16) % 9) - 4.0;
            dark[j * FW + i] = (uint16_t)(64 + nz);
            double f = 64 + v + nz;
            frame[j * FW + i] = (uint16_t)(f > 4095 ? 4095 : f);
        }
    assert_int_equal(fw_pgm_write(frame_path, frame, FW, FH, FW, 4095, "test halo", err, sizeof err), 0);
    assert_int_equal(fw_pgm_write(dark_path, dark, FW, FH, FW, 4095, "test dark", err, sizeof err), 0);
}

static void test_measure_bad_files(void **state)
{
    (void)state;
    const char *f = tmp_path("f.pgm"), *d = tmp_path("d.pgm"), *bad = tmp_path("bad.pgm");
    render_pair(f, d, 160, 120);
    uint16_t small[4] = {1, 2, 3, 4};
    const char *d2 = tmp_path("small.pgm");
    assert_int_equal(fw_pgm_write(d2, small, 2, 2, 2, 4095, NULL, err, sizeof err), 0);
    char *const mismatch[] = {"phasecam", "measure", "--frame", (char *)f, "--dark", (char *)d2,
                              "--depth-mm", "50", "--pixel-mm", "0.05", NULL};
    assert_int_equal(run(mismatch), 2);
    assert_non_null(strstr(err_text, "small.pgm is 2x2 maxval 4095 but"));
    assert_non_null(strstr(err_text, "f.pgm is 320x240 maxval 4095"));
    FILE *fp = fopen(bad, "w");
    fputs("P2 1 1 255\n1\n", fp);
    fclose(fp);
    char *const badmagic[] = {"phasecam", "measure", "--frame", (char *)bad, "--dark", (char *)d,
                              "--depth-mm", "50", "--pixel-mm", "0.05", NULL};
    assert_int_equal(run(badmagic), 2);
    assert_non_null(strstr(err_text, "bad.pgm is a Netpbm P2 file, expected a binary PGM (P5)"));
    char *const outside[] = {"phasecam", "measure", "--frame", (char *)f, "--dark", (char *)d,
                             "--depth-mm", "50", "--pixel-mm", "0.05", "--center", "400,10", NULL};
    assert_int_equal(run(outside), 2);
    assert_non_null(strstr(err_text, "--center 400,10 is outside the 320x240 frame"));
}

static void test_measure_end_to_end(void **state)
{
    (void)state;
    const char *f = tmp_path("f.pgm"), *d = tmp_path("d.pgm");
    render_pair(f, d, 161.3, 118.7);
    const char *csv = tmp_path("m.csv"), *json = tmp_path("m.json"), *svg = tmp_path("m.svg");
    char *const argv[] = {"phasecam", "measure", "--frame", (char *)f, "--dark", (char *)d,
                          "--depth-mm", "50", "--pixel-mm", "0.05", "--bins", "64",
                          "--csv", (char *)csv, "--json", (char *)json, "--svg", (char *)svg, NULL};
    int rc = run(argv);
    if (rc != 0)
        fail_msg("measure exit %d: %s", rc, err_text);
    assert_false(has_nan_or_inf(out_text));
    assert_non_null(strstr(out_text, "phasecam: 64 bins"));
    assert_non_null(strstr(out_text, "wrote "));
    tu_slurp(csv, text, sizeof text);
    assert_false(has_nan_or_inf(text));
    int rows = 0;
    for (const char *c = text; *c; c++)
        rows += *c == '\n';
    assert_int_equal(rows, 1 + 64);
    tu_slurp(json, text, sizeof text);
    assert_false(has_nan_or_inf(text));
    assert_non_null(strstr(text, "\"bins\": 64"));
    tu_slurp(svg, text, sizeof text);
    assert_non_null(strstr(text, "</svg>"));
    /* an output into a missing directory: exit 2, nothing written there */
    char *const argv2[] = {"phasecam", "measure", "--frame", (char *)f, "--dark", (char *)d,
                           "--depth-mm", "50", "--pixel-mm", "0.05", "--csv",
                           (char *)tmp_path("nodir/m.csv"), NULL};
    assert_int_equal(run(argv2), 2);
    assert_non_null(strstr(err_text, "nodir/m.csv"));
    assert_int_equal(access(tmp_path("nodir"), F_OK), -1);
}

static void test_run_backend_not_built(void **state)
{
    (void)state;
    const char *b = tmp_path("pi.conf");
    FILE *fp = fopen(b, "w");
    fputs("name = pi\ncamera = libcamera\nlight = gpiod\nclock = system\nsensor_width_px = 4056\n"
          "sensor_height_px = 3040\nbit_depth = 12\ndepth_mm = 50\npixel_mm = 0.0155\n"
          "beam_line = 17\n", fp);
    fclose(fp);
    char *const argv[] = {"phasecam", "run", "--board", (char *)b, NULL};
    /* every backend is built in now: without a camera, libcamera fails fast (a device, exit 1) */
    assert_int_equal(run(argv), 1);
    assert_non_null(strstr(err_text, "phasecam: no camera found; libcamera sees 0 cameras"));
    const char *b2 = tmp_path("bad.conf");
    fp = fopen(b2, "w");
    fputs("name = x\nbogus = 1\n", fp);
    fclose(fp);
    char *const argv2[] = {"phasecam", "run", "--board", (char *)b2, NULL};
    assert_int_equal(run(argv2), 2);
    assert_non_null(strstr(err_text, "bad.conf:2: unknown key 'bogus'"));
}

/* simulate, then measure its files, then run the same scene through the board. Needs a scene. */
static void test_simulate_measure_run(void **state)
{
    (void)state;
    const char *scene = tu_path("tests/scenes/milk_hg09.scene");
    if (access(scene, R_OK) != 0)
        fail_msg("%s is missing", scene);
    const char *out = tmp_path("sim");
    char *const sim[] = {"phasecam", "simulate", "--scene", (char *)scene, "--out", (char *)out,
                         "--seed", "7", NULL};
    int rc = run(sim);
    if (rc != 0)
        fail_msg("simulate exit %d: %s", rc, err_text);
    const char *f = tmp_path("sim/frame.pgm"), *d = tmp_path("sim/dark.pgm"), *t = tmp_path("sim/truth.csv");
    struct fw_pgm_info fi, di;
    static uint16_t buf[4056 * 3040];
    assert_int_equal(fw_pgm_read(f, buf, sizeof buf / sizeof buf[0], &fi, err, sizeof err), 0);
    assert_int_equal(fw_pgm_read(d, buf, sizeof buf / sizeof buf[0], &di, err, sizeof err), 0);
    assert_int_equal(fw_pgm_same_shape(d, &di, f, &fi, err, sizeof err), 0);
    tu_slurp(t, text, sizeof text);
    assert_int_equal(strncmp(text, "theta_deg,p\n0.1,", 16), 0);
    assert_non_null(strstr(text, "\n60.0,"));
    assert_false(has_nan_or_inf(text));
    char *const meas[] = {"phasecam", "measure", "--frame", (char *)f, "--dark", (char *)d,
                          "--depth-mm", "50", "--pixel-mm", "0.05", NULL};
    rc = run(meas);
    if (rc != 0)
        fail_msg("measure of the simulated pair: exit %d: %s", rc, err_text);
    assert_non_null(strstr(out_text, "HG fit: g = "));

    const char *rdir = tmp_path("run");
    char *const runv[] = {"phasecam", "run", "--board", (char *)tu_path("board/sim.conf"), "--scene",
                          (char *)scene, "--out", (char *)rdir, NULL};
    rc = run(runv);
    if (rc != 0)
        fail_msg("run exit %d: %s", rc, err_text);
    assert_non_null(strstr(out_text, "wrote "));
    assert_non_null(strstr(out_text, "result.csv"));
    assert_int_equal(access(tmp_path("run/latest/result.json"), R_OK), 0);
    assert_int_equal(access(tmp_path("run/latest/result.svg"), R_OK), 0);
    assert_false(has_nan_or_inf(out_text));
}

static int setup(void **state)
{
    (void)state;
    return tu_mkdtemp(dir, sizeof dir, "/tmp/test_cli.XXXXXX");
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_measure_good),
        cmocka_unit_test(test_measure_bracket_inputs),
        cmocka_unit_test(test_measure_refusals),
        cmocka_unit_test(test_measure_hostile_long_value),
        cmocka_unit_test(test_simulate_and_run_parsers),
        cmocka_unit_test(test_range_edges),
        cmocka_unit_test(test_csv),
        cmocka_unit_test(test_json),
        cmocka_unit_test(test_svg),
        cmocka_unit_test(test_table),
        cmocka_unit_test(test_report_write_failure_leaves_nothing),
        cmocka_unit_test(test_fw_measure_sequence),
        cmocka_unit_test(test_fw_measure_light_off_on_every_failure),
        cmocka_unit_test(test_fw_measure_final_light_off_failure),
        cmocka_unit_test(test_help_and_version),
        cmocka_unit_test(test_exit_codes_for_bad_flags),
        cmocka_unit_test(test_hostile_argv_never_crashes),
        cmocka_unit_test(test_measure_bad_files),
        cmocka_unit_test(test_measure_end_to_end),
        cmocka_unit_test(test_run_backend_not_built),
        cmocka_unit_test(test_simulate_measure_run),
    };
    return cmocka_run_group_tests_name("cli", tests, setup, teardown);
}
