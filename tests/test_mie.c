/* Issue 10, a regulariser that keeps what the data resolve: a monodisperse Mie suspension
 * (tests/scenes/mie_ps5um_12bit.scene: polystyrene spheres of 5 um in water at 532 nm, lobes
 * 5 degrees apart, phase function from the independent Mie code tests/golden/gen_mie.py)
 * through the shipped measurement, over many seeds. The lobes must come back where they are and
 * as deep as they are, and the stated errors must hold: >= 90 % of the valid bins within 2 sigma
 * of the truth. The old noise-only window (deriv_bias_sigma 0) flattened them: with it the
 * minima read 20 to 30 % high at an error of 1 %. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "pc.h"
#include "pc_limits.h"
#include "sim/sim.h"
#include "testutil.h"

#define SEEDS 20
#define LO_DEG 7.5   /* the lobes: the diffraction peak inside saturates, the frame ends at 37 */
#define HI_DEG 37.0
static pc_result res;
static uint64_t seed_now;
static void set_seed(struct sim_scene *sc) { sc->seed = seed_now; }

/* The golden table (theta_deg,p), read once; p between rows linear in log p, as the simulator's. */
#define TABLE_ROWS 1801
static double table_t[TABLE_ROWS], table_p[TABLE_ROWS];
static int table_n;
static double truth_p(double theta_deg)
{
    int i = (int)(theta_deg / 0.1);
    if (i < 0) i = 0;
    if (i > table_n - 2) i = table_n - 2;
    double f = (theta_deg - table_t[i]) / (table_t[i + 1] - table_t[i]);
    return exp((1 - f) * log(table_p[i]) + f * log(table_p[i + 1]));
}

/* Extrema of the truth inside the range (gen_mie.py's table: minima 8.4 ... 34.5, maxima 11.3
 * ... 36.7), found on the table itself. */
typedef struct { double theta_deg; int is_max; } extremum;
static int truth_extrema(extremum *e, int cap)
{
    int n = 0;
    for (int i = 1; i < table_n - 1 && n < cap; i++) {
        double t = table_t[i];
        if (t < LO_DEG + 0.5 || t > HI_DEG - 0.5) continue;
        int mx = table_p[i] > table_p[i - 1] && table_p[i] > table_p[i + 1];
        int mn = table_p[i] < table_p[i - 1] && table_p[i] < table_p[i + 1];
        if (mx || mn) e[n++] = (extremum){t, mx};
    }
    return n;
}


typedef struct {
    double within2, rms, pull_sd;
    long bins, in_range, unresolved;
    double pos_err_max, depth_ratio_min, depth_ratio_max;
    int extrema_found, extrema_total;
} mie_stats;

/* Over SEEDS seeds: pulls with p's scale fitted to the truth (p's own normalisation comes from an
 * HG fit, which says nothing about a Mie medium's shape), the lobes' positions (the measured
 * maximum or minimum within a quarter period of the true one) and their depth (the ratio of
 * neighbouring maximum and minimum, measured over true). */
static double truth_hg09(double theta_deg) { return pc_hg(0.9, cos(theta_deg * M_PI / 180.0)); }
static const char *scene_now = "tests/scenes/mie_ps5um_12bit.scene";
static double (*truth_now)(double) = truth_p;
static void run_mie(const pc_settings *s, mie_stats *st)
{
    memset(st, 0, sizeof *st);
    st->depth_ratio_min = 1e9;
    extremum ex[32];
    int n_ex = truth_extrema(ex, 32);
    long within = 0;
    double z1 = 0, z2 = 0, rms2 = 0;
    long nr = 0;
    for (int seed = 0; seed < SEEDS; seed++) {
        tu_run r;
        tu_run_default(&r, scene_now);
        r.settings = *s;
        r.lo_deg = LO_DEG;
        r.hi_deg = HI_DEG;
        seed_now = 501 + (uint64_t)seed;
        r.edit = set_seed;
        tu_outcome o;
        assert_int_equal(tu_run_scene(&r, &res, &o), 0);
        for (uint32_t k = 0; k < res.bins; k++) {
            double th = res.theta_deg[k];
            if (th < LO_DEG || th > HI_DEG) continue;
            st->in_range++;
            st->unresolved += (res.flags[k] & PC_FLAG_UNRESOLVED) != 0;
        }
        /* the common scale: weighted mean of log(p / truth) */
        double sw = 0, swl = 0;
        for (uint32_t k = 0; k < res.bins; k++) {
            double th = res.theta_deg[k];
            if (!res.valid[k] || th < LO_DEG || th > HI_DEG) continue;
            double rel = res.p_err[k] / res.p[k], w = 1.0 / (rel * rel);
            sw += w;
            swl += w * log(res.p[k] / truth_now(th));
        }
        assert_true(sw > 0);
        double scale = exp(swl / sw);
        double ml = 0;
        long nl = 0;
        for (uint32_t k = 0; k < res.bins; k++) {
            double th = res.theta_deg[k];
            if (!res.valid[k] || th < LO_DEG || th > HI_DEG) continue;
            double z = (res.p[k] / scale - truth_now(th)) / (res.p_err[k] / scale);
            within += fabs(z) < 2.0;
            z1 += z;
            z2 += z * z;
            st->bins++;
            ml += log(res.p[k] / truth_now(th));
            nl++;
        }
        ml /= (double)nl;
        for (uint32_t k = 0; k < res.bins; k++) {
            double th = res.theta_deg[k];
            if (!res.valid[k] || th < LO_DEG || th > HI_DEG) continue;
            double d = log(res.p[k] / truth_now(th)) - ml;
            rms2 += d * d;
            nr++;
        }
        /* each extremum: the measured extreme among valid bins within 1.2 degrees (a quarter
         * of the 5-degree period) of the true one */
        double val[32];
        int found[32];
        for (int e = 0; e < n_ex; e++) {
            found[e] = 0;
            double best = ex[e].is_max ? -1 : 1e300, at = 0;
            for (uint32_t k = 0; k < res.bins; k++) {
                double th = res.theta_deg[k];
                if (!res.valid[k] || fabs(th - ex[e].theta_deg) > 1.2) continue;
                if (ex[e].is_max ? res.p[k] > best : res.p[k] < best) { best = res.p[k]; at = th; }
                found[e] = 1;
            }
            st->extrema_total++;
            if (!found[e]) continue;
            st->extrema_found++;
            val[e] = best / scale;
            double perr = fabs(at - ex[e].theta_deg);
            if (perr > st->pos_err_max) st->pos_err_max = perr;
        }
        for (int e = 0; e + 1 < n_ex; e++) {
            if (!found[e] || !found[e + 1]) continue;
            double meas = ex[e].is_max ? val[e] / val[e + 1] : val[e + 1] / val[e];
            double tr = ex[e].is_max ? truth_now(ex[e].theta_deg) / truth_now(ex[e + 1].theta_deg)
                                     : truth_now(ex[e + 1].theta_deg) / truth_now(ex[e].theta_deg);
            double q = meas / tr;
            if (q < st->depth_ratio_min) st->depth_ratio_min = q;
            if (q > st->depth_ratio_max) st->depth_ratio_max = q;
        }
    }
    st->within2 = (double)within / (double)st->bins;
    double m = z1 / (double)st->bins;
    st->pull_sd = sqrt(z2 / (double)st->bins - m * m);
    st->rms = sqrt(rms2 / (double)nr);
}

static void show(const char *what, const pc_settings *s, const mie_stats *st)
{
    print_message("  %s (deriv_bias_sigma %g), %d seeds, %.1f-%.1f deg: %ld valid bins of %ld (%ld unresolved), "
                  "%.1f %% within 2 sigma, pull std %.2f, RMS of log p %.2f %%; extrema found %d of %d, "
                  "position error at most %.2f deg, lobe depth measured / true %.2f to %.2f\n",
                  what, s->deriv_bias_sigma, SEEDS, LO_DEG, HI_DEG, st->bins, st->in_range, st->unresolved,
                  100 * st->within2,
                  st->pull_sd, 100 * st->rms, st->extrema_found, st->extrema_total, st->pos_err_max,
                  st->depth_ratio_min, st->depth_ratio_max);
}

static int setup(void **state)
{
    (void)state;
    double *cols[2] = {table_t, table_p};
    table_n = tu_read_csv(tu_path("tests/golden/mie_ps5um.csv"), 2, cols, TABLE_ROWS);
    return table_n == TABLE_ROWS ? 0 : -1;
}

/* The new rule on the Mie scene. 20 seeds (4200 bins): measured 91.1 % within 2 sigma (pull
 * std 1.26), every extremum within 0.46 degrees of the truth (bins are 0.13 to 0.17 degrees
 * wide), lobe depths 0.78 to 1.12 of the true ones, RMS of log p 4.4 %, every bin valid. Bounds:
 * the 90 %; positions within 0.6 degrees (an eighth of the 5-degree period); depths
 * within 0.7 to 1.3; at most 10 % of the bins flagged unresolved, 80 % valid. */
static void test_mie_lobes_recovered(void **state)
{
    (void)state;
    pc_settings s;
    pc_settings_default(&s);
    s.deriv_bias_sigma = PC_DERIV_BIAS_SIGMA_ON;
    mie_stats st;
    run_mie(&s, &st);
    show("bias-variance window", &s, &st);
    assert_true(st.extrema_total >= 10 * SEEDS);
    assert_int_equal(st.extrema_found, st.extrema_total);
    assert_true(st.within2 >= 0.90);
    assert_true(st.pos_err_max <= 0.6);
    assert_true(st.depth_ratio_min >= 0.7 && st.depth_ratio_max <= 1.3);
    assert_true(st.unresolved <= st.in_range / 10);
    assert_true(st.bins >= st.in_range * 8 / 10);
}

/* The same seeds with the old noise-only window (deriv_bias_sigma 0): measured 8.6 % within
 * 2 sigma (pull std 16), minima filled in (depths 0.50 to 0.93 of the truth), RMS 15 %. The
 * test above would fail on it; this one says so, so that the Mie scene keeps telling them apart. */
static void test_mie_old_window_fails(void **state)
{
    (void)state;
    pc_settings s;
    pc_settings_default(&s);
    s.deriv_bias_sigma = 0;
    mie_stats st;
    run_mie(&s, &st);
    show("noise-only window", &s, &st);
    assert_true(st.within2 < 0.5);
    assert_true(st.depth_ratio_min < 0.7);
}

/* A smooth medium is still smoothed: bench_milk_hg09 (HG 0.9, one exposure), the same 20 seeds
 * with both rules. Measured: RMS 1.31 % (new) against 1.18 % (old), 97.5 % and 94.9 % within
 * 2 sigma, pull std 0.88 and 1.00, 4194 and 4220 valid bins. Bounds: the RMS within 1.25 times
 * the old one's, >= 90 % within 2 sigma, and at most 2 % of the bins lost. */
static void test_hg_still_smoothed(void **state)
{
    (void)state;
    pc_settings s;
    pc_settings_default(&s);
    s.deriv_bias_sigma = PC_DERIV_BIAS_SIGMA_ON;
    scene_now = "tests/scenes/bench_milk_hg09.scene";
    truth_now = truth_hg09;
    mie_stats now, old;
    run_mie(&s, &now);
    show("HG 0.9, bias-variance window", &s, &now);
    s.deriv_bias_sigma = 0;
    run_mie(&s, &old);
    show("HG 0.9, noise-only window", &s, &old);
    scene_now = "tests/scenes/mie_ps5um_12bit.scene";
    truth_now = truth_p;
    assert_true(now.rms < 1.25 * old.rms);
    assert_true(now.within2 >= 0.90);
    assert_true(now.bins >= old.bins * 98 / 100);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_mie_lobes_recovered),
        cmocka_unit_test(test_mie_old_window_fails),
        cmocka_unit_test(test_hg_still_smoothed),
    };
    return cmocka_run_group_tests(tests, setup, NULL);
}
