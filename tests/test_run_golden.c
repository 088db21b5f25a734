/* make run's result against a recorded golden. Issue 9 moved the measurement from firmware/ into
 * the pipeline (pc_measurement) without changing a number: the files `make run` wrote at commit
 * e0a16a9, before the move, matched byte for byte. Issue 10 then changed the numbers on purpose
 * (the multiple-scattering correction's model error is a systematic, no longer per-bin noise;
 * columns and guard rails added), and the golden was recorded again from that code; and once
 * more when the forward end's biases were corrected (the profile's curvature within a bin, the
 * derivative's log-curvature, ms_dominated bins: RMS log error of p against HG 0.9 over the
 * valid bins 3.8 % before, 2.0 % after); and when the bias-variance window became the default
 * (RMS 2.35 % against HG 0.9 before and after, by this golden's own valid bins); and when the
 * clear-water scene took its own noise seed (it drew the sample's noise: RMS 1.88 %). It guards every later change that should not move a
 * number.
 * Tolerance: the files print 9 significant digits; 1e-7 relative (plus 1e-12 absolute for the
 * zeros of invalid bins) leaves room for libm's last-bit differences on another architecture
 * (the qemu cross run) and nothing else: on x86-64 the files are byte for byte the same. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "testutil.h"

#define ROWS 256
static char dir[256];

static int setup(void **state)
{
    (void)state;
    if (tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-golden-XXXXXX")) return -1;
    return tu_sh("%s run --board %s --scene %s --reference-scene %s --out %s >%s/log 2>&1",
                 tu_phasecam(), tu_path("board/sim.conf"),
                 tu_path("tests/scenes/bench_ms_milk_hg09.scene"),
                 tu_path("tests/scenes/bench_clear_water.scene"), dir, dir);
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

static void same_as_golden(const char *golden_rel, const char *name)
{
    static double g[4][ROWS + 1], n[4][ROWS + 1];
    double *gc[4] = {g[0], g[1], g[2], g[3]}, *nc[4] = {n[0], n[1], n[2], n[3]};
    char path[300];
    snprintf(path, sizeof path, "%s/latest/%s", dir, name);
    int rows_golden = tu_read_csv(tu_path(golden_rel), 4, gc, ROWS + 1);
    int rows_now = tu_read_csv(path, 4, nc, ROWS + 1);
    assert_int_equal(rows_golden, ROWS);
    assert_int_equal(rows_now, ROWS);
    int differ = 0, valid = 0;
    for (int k = 0; k < ROWS; k++) {
        for (int c = 0; c < 3; c++) {
            double a = g[c][k], b = n[c][k];
            if (fabs(a - b) > 1e-7 * fabs(a) + 1e-12) {
                if (differ++ < 5)
                    print_error("%s row %d column %d: %.9g now, %.9g in the golden\n", name, k, c, b, a);
            }
        }
        if (g[3][k] != n[3][k] && differ++ < 5)
            print_error("%s row %d: valid %g now, %g in the golden\n", name, k, n[3][k], g[3][k]);
        valid += g[3][k] == 1;
    }
    print_message("  %s: %d rows, %d valid, %d values differ\n", name, ROWS, valid, differ);
    assert_true(valid > 100); /* the golden is a real measurement, not an empty table */
    assert_int_equal(differ, 0);
}

static void test_phase_function_unchanged(void **state)
{
    (void)state;
    same_as_golden("tests/golden/make_run_result.csv", "result.csv");
}

static void test_absolute_scattering_unchanged(void **state)
{
    (void)state;
    same_as_golden("tests/golden/make_run_result_beta.csv", "result_beta.csv");
}

/* The renderer export describes the medium that was measured: its mean cosine (trapezoid over
 * the nodes, uniform in cos theta) equals the HG fit's g to 0.005. make run's two-term fit is
 * degenerate (g1 at its bound, w = 0.15 +- 26): not determined, so not the export's model (built
 * from it, the export's mean cosine was 0.9993 against g = 0.9025). */
static void test_export_mean_cosine(void **state)
{
    (void)state;
    static char xml[1 << 20], json[1 << 20];
    char path[300];
    snprintf(path, sizeof path, "%s/latest/result.tabphase.xml", dir);
    assert_true(tu_slurp(path, xml, sizeof xml) > 0);
    snprintf(path, sizeof path, "%s/latest/result.json", dir);
    assert_true(tu_slurp(path, json, sizeof json) > 0);
    const char *g_at = strstr(json, "\"hg_fit\"");
    assert_non_null(g_at);
    g_at = strstr(g_at, "\"g\": ");
    assert_non_null(g_at);
    double g = strtod(g_at + 5, NULL);
    const char *det = strstr(json, "\"determined\": ");
    assert_non_null(det);
    assert_int_equal(atoi(det + 14), 0);
    assert_non_null(strstr(xml, "from the fitted HG (g = "));
    const char *v = strstr(xml, "name=\"values\" value=\"");
    assert_non_null(v);
    v += strlen("name=\"values\" value=\"");
    static double val[70000];
    int n = 0;
    for (char *end; n < 70000; v = end) {
        while (*v == ',' || *v == ' ') v++;
        val[n] = strtod(v, &end);
        if (end == v) break;
        n++;
    }
    assert_true(n >= 1025);
    double dmu = 2.0 / (n - 1), num = 0, den = 0;
    for (int i = 0; i + 1 < n; i++) {
        double mu0 = -1.0 + dmu * i, mu1 = mu0 + dmu;
        num += 0.5 * (val[i] * mu0 + val[i + 1] * mu1) * dmu;
        den += 0.5 * (val[i] + val[i + 1]) * dmu;
    }
    double mean_cos = num / den;
    print_message("  export: %d nodes, mean cosine %.5f, HG g %.5f\n", n, mean_cos, g);
    assert_true(fabs(mean_cos - g) < 0.005);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_phase_function_unchanged),
        cmocka_unit_test(test_absolute_scattering_unchanged),
        cmocka_unit_test(test_export_mean_cosine),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
