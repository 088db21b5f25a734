/* The measurement instance (pipeline/pc_measurement.h) on its own: pairs in any order give one
 * result, every refusal names what was wrong, and the instance's states (fresh, pairs missing,
 * no beam, complete) each answer as documented. Frames: bench_milk_hg09 cut to 400x300, two
 * exposures (5 us for the spot, 20000 us for the halo) with two frames each, rendered once. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "measurement.h"
#include "pc.h"
#include "sim/sim.h"
#include "testutil.h"

#define W 400
#define H 300
#define SHORT_US 5
#define LONG_US 20000
enum { PAIRS = 4 };
static uint16_t frames[PAIRS][W * H], darks[PAIRS][W * H];
static const uint32_t pair_us[PAIRS] = {LONG_US, LONG_US, SHORT_US, SHORT_US};
static pc_frame frame_of[PAIRS], dark_of[PAIRS];
static pc_workspace ws;
static pc_result a, b;
static pc_settings settings;
static pc_bracket bracket;

static int render(void **state)
{
    (void)state;
    static struct sim_scene sc;
    char err[512];
    if (sim_scene_load(tu_path("tests/scenes/bench_milk_hg09.scene"), &sc, err, sizeof err)) {
        fprintf(stderr, "%s\n", err);
        return -1;
    }
    sc.width_px = W;
    sc.height_px = H;
    sc.beam_x_px = 201.3;
    sc.beam_y_px = 148.6;
    struct sim_bench *bench;
    if (sim_bench_create(&sc, &bench, err, sizeof err)) {
        fprintf(stderr, "%s\n", err);
        return -1;
    }
    struct fw_devices dev;
    memset(&dev, 0, sizeof dev);
    sim_camera_init(&dev.camera, bench);
    sim_light_init(&dev.light, bench);
    sim_clock_init(&dev.clock, bench);
    struct fw_capture_plan plan = {.width_px = W, .height_px = H, .bit_depth = sc.bit_depth,
                                   .analogue_gain = 1, .timeout_ms = 0};
    for (int i = 0; i < PAIRS; i++) {
        struct fw_capture cap;
        plan.exposure_us = pair_us[i];
        if (fw_capture_pair(&dev, &plan, &cap, err, sizeof err)) {
            fprintf(stderr, "%s\n", err);
            return -1;
        }
        memcpy(frames[i], cap.frame.data, sizeof frames[i]);
        memcpy(darks[i], cap.dark.data, sizeof darks[i]);
        frame_of[i] = cap.frame;
        frame_of[i].data = frames[i];
        dark_of[i] = cap.dark;
        dark_of[i].data = darks[i];
    }
    sim_bench_destroy(bench);
    pc_settings_default(&settings);
    settings.depth_mm = sc.depth_mm;
    settings.pixel_mm = sc.pixel_mm;
    settings.bins = 128;
    pc_bracket_single(&bracket, LONG_US);
    bracket.exposures_us[1] = SHORT_US;
    bracket.n_exposures = 2;
    bracket.frames_per_exposure = 2;
    bracket.ms_correction = 0;
    return 0;
}

static pc_status measure_in_order(const int *order, pc_result *out)
{
    pc_measurement *m = tu_measurement();
    pc_status st = pc_measurement_init(m, &settings, &bracket, NULL, &ws, NULL, 0);
    for (int i = 0; i < PAIRS && st == PC_OK; i++)
        st = pc_measurement_add_pair(m, &frame_of[order[i]], &dark_of[order[i]], pair_us[order[i]]);
    return st == PC_OK ? pc_measurement_finish(m, out) : st;
}

/* The first pair fixes centre and bins; after it, the order of the others changes nothing. */
static void test_order_after_the_first_pair_changes_nothing(void **state)
{
    (void)state;
    const int longest_first[PAIRS] = {0, 1, 2, 3}, interleaved[PAIRS] = {0, 2, 1, 3};
    const int short_between[PAIRS] = {0, 3, 2, 1};
    assert_int_equal(measure_in_order(longest_first, &a), PC_OK);
    assert_true(a.n_valid > 40);
    assert_true(a.absolute_ok); /* the 5 us spot is unsaturated */
    const int *others[2] = {interleaved, short_between};
    for (int k = 0; k < 2; k++) {
        assert_int_equal(measure_in_order(others[k], &b), PC_OK);
        /* the spot total sums the two 5 us frames in another order: equal to rounding */
        assert_true(fabs(b.spot_dn_per_us - a.spot_dn_per_us) <= 1e-12 * a.spot_dn_per_us);
        assert_int_equal(b.n_valid, a.n_valid);
        assert_memory_equal(b.valid, a.valid, sizeof a.valid);
        assert_memory_equal(b.flags, a.flags, sizeof a.flags);
        /* rounding only: a derivative that nearly cancels (p near 0 in a noisy bin) carries the
         * sums' last digits up to about 1e-7 of its error through the window's fit */
        for (uint32_t i = 0; i < a.bins; i++)
            if (fabs(b.p[i] - a.p[i]) > 1e-9 * fabs(a.p[i]) + 1e-6 * a.p_err[i])
                fail_msg("order %d bin %u: p %.17g against %.17g", k, i, b.p[i], a.p[i]);
        assert_true(fabs(b.fit.g - a.fit.g) < 1e-9);
    }
}

/* Shortest first: the centre comes from the faint frame, poorer, and the measurement stands. */
static void test_shortest_first_still_measures(void **state)
{
    (void)state;
    const int shortest_first[PAIRS] = {2, 0, 3, 1};
    assert_int_equal(measure_in_order(shortest_first, &b), PC_OK);
    print_message("  shortest first: centre (%.3f, %.3f), g %.4f; longest first: (%.3f, %.3f), g %.4f\n",
                  b.center.x_px, b.center.y_px, b.fit.g, a.center.x_px, a.center.y_px, a.fit.g);
    /* why the longest goes first: the 5 us halo is too faint for the refinement on its symmetry,
     * so the centre is about half a pixel off (0.6 px here) against 0.03 px from the 20000 us */
    double err_short = hypot(b.center.x_px - 201.3, b.center.y_px - 148.6);
    double err_long = hypot(a.center.x_px - 201.3, a.center.y_px - 148.6);
    assert_true(err_long < 0.05);
    assert_true(err_short < 1.0 && err_short > err_long);
    assert_true(fabs(b.fit.g - 0.9) < 0.02);
}

static void expect_init_refused(const pc_bracket *br, const char *needle)
{
    char msg[256] = "";
    pc_measurement *m = tu_measurement();
    assert_int_equal(pc_measurement_init(m, &settings, br, NULL, &ws, msg, sizeof msg), PC_ERR_ARGUMENT);
    if (!strstr(msg, needle)) fail_msg("expected '%s' in '%s'", needle, msg);
}

static void test_init_refusals_name_the_value(void **state)
{
    (void)state;
    pc_bracket br = bracket;
    br.n_exposures = 0;
    expect_init_refused(&br, "0 exposures in the bracket, expected 1 to 8");
    br = bracket;
    br.frames_per_exposure = 65;
    expect_init_refused(&br, "65 frames per exposure, expected 1 to 64");
    br = bracket;
    br.exposures_us[1] = LONG_US;
    expect_init_refused(&br, "exposure 20000 us is listed twice or is 0");
    br = bracket;
    br.exposures_us[1] = 0;
    expect_init_refused(&br, "exposure 0 us is listed twice or is 0");
    pc_settings bad = settings;
    bad.bins = 3;
    char msg[256] = "";
    assert_int_equal(pc_measurement_init(tu_measurement(), &bad, &bracket, NULL, &ws, msg, sizeof msg),
                     PC_ERR_ARGUMENT);
    assert_non_null(strstr(msg, "bins is 3"));
    /* a reference that does not line up is refused, not used */
    static pc_reference ref;
    memset(&ref, 0, sizeof ref);
    ref.valid = 1;
    ref.bins = 64;
    ref.profile.bins = 32;
    ref.r_max_px = 100;
    ref.spot_dn_per_us = 1;
    assert_int_equal(pc_measurement_init(tu_measurement(), &settings, &bracket, &ref, &ws, msg, sizeof msg),
                     PC_ERR_ARGUMENT);
    assert_non_null(strstr(msg, "reference has 64 bins (profile 32)"));
}

static void test_pairs_refused_and_missing(void **state)
{
    (void)state;
    pc_measurement *m = tu_measurement();
    assert_int_equal(pc_measurement_init(m, &settings, &bracket, NULL, &ws, NULL, 0), PC_OK);
    assert_int_equal(pc_measurement_exposure_us(m, 0), LONG_US); /* longest first */
    assert_int_equal(pc_measurement_exposure_us(m, 1), SHORT_US);
    assert_int_equal(pc_measurement_exposure_us(m, 2), 0);
    assert_int_equal(pc_measurement_pairs_left(m), 4);
    assert_int_equal(pc_measurement_finish(m, &b), PC_ERR_ARGUMENT); /* nothing added yet */
    /* an exposure the bracket does not have */
    assert_int_equal(pc_measurement_add_pair(m, &frame_of[0], &dark_of[0], 1000), PC_ERR_ARGUMENT);
    assert_int_equal(pc_measurement_add_pair(m, &frame_of[0], &dark_of[0], LONG_US), PC_OK);
    /* a frame of another size than the first */
    pc_frame small = frame_of[1], small_dark = dark_of[1];
    small.width = small_dark.width = W - 1;
    assert_int_equal(pc_measurement_add_pair(m, &small, &small_dark, LONG_US), PC_ERR_FRAME);
    assert_int_equal(pc_measurement_add_pair(m, &frame_of[1], &dark_of[1], LONG_US), PC_OK);
    /* a third frame at an exposure that takes two */
    assert_int_equal(pc_measurement_add_pair(m, &frame_of[1], &dark_of[1], LONG_US), PC_ERR_ARGUMENT);
    assert_int_equal(pc_measurement_pairs_left(m), 2);
    assert_int_equal(pc_measurement_finish(m, &b), PC_ERR_ARGUMENT); /* the 5 us pairs are missing */
    assert_int_equal(pc_measurement_add_pair(m, &frame_of[2], &dark_of[2], SHORT_US), PC_OK);
    assert_int_equal(pc_measurement_add_pair(m, &frame_of[3], &dark_of[3], SHORT_US), PC_OK);
    assert_int_equal(pc_measurement_pairs_left(m), 0);
    assert_int_equal(pc_measurement_finish(m, &b), PC_OK);
}

/* No beam in the first pair: the instance takes no more pairs and finish reports the flag. */
static void test_no_beam_stops_the_instance(void **state)
{
    (void)state;
    pc_measurement *m = tu_measurement();
    assert_int_equal(pc_measurement_init(m, &settings, &bracket, NULL, &ws, NULL, 0), PC_OK);
    /* the dark as the frame: nothing lit */
    assert_int_equal(pc_measurement_add_pair(m, &dark_of[0], &dark_of[0], LONG_US), PC_ERR_NO_BEAM);
    assert_int_equal(pc_measurement_add_pair(m, &frame_of[1], &dark_of[1], LONG_US), PC_ERR_NO_BEAM);
    assert_int_equal(pc_measurement_finish(m, &b), PC_ERR_NO_BEAM);
    assert_true(b.global_flags & PC_GFLAG_NO_BEAM);
    assert_int_equal(b.n_valid, 0);
    assert_int_equal(b.bins, settings.bins);
    for (uint32_t i = 0; i < b.bins; i++) assert_true(b.flags[i] & PC_FLAG_FEW_PIXELS);
    /* with the centre given the same pair is measured, flagged no_beam, with no valid bin */
    pc_settings given = settings;
    given.center_given = 1;
    given.center_x_px = 201.3;
    given.center_y_px = 148.6;
    pc_bracket one;
    pc_bracket_single(&one, LONG_US);
    assert_int_equal(pc_measurement_init(m, &given, &one, NULL, &ws, NULL, 0), PC_OK);
    assert_int_equal(pc_measurement_add_pair(m, &dark_of[0], &dark_of[0], LONG_US), PC_OK);
    assert_int_equal(pc_measurement_finish(m, &b), PC_ERR_NO_DATA);
    assert_true(b.global_flags & PC_GFLAG_NO_BEAM);
    assert_true(b.global_flags & PC_GFLAG_NO_HALO);
}

/* A reference made from clear water lines up with the measurement that uses it. */
static void test_reference_from_the_same_instance(void **state)
{
    (void)state;
    static pc_reference ref;
    pc_measurement *m = tu_measurement();
    assert_int_equal(pc_measurement_init(m, &settings, &bracket, NULL, &ws, NULL, 0), PC_OK);
    for (int i = 0; i < PAIRS; i++)
        assert_int_equal(pc_measurement_add_pair(m, &frame_of[i], &dark_of[i], pair_us[i]), PC_OK);
    assert_int_equal(pc_measurement_finish_reference(m, &ref, &b), PC_OK);
    assert_true(ref.valid);
    assert_int_equal(ref.bins, settings.bins);
    assert_int_equal(ref.spot_exposure_us, SHORT_US);
    assert_true(ref.aperture_px > 3 && ref.spot_dn_per_us > 0);
    /* the medium against itself: transmission 1 within its error, flagged too_clear */
    pc_settings other = settings;
    other.bins = 64; /* the reference's bins win */
    assert_int_equal(pc_measurement_init(m, &other, &bracket, &ref, &ws, NULL, 0), PC_OK);
    for (int i = 0; i < PAIRS; i++)
        assert_int_equal(pc_measurement_add_pair(m, &frame_of[i], &dark_of[i], pair_us[i]), PC_OK);
    pc_status st = pc_measurement_finish(m, &b);
    assert_int_equal(b.bins, settings.bins);
    assert_true(b.global_flags & PC_GFLAG_TOO_CLEAR);
    assert_false(b.st_measured);
    /* the profile minus T times itself leaves noise: no halo left to invert */
    assert_true(st == PC_ERR_NO_DATA || b.n_valid < a.n_valid / 2);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_order_after_the_first_pair_changes_nothing),
        cmocka_unit_test(test_shortest_first_still_measures),
        cmocka_unit_test(test_init_refusals_name_the_value),
        cmocka_unit_test(test_pairs_refused_and_missing),
        cmocka_unit_test(test_no_beam_stops_the_instance),
        cmocka_unit_test(test_reference_from_the_same_instance),
    };
    return cmocka_run_group_tests(tests, render, NULL);
}
