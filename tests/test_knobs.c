/* Issue 4: every accuracy knob moves the error the way it should on a scene where it matters,
 * and none turns a hard case into a NaN or a crash. Each comparison runs the same scene, seed
 * and frames with the knob on and off, so the difference is the knob's alone. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "pc.h"
#include "sim/sim.h"
#include "testutil.h"

static pc_result res;

static tu_outcome run(const tu_run *r)
{
    tu_outcome o;
    (void)tu_run_scene(r, &res, &o);
    for (uint32_t k = 0; k < res.bins; k++) {
        assert_true(isfinite(res.p[k]) && isfinite(res.p_err[k]) && isfinite(res.theta_deg[k]));
        assert_true(isfinite(res.beta_per_mm_sr[k]));
        if (res.valid[k]) assert_true(res.p[k] > 0 && res.p_err[k] >= 0);
    }
    return o;
}

static void show(const char *what, const tu_outcome *o)
{
    print_message("  %-44s rms %7.3f %%  coverage %5.1f %%  centre %.3f px  rc %d\n", what,
                  100 * o->rms, 100 * o->coverage, o->center_err_px, o->rc);
}

static void test_bins(void **state)
{
    (void)state;
    tu_run r;
    tu_run_default(&r, "tests/scenes/hg097_ideal.scene");
    r.float_frames = 1;
    r.settings.bins = 32;
    tu_outcome coarse = run(&r);
    r.settings.bins = 256;
    tu_outcome fine = run(&r);
    show("g 0.97 ideal, 32 bins", &coarse);
    show("g 0.97 ideal, 256 bins", &fine);
    assert_true(fine.rms < coarse.rms);
    assert_true(fine.coverage >= coarse.coverage);
}

static void test_center_refinement(void **state)
{
    (void)state;
    tu_run r;
    tu_run_default(&r, "tests/scenes/offcenter_hg09_12bit.scene");
    r.settings.refine_center = 0;
    tu_outcome off = run(&r);
    r.settings.refine_center = 1;
    tu_outcome on = run(&r);
    show("off-centre, centroid only", &off);
    show("off-centre, refined on the halo", &on);
    assert_true(on.center_err_px < off.center_err_px);
    assert_true(on.center_err_px < 0.05);
}

static void test_regulariser(void **state)
{
    (void)state;
    tu_run r;
    tu_run_default(&r, "tests/scenes/hg097_12bit.scene");
    r.settings.deriv_rel_err = 0; /* the window never widens: +-2 bins everywhere */
    tu_outcome fixed = run(&r);
    pc_settings_default(&r.settings);
    tu_outcome adaptive = run(&r);
    show("g 0.97 12-bit, fixed +-2-bin derivative", &fixed);
    show("g 0.97 12-bit, adaptive window", &adaptive);
    assert_true(adaptive.rms < 0.7 * fixed.rms);
}

static void test_exact_geometry(void **state)
{
    (void)state;
    tu_run r;
    tu_run_default(&r, "tests/scenes/hg09_ideal.scene");
    r.float_frames = 1;
    r.settings.exact_geometry = 0;
    tu_outcome small = run(&r);
    r.settings.exact_geometry = 1;
    tu_outcome exact = run(&r);
    show("g 0.9 ideal, small-angle Eq. 9", &small);
    show("g 0.9 ideal, exact geometry", &exact);
    assert_true(exact.rms < 0.1 * small.rms);
}

static void st_8(struct sim_scene *s) { s->st_per_mm = 0.008; }
static void test_slant_correction(void **state)
{
    (void)state;
    tu_run r;
    tu_run_default(&r, "tests/scenes/hg09_ideal.scene");
    r.float_frames = 1;
    r.edit = st_8;
    r.st_from_scene = 0;
    r.settings.st_per_mm = -1;
    tu_outcome without = run(&r);
    r.st_from_scene = 1;
    tu_outcome with = run(&r);
    show("g 0.9 ideal st 0.008, no slant correction", &without);
    show("g 0.9 ideal st 0.008, slant corrected", &with);
    assert_true(with.rms < 0.25 * without.rms);
}

static void test_bracket(void **state)
{
    (void)state;
    tu_run r;
    tu_run_default(&r, "tests/scenes/bench_milk_hg09.scene");
    r.n_exposures = 1;
    r.exposures_us[0] = 20000;
    tu_outcome mid_only = run(&r);
    r.exposures_us[0] = 80000;
    tu_outcome long_only = run(&r);
    r.n_exposures = 4;
    const uint32_t br[4] = {5, 1000, 20000, 80000};
    memcpy(r.exposures_us, br, sizeof br);
    tu_outcome bracket = run(&r);
    show("bench milk, 20000 us only", &mid_only);
    show("bench milk, 80000 us only", &long_only);
    show("bench milk, bracket 5/1000/20000/80000 us", &bracket);
    /* the short exposures cover the bright centre the long one saturates, and 5 us leaves the
     * spot unsaturated for absolute scattering; the error stays at the regulariser's 1 % target
     * (more light buys narrower derivative windows, i.e. resolution, rather than a lower error) */
    assert_true(bracket.coverage > long_only.coverage);
    assert_true(bracket.rms < 1.25 * mid_only.rms);
    assert_true(res.absolute_ok);
}

static void test_frame_averaging(void **state)
{
    (void)state;
    tu_run r;
    tu_run_default(&r, "tests/scenes/hg097_12bit.scene");
    r.frames = 1;
    tu_outcome one = run(&r);
    r.frames = 4;
    tu_outcome four = run(&r);
    show("g 0.97 12-bit, 1 frame", &one);
    show("g 0.97 12-bit, 4 frames averaged", &four);
    /* four frames halve the noise; the regulariser's bias (about 1 %) stays: expect a clear drop */
    assert_true(four.rms < 0.85 * one.rms);
}

static void test_reference_gives_extinction(void **state)
{
    (void)state;
    tu_run r;
    tu_run_default(&r, "tests/scenes/bench_milk_hg09.scene");
    r.reference_scene = "tests/scenes/bench_clear_water.scene";
    r.n_exposures = 4;
    const uint32_t br[4] = {5, 100, 1000, 20000};
    memcpy(r.exposures_us, br, sizeof br);
    tu_outcome o = run(&r);
    show("bench milk with clear-water reference", &o);
    print_message("  st %.5f +- %.5f /mm (truth 0.0045 beyond water), ss %.5f +- %.5f /mm (truth 0.004)\n",
                  res.st_per_mm, res.st_err_per_mm, res.ss_per_mm, res.ss_err_per_mm);
    assert_int_equal(o.rc, 0);
    assert_true(res.st_measured);
    /* st: within 3 sigma of the scene's (over seeds 1-8: mean 0.00453, spread 0.00012, stated
     * 0.00015, once the halo inside the spot's aperture is taken out of D); ss: within 3 % */
    assert_true(fabs(res.st_per_mm - 0.0045) < 3 * res.st_err_per_mm + 1e-5);
    assert_true(res.absolute_ok);
    assert_true(fabs(res.ss_per_mm / 0.004 - 1) < 0.03);
}

/* Hot pixels with dark-current noise (0.2 % of pixels, 2000 e- each: in the dark too, so dark
 * subtraction removes their mean, not their noise) and dead pixels (0.2 %, no response). */
static uint64_t defect_seed = 1;
static void defects(struct sim_scene *s)
{
    s->hot_fraction = 0.002;
    s->hot_pixel_e_per_s = 2e6;
    s->dead_fraction = 0.002;
    s->effects |= (1u << SIM_FX_HOT_PIXELS) | (1u << SIM_FX_DEAD_PIXELS);
    s->seed = defect_seed;
    s->sensor_seed = defect_seed + 100;
}

static void test_outlier_rejection(void **state)
{
    (void)state;
    /* one seed's RMS is noise-limited at large angles (single runs differ by 1-3 %): compare the
     * mean over three seeds of the same scene, with and without the 6 sigma test */
    double on = 0, off = 0;
    for (defect_seed = 1; defect_seed <= 3; defect_seed++) {
        tu_run r;
        tu_run_default(&r, "tests/scenes/hg097_12bit.scene");
        r.edit = defects;
        r.settings.outlier_sigma = 0;
        tu_outcome o0 = run(&r);
        assert_int_equal(res.pixels_outlier < 10, 1);
        r.settings.outlier_sigma = 6;
        tu_outcome o1 = run(&r);
        assert_true(res.pixels_outlier > 1000); /* most of the 6000 hot pixels stand out */
        show("hot and dead pixels, outlier test off", &o0);
        show("hot and dead pixels, outlier test 6 sigma", &o1);
        off += o0.rms / 3;
        on += o1.rms / 3;
    }
    print_message("  mean RMS over 3 seeds: off %.3f %%, on %.3f %%\n", 100 * off, 100 * on);
    assert_true(on < 0.8 * off);
}

/* Glare: 3 % of the direct power through the diffuser's long tail, in the milk frame and in the
 * clear-water reference alike. Subtracting T x reference removes it (docs/PHYSICS.md "A reference frame
 * of clear water"): the bias near the beam goes, and accurate bins reach closer to it. */
static void test_reference_subtraction(void **state)
{
    (void)state;
    tu_outcome o[2];
    double g[2];
    for (int on = 0; on < 2; on++) {
        tu_run r;
        tu_run_default(&r, "tests/scenes/bench_glare_milk_hg09.scene");
        r.reference_scene = "tests/scenes/bench_glare_clear_water.scene";
        r.reference_subtraction = on;
        r.n_exposures = 2;
        r.exposures_us[0] = 5;
        r.exposures_us[1] = 20000;
        o[on] = run(&r);
        g[on] = res.fit.g;
        assert_int_equal(o[on].rc, 0);
        assert_true(res.st_measured);
        show(on ? "glare, reference subtracted" : "glare, no subtraction", &o[on]);
        print_message("    g %.4f (truth 0.9), within 3 %% of the truth from %.2f deg\n", g[on],
                      o[on].theta_accurate_deg);
    }
    /* measured here: RMS 3.5 % -> 0.6 %, g 0.9046 -> 0.8998, accurate from 6.6 -> 1.6 deg */
    assert_true(o[1].rms < 0.4 * o[0].rms);
    assert_true(fabs(g[1] - 0.9) < 0.5 * fabs(g[0] - 0.9));
    assert_true(o[1].theta_accurate_deg + 2.0 < o[0].theta_accurate_deg);
}

/* Multiple scattering (Monte Carlo in the simulator, an independent code from the pipeline's
 * second-order convolution): at ss Z = 0.2 the correction removes most of the broadening; at
 * ss Z = 0.5 the measurement is flagged too thick and left uncorrected. */
static void test_ms_correction(void **state)
{
    (void)state;
    tu_outcome o[2];
    double g[2];
    uint32_t flags[2];
    for (int on = 0; on < 2; on++) {
        tu_run r;
        tu_run_default(&r, "tests/scenes/bench_ms_milk_hg09.scene");
        r.ms_correction = on;
        r.n_exposures = 2;
        r.exposures_us[0] = 5;
        r.exposures_us[1] = 20000;
        o[on] = run(&r);
        g[on] = res.fit.g;
        flags[on] = res.global_flags;
        assert_int_equal(o[on].rc, 0);
        show(on ? "ss Z 0.2 with MS, corrected" : "ss Z 0.2 with MS, uncorrected", &o[on]);
        print_message("    g %.4f (truth 0.9), ss %.5f /mm (truth 0.004), tau %.3f\n", g[on], res.ss_per_mm,
                      res.tau_s);
    }
    /* measured here: RMS 6.1 % -> 1.4 %, g 0.8916 -> 0.9017 */
    assert_false(flags[0] & PC_GFLAG_MS_CORRECTED);
    assert_true(flags[1] & PC_GFLAG_MS_CORRECTED);
    assert_true(o[1].rms < 0.4 * o[0].rms);
    assert_true(fabs(g[1] - 0.9) < 0.5 * fabs(g[0] - 0.9));

    tu_run r;
    tu_run_default(&r, "tests/scenes/bench_ms_milk_hg09_thick.scene");
    r.ms_correction = 1;
    r.n_exposures = 2;
    r.exposures_us[0] = 5;
    r.exposures_us[1] = 20000;
    tu_outcome t = run(&r);
    show("ss Z 0.5 with MS", &t);
    assert_int_equal(t.rc, 0);
    assert_true(res.global_flags & PC_GFLAG_MS_THICK);
    assert_false(res.global_flags & PC_GFLAG_MS_CORRECTED);
    assert_true(res.tau_s > PC_TAU_THICK);
}

/* ms_thick is decided on the thickness the correction leaves: at ss Z = 0.30 multiple scattering
 * makes the measured ss Z about 0.35 (the limit), so deciding on it would refuse a medium the
 * correction handles. Here it is corrected, tau_s is the corrected ss Z, near 0.30. */
static void thick_030(struct sim_scene *s)
{
    s->ss_per_mm = 0.006;
    s->st_per_mm = 0.0067;
}

static void test_ms_thick_decided_after_the_correction(void **state)
{
    (void)state;
    tu_run r;
    tu_run_default(&r, "tests/scenes/bench_ms_milk_hg09.scene");
    r.edit = thick_030;
    r.n_exposures = 2;
    r.exposures_us[0] = 5;
    r.exposures_us[1] = 20000;
    r.ms_correction = 0;
    tu_outcome u = run(&r);
    double tau_uncorrected = res.tau_s;
    r.ms_correction = 1;
    tu_outcome t = run(&r);
    show("ss Z 0.30 with MS, uncorrected", &u);
    show("ss Z 0.30 with MS, corrected", &t);
    print_message("    tau_s uncorrected %.3f, corrected %.3f (truth 0.300); g %.4f\n", tau_uncorrected,
                  res.tau_s, res.fit.g);
    assert_int_equal(t.rc, 0);
    assert_true(tau_uncorrected > 0.32);
    assert_true(res.global_flags & PC_GFLAG_MS_CORRECTED);
    assert_false(res.global_flags & PC_GFLAG_MS_THICK);
    assert_true(fabs(res.tau_s - 0.30) < 0.02);
    assert_true(t.rms < u.rms);
}

static void blinding(struct sim_scene *s) { s->beam_power_e_per_us *= 1e7; }

/* Hard cases through the whole measurement (bracket, reference): finite or flagged. */
static void test_measurement_hard_cases(void **state)
{
    (void)state;
    tu_run r;
    tu_run_default(&r, "tests/scenes/dark_only.scene");
    r.ms_correction = 1; /* every knob on: none may turn a hard case into a NaN */
    tu_outcome o = run(&r);
    assert_int_not_equal(o.rc, 0);
    tu_run_default(&r, "tests/scenes/bench_clear_water.scene"); /* zero halo */
    r.ms_correction = 1; /* every knob on: none may turn a hard case into a NaN */
    r.n_exposures = 2;
    r.exposures_us[0] = 5;
    r.exposures_us[1] = 20000;
    o = run(&r);
    assert_int_equal(o.rc, -ENODATA); /* no valid bin, reported as such */
    assert_int_equal(res.n_valid, 0);
    assert_true(res.global_flags & PC_GFLAG_NO_HALO);
    tu_run_default(&r, "tests/scenes/bench_milk_hg09.scene"); /* saturation everywhere */
    r.ms_correction = 1; /* every knob on: none may turn a hard case into a NaN */
    r.edit = blinding;
    r.n_exposures = 2;
    r.exposures_us[0] = 1000;
    r.exposures_us[1] = 20000;
    o = run(&r);
    assert_int_not_equal(o.rc, 0);
    assert_int_equal(res.n_valid, 0);
    /* saturation everywhere with a clear-water reference: subtraction and extinction on */
    r.reference_scene = "tests/scenes/bench_clear_water.scene";
    o = run(&r);
    assert_int_not_equal(o.rc, 0);
    assert_int_equal(res.n_valid, 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bins),
        cmocka_unit_test(test_center_refinement),
        cmocka_unit_test(test_regulariser),
        cmocka_unit_test(test_exact_geometry),
        cmocka_unit_test(test_slant_correction),
        cmocka_unit_test(test_bracket),
        cmocka_unit_test(test_frame_averaging),
        cmocka_unit_test(test_reference_gives_extinction),
        cmocka_unit_test(test_outlier_rejection),
        cmocka_unit_test(test_reference_subtraction),
        cmocka_unit_test(test_ms_correction),
        cmocka_unit_test(test_ms_thick_decided_after_the_correction),
        cmocka_unit_test(test_measurement_hard_cases),
    };
    return cmocka_run_group_tests_name("knobs", tests, NULL, NULL);
}
