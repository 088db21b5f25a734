/* Issue 2's acceptance tests: the whole chain (simulated bench through the HAL, pipeline)
 * recovers p over 1.5 to 35 degrees. Truth: the scene's own p(theta). Metric: RMS of log p
 * with the common scale removed, over every bin whose centre lies in 1.5-35 deg; all of those
 * bins must be valid. Tolerances are the issue's: 1 % noise-free, 3 % with a realistic 12-bit
 * sensor. The centre must be within 0.2 px of the scene's beam. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "hal.h"
#include "pc.h"
#include "sim/sim.h"
#include "testutil.h"

#define MAX_PX (2028 * 1520)
static float frame_f[MAX_PX], dark_f[MAX_PX];
static uint16_t frame_u[MAX_PX], dark_u[MAX_PX];
static pc_workspace ws;
static pc_result res;
static struct sim_scene scene;

typedef struct {
    double rms, center_err_px;
    size_t bins_in_range, bins_valid_in_range;
    pc_status status;
} outcome;

typedef void (*frame_edit)(uint16_t *frame, uint16_t *dark, uint32_t w, uint32_t h);

/* Captures dark (light off) and frame (light on) through the sim HAL; float frames when the
 * scene has no quantisation. */
static void capture(struct sim_bench *b, int f32, uint32_t *w, uint32_t *h, double *sat)
{
    struct hal_camera cam;
    struct hal_light light;
    assert_int_equal(sim_camera_init(&cam, b), 0);
    assert_int_equal(sim_light_init(&light, b), 0);
    struct hal_camera_info info;
    assert_int_equal(hal_camera_get_info(&cam, &info), 0);
    *w = info.max_width;
    *h = info.max_height;
    assert_true((size_t)*w * *h <= MAX_PX);
    hal_pixfmt fmt = f32 ? HAL_PIXFMT_F32 : HAL_PIXFMT_MONO16;
    assert_int_equal(hal_camera_configure(&cam, *w, *h, fmt), 0);
    assert_int_equal(hal_camera_set_exposure_us(&cam, scene.exposure_us), 0);
    struct hal_frame_info fi;
    void *fb = f32 ? (void *)frame_f : (void *)frame_u, *db = f32 ? (void *)dark_f : (void *)dark_u;
    size_t bytes = (size_t)*w * *h * (f32 ? 4 : 2);
    assert_int_equal(hal_light_set(&light, 0), 0);
    assert_int_equal(hal_camera_capture(&cam, db, bytes, 0, &fi), 0);
    assert_int_equal(hal_light_set(&light, 1), 0);
    assert_int_equal(hal_camera_capture(&cam, fb, bytes, 0, &fi), 0);
    hal_light_close(&light);
    *sat = fi.saturation_dn;
    hal_camera_close(&cam);
}

static outcome run_scene(const char *path, int f32, const pc_settings *override, frame_edit edit,
                         void (*scene_edit)(struct sim_scene *))
{
    char err[512] = "";
    int rc = sim_scene_load(path, &scene, err, sizeof err);
    if (rc != 0) fail_msg("%s", err);
    if (f32) scene.effects &= ~(1u << SIM_FX_QUANTISATION);
    if (scene_edit) scene_edit(&scene);
    struct sim_bench *b = NULL;
    assert_int_equal(sim_bench_create(&scene, &b, err, sizeof err), 0);
    uint32_t w, h;
    double sat;
    capture(b, f32, &w, &h, &sat);
    if (edit && !f32) edit(frame_u, dark_u, w, h);
    pc_frame fr = {f32 ? (void *)frame_f : (void *)frame_u, f32 ? PC_PIXFMT_F32 : PC_PIXFMT_U16, w, h, w, sat};
    pc_frame dk = fr;
    dk.data = f32 ? (void *)dark_f : (void *)dark_u;
    pc_settings s;
    if (override) s = *override; else pc_settings_default(&s);
    s.depth_mm = scene.depth_mm;
    s.pixel_mm = scene.pixel_mm;
    if (!override) s.st_per_mm = scene.st_per_mm;
    s.gain_dn_per_e = scene.gain_dn_per_e * scene.analogue_gain;
    outcome o = {0};
    o.status = pc_measure(tu_measurement(), &fr, &dk, &s, &ws, &res);
    o.center_err_px = hypot(res.center.x_px - scene.beam_x_px, res.center.y_px - scene.beam_y_px);
    static double truth[PC_MAX_BINS];
    static uint8_t use[PC_MAX_BINS];
    for (uint32_t k = 0; k < res.bins; k++) {
        double th = res.theta_deg[k];
        int in = th >= 1.5 && th <= 35.0;
        o.bins_in_range += in;
        use[k] = in && res.valid[k];
        o.bins_valid_in_range += use[k];
        truth[k] = sim_bench_truth_p(b, th);
        /* hard cases: every output finite, and p > 0 where valid */
        assert_true(isfinite(res.p[k]) && isfinite(res.p_err[k]) && isfinite(res.theta_deg[k]));
        if (res.valid[k]) assert_true(res.p[k] > 0);
    }
    size_t used;
    o.rms = tu_rms_log_error(res.p, truth, use, res.bins, &used);
    sim_bench_destroy(b);
    return o;
}

static void expect_recovery(const char *path, int f32, double tol)
{
    outcome o = run_scene(path, f32, NULL, NULL, NULL);
    print_message("  %-36s %s rms %.3f %% (tol %.0f %%), centre off by %.3f px, %zu/%zu bins valid, g %.4f +- %.4f\n",
                  path, f32 ? "ideal " : "12-bit", 100 * o.rms, 100 * tol, o.center_err_px,
                  o.bins_valid_in_range, o.bins_in_range, res.fit.g, res.fit.g_err);
    assert_int_equal(o.status, PC_OK);
    assert_true(o.bins_in_range > 100);
    assert_int_equal(o.bins_valid_in_range, o.bins_in_range);
    assert_true(o.rms <= tol);
    assert_true(o.center_err_px < 0.2);
}

static void test_ideal_hg06(void **s) { (void)s; expect_recovery("tests/scenes/hg06_ideal.scene", 1, 0.01); }
static void test_ideal_hg08(void **s) { (void)s; expect_recovery("tests/scenes/hg08_ideal.scene", 1, 0.01); }
static void test_ideal_hg09(void **s) { (void)s; expect_recovery("tests/scenes/hg09_ideal.scene", 1, 0.01); }
static void test_ideal_hg097(void **s) { (void)s; expect_recovery("tests/scenes/hg097_ideal.scene", 1, 0.01); }
static void test_ideal_tthg(void **s) { (void)s; expect_recovery("tests/scenes/tthg_ideal.scene", 1, 0.01); }
static void test_12bit_hg06(void **s) { (void)s; expect_recovery("tests/scenes/hg06_12bit.scene", 0, 0.03); }
static void test_12bit_hg08(void **s) { (void)s; expect_recovery("tests/scenes/hg08_12bit.scene", 0, 0.03); }
static void test_12bit_hg09(void **s) { (void)s; expect_recovery("tests/scenes/hg09_12bit.scene", 0, 0.03); }
static void test_12bit_hg097(void **s) { (void)s; expect_recovery("tests/scenes/hg097_12bit.scene", 0, 0.03); }
static void test_12bit_tthg(void **s) { (void)s; expect_recovery("tests/scenes/tthg_12bit.scene", 0, 0.03); }
static void test_12bit_offcenter(void **s) { (void)s; expect_recovery("tests/scenes/offcenter_hg09_12bit.scene", 0, 0.03); }

/* ---- hard cases: finite or flagged, never a crash (run_scene asserts finiteness) ---- */
static void test_hard_g099(void **state)
{
    (void)state;
    outcome o = run_scene("tests/scenes/hg099_12bit.scene", 0, NULL, NULL, NULL);
    print_message("  g=0.99: status %d, g %.4f, %zu/%zu valid, rms %.3f %%\n", o.status, res.fit.g,
                  o.bins_valid_in_range, o.bins_in_range, 100 * o.rms);
    assert_true(o.center_err_px < 0.2);
}

static void test_hard_isotropic(void **state)
{
    (void)state;
    outcome o = run_scene("tests/scenes/iso_12bit.scene", 0, NULL, NULL, NULL);
    print_message("  g=0: status %d, g %.4f +- %.4f, %zu/%zu valid, rms %.3f %%\n", o.status,
                  res.fit.g, res.fit.g_err, o.bins_valid_in_range, o.bins_in_range, 100 * o.rms);
    assert_true(o.center_err_px < 0.2);
}

/* A halo at signal-to-noise about 1 per pixel: the bins stay right within their errors. */
static void test_hard_low_snr(void **state)
{
    (void)state;
    outcome o = run_scene("tests/scenes/lowsnr_hg09.scene", 0, NULL, NULL, NULL);
    print_message("  SNR~1 per pixel: status %d, %zu/%zu valid, rms %.3f %%\n", o.status,
                  o.bins_valid_in_range, o.bins_in_range, 100 * o.rms);
    assert_int_equal(o.status, PC_OK);
    assert_true(o.rms < 0.05);
    for (uint32_t k = 0; k < res.bins; k++)
        if (res.valid[k]) assert_true(res.p[k] >= 3.0 * res.p_err[k]);
}

/* ... and a hundred times fainter, about 0.01 per pixel: the faint bins are flagged, not filled. */
static void fainter(struct sim_scene *s) { s->beam_power_e_per_us *= 0.01; }
static void test_hard_snr_below_one_per_bin(void **state)
{
    (void)state;
    outcome o = run_scene("tests/scenes/lowsnr_hg09.scene", 0, NULL, NULL, fainter);
    uint32_t low = 0;
    for (uint32_t k = 0; k < res.bins; k++) low += (res.flags[k] & PC_FLAG_LOW_SNR) != 0;
    print_message("  SNR~0.01 per pixel: status %d, %u valid, %u flagged low SNR\n", o.status,
                  res.n_valid, low);
    assert_true(low > 0);
    for (uint32_t k = 0; k < res.bins; k++)
        if (res.valid[k]) assert_true(res.p[k] >= 3.0 * res.p_err[k]);
}

static void test_hard_all_dark(void **state)
{
    (void)state;
    outcome o = run_scene("tests/scenes/dark_only.scene", 0, NULL, NULL, NULL);
    assert_int_equal(o.status, PC_ERR_NO_BEAM);
    assert_true(res.global_flags & PC_GFLAG_NO_BEAM);
    assert_int_equal(res.n_valid, 0);
}

static void saturate_everything(struct sim_scene *s) { s->beam_power_e_per_us *= 1e5; }
static void test_hard_all_saturated(void **state)
{
    (void)state;
    outcome o = run_scene("tests/scenes/hg09_12bit.scene", 0, NULL, NULL, saturate_everything);
    assert_int_not_equal(o.status, PC_OK);
    assert_int_equal(res.n_valid, 0);
}

static void beam_outside(struct sim_scene *s) { s->beam_x_px = -400; s->beam_y_px = -300; }
static void test_hard_no_beam_in_frame(void **state)
{
    (void)state;
    outcome o = run_scene("tests/scenes/hg09_12bit.scene", 0, NULL, NULL, beam_outside);
    assert_int_not_equal(o.status, PC_OK);
    assert_int_equal(res.n_valid, 0);
}

static void test_hard_center_outside(void **state)
{
    (void)state;
    pc_settings s;
    pc_settings_default(&s);
    s.center_given = 1;
    s.center_x_px = 5000;
    s.center_y_px = -20;
    outcome o = run_scene("tests/scenes/hg09_12bit.scene", 0, &s, NULL, NULL);
    assert_int_not_equal(o.status, PC_OK);
    assert_true(res.global_flags & PC_GFLAG_CENTER_OUTSIDE);
    assert_int_equal(res.n_valid, 0);
}

static void test_hard_more_bins_than_radius(void **state)
{
    (void)state;
    pc_settings s;
    pc_settings_default(&s);
    s.bins = PC_MAX_BINS;
    s.r_max_px = 300; /* 1024 bins over 300 px of radius */
    outcome o = run_scene("tests/scenes/hg09_12bit.scene", 0, &s, NULL, NULL);
    assert_true(res.global_flags & PC_GFLAG_TOO_FEW_RADII);
    print_message("  1024 bins over 300 px: status %d, %u valid\n", o.status, res.n_valid);
}

/* 1 % hot and 1 % dead pixels: rejected, and the recovery still holds to 3 %. */
static void hot_and_dead(uint16_t *f, uint16_t *d, uint32_t w, uint32_t h)
{
    (void)d;
    uint64_t x = 12345;
    for (size_t i = 0; i < (size_t)w * h; i++) {
        x = x * 6364136223846793005ull + 1442695040888963407ull;
        uint32_t u = (uint32_t)(x >> 33) % 200;
        if (u == 0) f[i] = 4095;           /* hot: stuck at full scale */
        else if (u == 1) f[i] = 0;          /* dead */
    }
}
static void test_hard_hot_dead_pixels(void **state)
{
    (void)state;
    outcome o = run_scene("tests/scenes/hg09_12bit.scene", 0, NULL, hot_and_dead, NULL);
    print_message("  1 %% hot/dead: rms %.3f %%, %u outliers rejected, %zu/%zu valid\n", 100 * o.rms,
                  res.pixels_outlier, o.bins_valid_in_range, o.bins_in_range);
    assert_int_equal(o.status, PC_OK);
    assert_true(res.pixels_outlier > 10000);
    assert_true(o.rms <= 0.03);
    assert_true(o.center_err_px < 0.2);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_ideal_hg06), cmocka_unit_test(test_ideal_hg08),
        cmocka_unit_test(test_ideal_hg09), cmocka_unit_test(test_ideal_hg097),
        cmocka_unit_test(test_ideal_tthg), cmocka_unit_test(test_12bit_hg06),
        cmocka_unit_test(test_12bit_hg08), cmocka_unit_test(test_12bit_hg09),
        cmocka_unit_test(test_12bit_hg097), cmocka_unit_test(test_12bit_tthg),
        cmocka_unit_test(test_12bit_offcenter), cmocka_unit_test(test_hard_g099),
        cmocka_unit_test(test_hard_isotropic), cmocka_unit_test(test_hard_low_snr), cmocka_unit_test(test_hard_snr_below_one_per_bin),
        cmocka_unit_test(test_hard_all_dark), cmocka_unit_test(test_hard_all_saturated),
        cmocka_unit_test(test_hard_no_beam_in_frame), cmocka_unit_test(test_hard_center_outside),
        cmocka_unit_test(test_hard_more_bins_than_radius), cmocka_unit_test(test_hard_hot_dead_pixels),
    };
    return cmocka_run_group_tests_name("recovery", tests, NULL, NULL);
}
