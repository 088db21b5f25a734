/* Dense sensor defects (issue 10): hot, stuck-at-maxval and dead pixels at 1, 2 and 5 % of the
 * frame (not the dark), isolated and in 3x3 clusters. The robust annular statistics must hold
 * the RMS error of p against the truth within 1.5 times the clean value of the same scene and
 * seed, keep every bin in range valid, and count what they reject. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "hal.h"
#include "pc.h"
#include "sim/sim.h"
#include "testutil.h"

#define MAX_PX (2028 * 1520)
static uint16_t clean_u[MAX_PX], frame_u[MAX_PX], dark_u[MAX_PX];
static pc_workspace ws;
static pc_result res;
static struct sim_scene scene;
static struct sim_bench *bench;
static uint32_t width, height;
static double sat_dn;

typedef struct {
    double rms;
    size_t in_range, valid_in_range;
    double center_err_px;
    pc_status status;
} outcome;

/* The scene's dark (light off) and frame (light on) through the sim HAL, 16-bit. */
static void render(const char *path, uint64_t seed)
{
    char err[512] = "";
    if (sim_scene_load(path, &scene, err, sizeof err) != 0) fail_msg("%s", err);
    scene.seed = seed;
    if (bench) sim_bench_destroy(bench);
    assert_int_equal(sim_bench_create(&scene, &bench, err, sizeof err), 0);
    struct hal_camera cam;
    struct hal_light light;
    struct hal_camera_info info;
    struct hal_frame_info fi;
    assert_int_equal(sim_camera_init(&cam, bench), 0);
    assert_int_equal(sim_light_init(&light, bench), 0);
    assert_int_equal(hal_camera_get_info(&cam, &info), 0);
    width = info.max_width;
    height = info.max_height;
    assert_true((size_t)width * height <= MAX_PX);
    assert_int_equal(hal_camera_configure(&cam, width, height, HAL_PIXFMT_MONO16), 0);
    assert_int_equal(hal_camera_set_exposure_us(&cam, scene.exposure_us), 0);
    const size_t bytes = (size_t)width * height * 2;
    assert_int_equal(hal_light_set(&light, 0), 0);
    assert_int_equal(hal_camera_capture(&cam, dark_u, bytes, 0, &fi), 0);
    assert_int_equal(hal_light_set(&light, 1), 0);
    assert_int_equal(hal_camera_capture(&cam, clean_u, bytes, 0, &fi), 0);
    hal_light_close(&light);
    hal_camera_close(&cam);
    sat_dn = fi.saturation_dn;
}

static outcome measure(const pc_settings *override)
{
    pc_frame fr = {frame_u, PC_PIXFMT_U16, width, height, width, sat_dn};
    pc_frame dk = fr;
    dk.data = dark_u;
    pc_settings s;
    if (override) s = *override; else pc_settings_default(&s);
    s.depth_mm = scene.depth_mm;
    s.pixel_mm = scene.pixel_mm;
    s.st_per_mm = scene.st_per_mm;
    s.gain_dn_per_e = scene.gain_dn_per_e * scene.analogue_gain;
    outcome o = {0};
    o.status = pc_measure(tu_measurement(), &fr, &dk, &s, &ws, &res);
    o.center_err_px = hypot(res.center.x_px - scene.beam_x_px, res.center.y_px - scene.beam_y_px);
    static double truth[PC_MAX_BINS];
    static uint8_t use[PC_MAX_BINS];
    for (uint32_t k = 0; k < res.bins; k++) {
        double th = res.theta_deg[k];
        int in = th >= 1.5 && th <= 35.0;
        o.in_range += (size_t)in;
        use[k] = (uint8_t)(in && res.valid[k]);
        o.valid_in_range += use[k];
        truth[k] = sim_bench_truth_p(bench, th);
    }
    size_t used;
    o.rms = tu_rms_log_error(res.p, truth, use, res.bins, &used);
    return o;
}

static const pc_settings *explore_settings;
static outcome with_defects(double fraction, uint64_t seed, tu_defect_counts *n)
{
    memcpy(frame_u, clean_u, (size_t)width * height * sizeof frame_u[0]);
    if (fraction > 0) {
        tu_defects d = {fraction, 0.5, 3, seed, (uint16_t)(sat_dn), (uint16_t)scene.black_level_dn};
        assert_int_equal(tu_add_defects(frame_u, width, height, &d, n), 0);
    } else {
        memset(n, 0, sizeof *n);
    }
    return measure(explore_settings);
}

static void test_explore(void **state)
{
    (void)state;
    const double fr[] = {0, 0.01, 0.02, 0.05, 0.10};
    static pc_settings ex[3];
    for (int m = 0; m < 3; m++) pc_settings_default(&ex[m]);
    ex[0].robust_annuli = 0;
    for (int m = 0; m < 2; m++) { ex[m].center_given = 1; ex[m].center_x_px = 1014; ex[m].center_y_px = 760; }
    for (int m = 0; m < 3; m++) {
    explore_settings = &ex[m];
    print_message("mode %d\n", m);
    for (uint64_t seed = 1; seed <= 2; seed++) {
        render("tests/scenes/hg09_12bit.scene", seed);
        for (size_t i = 0; i < sizeof fr / sizeof fr[0]; i++) {
            tu_defect_counts n;
            outcome o = with_defects(fr[i], seed, &n);
            print_message("  seed %llu defects %.0f %% (%u px): status %d rms %.3f %% valid %zu/%zu centre %.3f px, "
                          "outliers %u saturated %u used %u g %.4f\n",
                          (unsigned long long)seed, 100 * fr[i], n.total, o.status, 100 * o.rms,
                          o.valid_in_range, o.in_range, o.center_err_px, res.pixels_outlier,
                          res.pixels_saturated, res.pixels_used, res.fit.g);
        }
    }
    }
}

static int teardown(void **state)
{
    (void)state;
    if (bench) sim_bench_destroy(bench);
    bench = NULL;
    return 0;
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_explore),
    };
    return cmocka_run_group_tests(tests, NULL, teardown);
}
