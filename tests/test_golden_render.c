/* The pipeline against frames from an independent forward model (tests/golden/render_frame.py,
 * numpy/scipy, no code shared with hal/sim): noise-free recovery of p over 1.5 to 35 degrees.
 * Tolerance 1 % RMS of log p with the scale removed (issue 2); the python model's own error
 * (Simpson on 4001 nodes, log-log interpolation of Psi) is below 0.01 %. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "pc.h"
#include "testutil.h"

#define W 1014
#define H 760
static float frame[W * H];
static pc_workspace ws;
static pc_result res;
static double truth_th[2000], truth_p[2000];

static double truth_at(int n, double th)
{
    for (int i = 1; i < n; i++)
        if (truth_th[i] >= th) {
            double f = (th - truth_th[i - 1]) / (truth_th[i] - truth_th[i - 1]);
            return exp((1 - f) * log(truth_p[i - 1]) + f * log(truth_p[i]));
        }
    return truth_p[n - 1];
}

static void render(const char *dir, double cx, double cy, double st, const char *medium)
{
    char cmd[512];
    snprintf(cmd, sizeof cmd,
             "/usr/bin/python3 tests/golden/render_frame.py %s %d %d %.4f %.4f 0.1 50 0.004 %.5f 1e9 %s",
             dir, W, H, cx, cy, st, medium);
    assert_int_equal(system(cmd), 0);
    char path[300];
    snprintf(path, sizeof path, "%s/frame.f32", dir);
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    assert_int_equal(fread(frame, sizeof(float), W * H, f), W * H);
    fclose(f);
}

static double recover(const char *dir, double cx, double cy, double st, int use_st, int exact,
                      size_t *used)
{
    char path[300];
    snprintf(path, sizeof path, "%s/truth.csv", dir);
    double *cols[2] = {truth_th, truth_p};
    int n = tu_read_csv(path, 2, cols, 2000);
    assert_true(n > 100);
    pc_frame fr = {frame, PC_PIXFMT_F32, W, H, W, 1e30};
    pc_settings s;
    pc_settings_default(&s);
    s.pixel_mm = 0.1;
    s.st_per_mm = use_st ? st : -1;
    s.exact_geometry = exact;
    s.read_noise_dn = 0;
    assert_int_equal(pc_measure(tu_measurement(), &fr, NULL, &s, &ws, &res), PC_OK);
    assert_true(fabs(res.center.x_px - cx) < 0.05);
    assert_true(fabs(res.center.y_px - cy) < 0.05);
    static double tp[PC_MAX_BINS];
    static uint8_t use[PC_MAX_BINS];
    size_t in_range = 0;
    for (uint32_t k = 0; k < res.bins; k++) {
        double th = res.theta_deg[k];
        int want = th >= 1.5 && th <= 35.0;
        in_range += want;
        use[k] = want && res.valid[k];
        tp[k] = truth_at(n, exact ? th : atan(res.r_px[k] * 0.1 / 50) * 180 / M_PI);
    }
    double rms = tu_rms_log_error(res.p, tp, use, res.bins, used);
    /* every bin in the range must be valid: a measurement over 1.5-35 deg, not a subset */
    assert_int_equal(*used, in_range);
    return rms;
}

static void case_medium(const char *medium, const char *dir)
{
    const double cx = 500.3, cy = 381.6, st = 0.0045;
    render(dir, cx, cy, st, medium);
    size_t used;
    double rms = recover(dir, cx, cy, st, 1, 1, &used);
    print_message("  %-22s rms log error %.3f %% over %zu bins\n", medium, 100 * rms, used);
    assert_true(rms < 0.01);
}

static void test_hg06(void **s) { (void)s; case_medium("hg 0.6", "build/golden/hg06"); }
static void test_hg09(void **s) { (void)s; case_medium("hg 0.9", "build/golden/hg09"); }
static void test_hg097(void **s) { (void)s; case_medium("hg 0.97", "build/golden/hg097"); }
static void test_tthg(void **s) { (void)s; case_medium("tthg 0.95 -0.3 0.9", "build/golden/tthg"); }

/* The knobs move the error the way docs/PHYSICS.md "Exact geometry" says: the small-angle Eq. 9 and the missing slant
 * correction are both worse than the exact inversion on the same frame. */
static void test_exact_geometry_and_slant_matter(void **state)
{
    (void)state;
    const double cx = 500.3, cy = 381.6, st = 0.008;
    render("build/golden/hg09_st8", cx, cy, st, "hg 0.9");
    size_t used;
    double exact = recover("build/golden/hg09_st8", cx, cy, st, 1, 1, &used);
    double no_slant = recover("build/golden/hg09_st8", cx, cy, st, 0, 1, &used);
    double small = recover("build/golden/hg09_st8", cx, cy, st, 0, 0, &used);
    print_message("  exact %.3f %%, no slant %.3f %%, small-angle %.3f %%\n", 100 * exact,
                  100 * no_slant, 100 * small);
    assert_true(exact < 0.01);
    assert_true(no_slant > 2 * exact);
    assert_true(small > 2 * no_slant);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_hg06), cmocka_unit_test(test_hg09), cmocka_unit_test(test_hg097),
        cmocka_unit_test(test_tthg), cmocka_unit_test(test_exact_geometry_and_slant_matter),
    };
    return cmocka_run_group_tests_name("golden_render", tests, NULL, NULL);
}
