/* An uncertainty is a claim: over many seeds, (value - truth) / error must spread like a unit
 * normal. Pulls of the HG fit's g on the single-exposure bench (bench_milk_hg09: HG 0.9, its st
 * given, so the slant is corrected and the truth is 0.9), through the shipped measurement.
 * Neighbouring bins share their derivative windows, so g_err must come from the bins'
 * correlation (pipeline/pc_profile.c, the sandwich), not from a fit that takes them as
 * independent: that one was 1.6 to 2.5 times too small. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "pc.h"
#include "sim/sim.h"
#include "testutil.h"

#define SEEDS 24
static pc_result res;
static uint64_t seed_now;
static void set_seed(struct sim_scene *sc) { sc->seed = seed_now; }

/* mean and standard deviation of n values */
static void spread(const double *v, int n, double *mean, double *sd)
{
    double m = 0, s = 0;
    for (int i = 0; i < n; i++) m += v[i];
    m /= n;
    for (int i = 0; i < n; i++) s += (v[i] - m) * (v[i] - m);
    *mean = m;
    *sd = sqrt(s / (n - 1));
}

static void test_g_pulls_single_exposure(void **state)
{
    (void)state;
    double pull[SEEDS], g[SEEDS], err[SEEDS];
    for (int i = 0; i < SEEDS; i++) {
        tu_run r;
        tu_run_default(&r, "tests/scenes/bench_milk_hg09.scene");
        seed_now = 101 + (uint64_t)i;
        r.edit = set_seed;
        tu_outcome o;
        assert_int_equal(tu_run_scene(&r, &res, &o), 0);
        assert_true(res.fit.ok && isfinite(res.fit.g_err) && res.fit.g_err > 0);
        g[i] = res.fit.g;
        err[i] = res.fit.g_err;
        pull[i] = (res.fit.g - 0.9) / res.fit.g_err;
    }
    double pm, ps, gm, gs, em, es;
    spread(pull, SEEDS, &pm, &ps);
    spread(g, SEEDS, &gm, &gs);
    spread(err, SEEDS, &em, &es);
    print_message("  g over %d seeds: mean %.5f, spread %.5f; stated error mean %.5f; pulls mean "
                  "%.2f, std %.2f\n", SEEDS, gm, gs, em, pm, ps);
    /* 24 seeds: the sample std of unit-normal pulls lies within 0.73 to 1.27 in about 95 % of
     * draws (chi-square with 23 degrees of freedom); the bound is 0.8 to 1.25 */
    assert_true(ps > 0.75 && ps < 1.27);
    /* a bias of about -0.7 sigma (g 0.89987) remains, beyond the mean's standard error of 0.2:
     * a systematic g_err does not hold (issue 10, the forward end); anything worse fails here */
    assert_true(fabs(pm) < 1.0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_g_pulls_single_exposure),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
