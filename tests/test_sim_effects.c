/* The simulated bench's effects (issue 3): each checked against an independent computation
 * (closed form, numpy/scipy golden values, brute-force quadrature or statistics), and each
 * shown not to run in a scene that does not list it (sim_bench_stage_runs). The classic seven
 * stages are in tests/test_sim.c. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "hal.h"
#include "sim/sim.h"
#include "sim/sim_internal.h"
#include "testutil.h"

#define FX(x) (1u << SIM_FX_##x)
#define SW 256 /* the small sensor most tests use */
#define SH 192
#define SMALL_PX (SW * SH)

/* ---- helpers ---- */
static __attribute__((unused)) void check_rel(const char *what, double got, double want, double tol)
{
    double err = fabs(got - want) / fabs(want);
    if (!(err <= tol))
        print_message("%s: got %.12g, want %.12g, relative error %.3g > %.3g\n", what, got, want, err, tol);
    assert_true(err <= tol);
}

static void check_abs(const char *what, double got, double want, double tol)
{
    if (!(fabs(got - want) <= tol))
        print_message("%s: got %.12g, want %.12g, off by %.3g > %.3g\n", what, got, want, fabs(got - want), tol);
    assert_true(fabs(got - want) <= tol);
}

static struct sim_bench *make_bench(const struct sim_scene *s)
{
    struct sim_bench *b = NULL;
    char err[256];
    int rc = sim_bench_create(s, &b, err, sizeof err);
    if (rc != 0)
        print_message("sim_bench_create: %s\n", err);
    assert_int_equal(rc, 0);
    assert_non_null(b);
    return b;
}

static __attribute__((unused)) void load_scene(const char *rel, struct sim_scene *s)
{
    char err[512];
    int rc = sim_scene_load(tu_path(rel), s, err, sizeof err);
    if (rc)
        print_message("%s\n", err);
    assert_int_equal(rc, 0);
}

/* The small sensor, 1 e-/us of beam, exposure 1 us: expected_e is e-/us. */
static void unit_scene(struct sim_scene *s, uint32_t effects)
{
    sim_scene_default(s);
    s->width_px = SW;
    s->height_px = SH;
    s->beam_x_px = 128.4;
    s->beam_y_px = 95.3;
    s->ss_per_mm = 0.004;
    s->st_per_mm = 0.0045;
    s->beam_power_e_per_us = 1.0;
    s->exposure_us = 1;
    s->effects = effects;
}

struct rig {
    struct sim_bench *b;
    struct hal_camera cam;
    struct hal_light light;
};

static void rig_open(struct rig *g, const struct sim_scene *s, hal_pixfmt fmt)
{
    g->b = make_bench(s);
    assert_int_equal(sim_camera_init(&g->cam, g->b), 0);
    assert_int_equal(sim_light_init(&g->light, g->b), 0);
    assert_int_equal(hal_camera_configure(&g->cam, s->width_px, s->height_px, fmt), 0);
}

static double *expected(struct sim_bench *b, int light_on)
{
    const struct sim_scene *s = sim_bench_scene(b);
    size_t n = (size_t)s->width_px * s->height_px;
    double *e = malloc(n * sizeof *e);
    assert_non_null(e);
    assert_int_equal(sim_bench_expected_e(b, light_on, e, n), 0);
    return e;
}

static char tmp_dir[64];

static __attribute__((unused)) const char *tmp_write(const char *name, const char *text)
{
    const char *path = tu_write_file(tmp_dir, name, text, strlen(text));
    assert_non_null(path);
    return path;
}

static int setup_tmp(void **state)
{
    (void)state;
    return tu_mkdtemp(tmp_dir, sizeof tmp_dir, "/tmp/test_sim_fx_XXXXXX");
}

static int teardown_tmp(void **state)
{
    (void)state;
    return tu_rm_rf(tmp_dir);
}

/* Gauss-Legendre on [a, b] with 8 nodes (its own table: not the simulator's rules). */
static double gl8(double (*f)(void *, double), void *ctx, double a, double b)
{
    static const double x8[8] = {-0.9602898564975363, -0.7966664774136267, -0.5255324099163290, -0.1834346424956498,
                                 0.1834346424956498,  0.5255324099163290,  0.7966664774136267,  0.9602898564975363};
    static const double w8[8] = {0.1012285362903763, 0.2223810344533745, 0.3137066458778873, 0.3626837833783620,
                                 0.3626837833783620, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763};
    double s = 0.0;
    for (int i = 0; i < 8; i++)
        s += w8[i] * f(ctx, 0.5 * (a + b) + 0.5 * (b - a) * x8[i]);
    return 0.5 * (b - a) * s;
}

static double phi_of(void *ctx, double r) { return sim_bench_phi_e_per_mm_us(ctx, r); }

/* ---- multiple scattering ---- */

/* The Monte Carlo with only first-order events tallied, against the exact single-scattering
 * Phi (itself checked against tests/golden/sim_phi.csv and sim_glass.csv) integrated over each
 * tally bin. The bins are independent samples of the photons' spread, so the z-scores
 * (tally - exact) / err must look standard normal: chi-square per bin within 5 sd of 1, no
 * |z| above 5. The total over all radii is E1 (docs/PHYSICS.md "Limits to report"; tests/golden/sim_ms.csv). */
static void first_order_case(const char *name, uint32_t extra_fx, double tilt_deg, uint64_t photons)
{
    struct sim_scene s;
    unit_scene(&s, FX(SINGLE_SCATTERING) | FX(MULTIPLE_SCATTERING) | extra_fx);
    s.ms_min_order = 1;
    s.ms_max_order = 1;
    s.ms_photons = photons;
    s.beam_tilt_deg = tilt_deg;
    s.beam_tilt_azimuth_deg = 30.0;
    struct sim_bench *b = make_bench(&s);
    struct sim_ms_stats st;
    assert_int_equal(sim_bench_ms_stats(b, 0, &st), 0);
    assert_true(st.photons == photons && st.bin_mm == s.ms_bin_mm);
    double chi2 = 0.0, zmax = 0.0;
    uint32_t n = 0;
    /* the bins inside the farthest pixel corner: the renderer's grid ends just beyond it */
    double fx = fmax(s.beam_x_px, SW - s.beam_x_px), fy = fmax(s.beam_y_px, SH - s.beam_y_px);
    double r_corner = hypot(fx, fy) * s.pixel_mm;
    for (uint32_t k = 0; k < st.n_bins && (k + 1) * st.bin_mm <= r_corner; k++) {
        double lo = k * st.bin_mm, exact = 0.0;
        for (int q = 0; q < 4; q++) /* Phi is smooth across a bin: 4 panels of 8 nodes */
            exact += gl8(phi_of, b, lo + q * 0.25 * st.bin_mm, lo + (q + 1) * 0.25 * st.bin_mm);
        double err = st.bin_err_e_per_us[k];
        assert_true(err > 0.0 && err < 0.1 * exact); /* every bin well sampled */
        double z = (st.bin_e_per_us[k] - exact) / err;
        chi2 += z * z;
        zmax = fmax(zmax, fabs(z));
        n++;
    }
    print_message("%s: first-order tally of %llu photons vs exact Phi over %u bins: chi2/bin %.3f, max |z| %.2f\n",
                  name, (unsigned long long)photons, n, chi2 / n, zmax);
    assert_true(fabs(chi2 / n - 1.0) < 5.0 * sqrt(2.0 / n));
    assert_true(zmax < 5.0);
    /* nothing but first order was tallied */
    for (int k = 2; k < SIM_MS_ORDERS; k++)
        assert_true(st.order_e_per_us[k] == 0.0);
    sim_bench_destroy(b);
}

static void test_ms_first_order_matches_exact(void **state)
{
    (void)state;
    first_order_case("straight beam", 0, 0.0, 400000);
    /* the glass bottom: the Monte Carlo refracts each photon, the exact halo integrates Snell's
     * landing point; tilted beam: the tally is the azimuthal mean, Phi's harmonic 0 */
    first_order_case("glass bottom", FX(GLASS_BOTTOM), 0.0, 400000);
    first_order_case("tilted beam", FX(BEAM_TILT), 8.0, 400000);
}

/* The first-order tally rendered into pixels against the exact render: rings of pixels about
 * the beam from 10 to 120 px hold the same light within the tally's error (4 sd of the ring's
 * sum, the bins' errors added in quadrature; one photon lands in one bin only, so they are
 * independent) plus 2e-3 for the linear interpolation of the tally between bin centres
 * (Phi'' bin^2 / 8 relative, (0.25 / 5)^2 / 8 = 3e-4 for HG 0.9 at 50 mm, 6x margin). */
static void test_ms_first_order_render(void **state)
{
    (void)state;
    struct sim_scene s;
    unit_scene(&s, FX(MULTIPLE_SCATTERING));
    s.ms_min_order = 1;
    s.ms_max_order = 1;
    s.ms_photons = 400000;
    struct sim_bench *bm = make_bench(&s);
    unit_scene(&s, FX(SINGLE_SCATTERING));
    struct sim_bench *bs = make_bench(&s);
    double *em = expected(bm, 1), *es = expected(bs, 1);
    struct sim_ms_stats st;
    assert_int_equal(sim_bench_ms_stats(bm, 0, &st), 0);
    for (int ring = 0; ring < 11; ring++) {
        double r0 = 10.0 + 10.0 * ring, r1 = r0 + 10.0, sm = 0.0, ss = 0.0;
        for (int j = 0; j < SH; j++)
            for (int i = 0; i < SW; i++) {
                double r = hypot(i + 0.5 - s.beam_x_px, j + 0.5 - s.beam_y_px);
                if (r >= r0 && r < r1) {
                    sm += em[j * SW + i];
                    ss += es[j * SW + i];
                }
            }
        if (ss == 0.0)
            continue;
        /* the bins the ring draws on, with a bin's margin for the interpolation */
        double var = 0.0;
        for (uint32_t k = 0; k < st.n_bins; k++) {
            double c = (k + 0.5) * st.bin_mm / s.pixel_mm;
            if (c > r0 - 10.0 && c < r1 + 10.0)
                var += st.bin_err_e_per_us[k] * st.bin_err_e_per_us[k];
        }
        double tol = 4.0 * sqrt(var) + 2e-3 * ss;
        char what[64];
        snprintf(what, sizeof what, "ring %.0f-%.0f px", r0, r1);
        check_abs(what, sm, ss, tol);
    }
    free(em);
    free(es);
    sim_bench_destroy(bm);
    sim_bench_destroy(bs);
}

#define MS_CASES 6
struct ms_golden {
    double kind[MS_CASES], g1[MS_CASES], g2[MS_CASES], w[MS_CASES], ss[MS_CASES], st[MS_CASES], z[MS_CASES];
    double e1[MS_CASES], e2[MS_CASES];
    int n;
};

static void read_ms_golden(struct ms_golden *gd)
{
    double id[MS_CASES], *cols[10] = {id, gd->kind, gd->g1, gd->g2, gd->w, gd->ss, gd->st, gd->z, gd->e1, gd->e2};
    gd->n = tu_read_csv(tu_path("tests/golden/sim_ms.csv"), 10, cols, MS_CASES);
    assert_int_equal(gd->n, MS_CASES);
}

static void ms_stats_for(const struct ms_golden *gd, int c, uint64_t photons, struct sim_ms_stats *st,
                         struct sim_bench **out)
{
    struct sim_scene s;
    unit_scene(&s, FX(MULTIPLE_SCATTERING));
    s.phase.kind = gd->kind[c] == 0 ? PC_PHASE_HG : PC_PHASE_TTHG;
    s.phase.g = gd->g1[c];
    s.phase.g2 = gd->g2[c];
    s.phase.w = gd->w[c];
    s.ss_per_mm = gd->ss[c];
    s.st_per_mm = gd->st[c];
    s.depth_mm = gd->z[c];
    s.ms_photons = photons;
    s.ms_min_order = 2;
    s.seed = 1000 + (uint64_t)c;
    *out = make_bench(&s);
    assert_int_equal(sim_bench_ms_stats(*out, 0, st), 0);
}

/* The energy reaching the screen after exactly one and exactly two events (any radius)
 * against the deterministic quadrature of tests/golden/gen_sim_ms.py (good to 2e-7): within
 * 4.5 standard errors of the tally (the golden error is 1e3 times smaller). Six cases: ss Z
 * from 0.05 to 0.3, HG 0.6 and a two-term HG with a back-scattering lobe (upward first
 * flights that turn down again). */
static void test_ms_orders_match_quadrature(void **state)
{
    (void)state;
    struct ms_golden gd;
    read_ms_golden(&gd);
    for (int c = 0; c < gd.n; c++) {
        struct sim_ms_stats st;
        struct sim_bench *b;
        ms_stats_for(&gd, c, 300000, &st, &b);
        double z1 = (st.order_e_per_us[1] - gd.e1[c]) / st.order_err_e_per_us[1];
        double z2 = (st.order_e_per_us[2] - gd.e2[c]) / st.order_err_e_per_us[2];
        print_message("case %d (ss Z %.2f): E1 %.6g +- %.1e (quadrature %.6g, z %.2f), E2 %.6g +- %.1e "
                      "(quadrature %.6g, z %.2f)\n",
                      c, gd.ss[c] * gd.z[c], st.order_e_per_us[1], st.order_err_e_per_us[1], gd.e1[c], z1,
                      st.order_e_per_us[2], st.order_err_e_per_us[2], gd.e2[c], z2);
        assert_true(fabs(z1) < 4.5 && fabs(z2) < 4.5);
        assert_true(st.order_err_e_per_us[2] < 0.01 * gd.e2[c]); /* a meaningful check: 1 % or better */
        sim_bench_destroy(b);
    }
}

/* Transport theory for a thin slab: the light scattered more than once, as a share of the
 * singly scattered light, is E2 / E1 to second order in ss Z (the quadrature), plus higher
 * orders: in the small-angle (Poisson) picture E_{n+1} / E_n = ss Z / (n + 1), so E3 / E1 =
 * (2/3) (E2 / E1)^2; grazing flights, long in a wide slab, make it larger (E2 has a
 * (ss Z)^2 log(ss Z) part), so 3x that estimate is allowed. The Monte Carlo share f must lie
 * within [E2/E1, E2/E1 + 2 (E2/E1)^2] (plus 4.5 standard errors), must grow with ss Z
 * nearly in proportion (f / (ss Z) within 15 % between ss Z = 0.05 and 0.3 for HG 0.9), and its
 * third-order part E3 must be positive. */
static void test_ms_fraction_grows_with_thickness(void **state)
{
    (void)state;
    struct ms_golden gd;
    read_ms_golden(&gd);
    double per_tau[4];
    for (int c = 0; c < 4; c++) {
        struct sim_ms_stats st;
        struct sim_bench *b;
        ms_stats_for(&gd, c, 300000, &st, &b);
        double multi = 0.0;
        for (int k = 2; k < SIM_MS_ORDERS; k++)
            multi += st.order_e_per_us[k];
        /* the orders of one photon are correlated: the sum of their sds bounds the sum's sd */
        double sd_sum = 0.0;
        for (int k = 2; k < SIM_MS_ORDERS; k++)
            sd_sum += st.order_err_e_per_us[k];
        double f = multi / st.order_e_per_us[1];
        double f_sd = sd_sum / st.order_e_per_us[1] + f * st.order_err_e_per_us[1] / st.order_e_per_us[1];
        double f2 = gd.e2[c] / gd.e1[c];
        double tau = gd.ss[c] * gd.z[c];
        print_message("ss Z %.2f: multiply/singly scattered %.5f +- %.5f, second order %.5f, third order %.2e "
                      "(small-angle estimate %.2e)\n",
                      tau, f, f_sd, f2, st.order_e_per_us[3] / st.order_e_per_us[1], (2.0 / 3.0) * f2 * f2);
        assert_true(f > f2 - 4.5 * f_sd);
        assert_true(f < f2 + 2.0 * f2 * f2 + 4.5 * f_sd);
        assert_true(st.order_e_per_us[3] > 4.5 * st.order_err_e_per_us[3]);
        per_tau[c] = f / tau;
        sim_bench_destroy(b);
    }
    for (int c = 1; c < 4; c++)
        assert_true(per_tau[c] > per_tau[c - 1] * 0.85 && per_tau[c] < per_tau[0] * 1.15);
}

/* A table medium is sampled by its own inverse CDF: HG 0.9 tabulated every 0.05 degrees to 30
 * degrees and every 0.5 degrees beyond (log-linear between rows: 1e-5 of p) gives the HG
 * energies of tests/golden/sim_ms.csv (case 1) within 4.5 standard errors. */
static void test_ms_table_medium(void **state)
{
    (void)state;
    struct ms_golden gd;
    read_ms_golden(&gd);
    static struct sim_scene s;
    unit_scene(&s, FX(MULTIPLE_SCATTERING));
    uint32_t n = 0;
    for (double th = 0.0; th < 180.0 - 1e-9; th += th < 30.0 - 1e-9 ? 0.05 : 0.5) {
        s.table_theta_rad[n] = th * M_PI / 180.0;
        s.table_p[n++] = pc_hg(0.9, cos(th * M_PI / 180.0));
    }
    s.table_theta_rad[n] = M_PI;
    s.table_p[n++] = pc_hg(0.9, -1.0);
    assert_true(n <= SIM_TABLE_MAX);
    s.phase.kind = PC_PHASE_TABLE;
    s.phase.table_theta_rad = s.table_theta_rad;
    s.phase.table_p = s.table_p;
    s.phase.table_n = n;
    s.ss_per_mm = gd.ss[1];
    s.st_per_mm = gd.st[1];
    s.ms_photons = 300000;
    s.ms_min_order = 1;
    struct sim_bench *b = make_bench(&s);
    struct sim_ms_stats st;
    assert_int_equal(sim_bench_ms_stats(b, 0, &st), 0);
    double z1 = (st.order_e_per_us[1] - gd.e1[1]) / st.order_err_e_per_us[1];
    double z2 = (st.order_e_per_us[2] - gd.e2[1]) / st.order_err_e_per_us[2];
    print_message("table HG 0.9 (%u rows): E1 z %.2f, E2 z %.2f against the HG quadrature\n", n, z1, z2);
    assert_true(fabs(z1) < 4.5 && fabs(z2) < 4.5);
    sim_bench_destroy(b);
}

/* The Monte Carlo is seeded by the scene: the same scene gives the same tally bit for bit on a
 * fresh bench, another seed another tally (and the same mean within 5 standard errors of the
 * difference: two independent runs). */
static void test_ms_seeded(void **state)
{
    (void)state;
    struct sim_scene s;
    unit_scene(&s, FX(MULTIPLE_SCATTERING));
    s.ms_photons = 50000;
    struct sim_bench *a = make_bench(&s), *b = make_bench(&s);
    s.seed = 2;
    struct sim_bench *c = make_bench(&s);
    struct sim_ms_stats sa, sb, sc;
    assert_int_equal(sim_bench_ms_stats(a, 0, &sa), 0);
    assert_int_equal(sim_bench_ms_stats(b, 0, &sb), 0);
    assert_int_equal(sim_bench_ms_stats(c, 0, &sc), 0);
    assert_memory_equal(sa.bin_e_per_us, sb.bin_e_per_us, sa.n_bins * sizeof(double));
    assert_memory_not_equal(sa.bin_e_per_us, sc.bin_e_per_us, sa.n_bins * sizeof(double));
    double d = sa.order_e_per_us[2] - sc.order_e_per_us[2];
    assert_true(fabs(d) < 5.0 * hypot(sa.order_err_e_per_us[2], sc.order_err_e_per_us[2]));
    sim_bench_destroy(a);
    sim_bench_destroy(b);
    sim_bench_destroy(c);
}

/* Not listed, not computed: no tally, no stage run, no Monte Carlo memory; listed, it runs once
 * (at the first light-on frame) and every light-on frame counts it. */
static void test_ms_only_when_listed(void **state)
{
    (void)state;
    struct sim_scene s;
    unit_scene(&s, SIM_FX_DEFAULT_MASK);
    struct rig g;
    rig_open(&g, &s, HAL_PIXFMT_MONO16);
    static uint16_t frame[SMALL_PX];
    assert_int_equal(hal_light_set(&g.light, 1), 0);
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, NULL), 0);
    struct sim_ms_stats st;
    assert_int_equal(sim_bench_ms_stats(g.b, 0, &st), -ENOSYS);
    assert_true(sim_bench_stage_runs(g.b, SIM_FX_MULTIPLE_SCATTERING) == 0);
    assert_null(g.b->opt[0].ms.sum_w);
    assert_null(g.b->opt[0].render.phi_c);
    sim_bench_destroy(g.b);

    s.effects |= FX(MULTIPLE_SCATTERING);
    s.ms_photons = 1000;
    rig_open(&g, &s, HAL_PIXFMT_MONO16);
    assert_int_equal(g.b->opt[0].ms.done, 0);
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, NULL), 0); /* light off: no optics */
    assert_int_equal(g.b->opt[0].ms.done, 0);
    assert_true(sim_bench_stage_runs(g.b, SIM_FX_MULTIPLE_SCATTERING) == 0);
    assert_int_equal(hal_light_set(&g.light, 1), 0);
    for (int k = 0; k < 3; k++)
        assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, NULL), 0);
    assert_int_equal(g.b->opt[0].ms.done, 1);
    assert_true(sim_bench_stage_runs(g.b, SIM_FX_MULTIPLE_SCATTERING) == 3);
    sim_bench_destroy(g.b);
}

/* The multiple-scattering scenes' design numbers: the single-scattered halo 3000 e- at 23 px
 * (the power rounded to 4 digits: 2e-3); the multiply scattered share of the halo at 1.5 and
 * 37 degrees in the thick scene (ss Z = 0.3) as docs/PHYSICS.md "Limits to report" states it, about 8 % and
 * about half (0.08 +- 0.01 and 0.47 +- 0.06, plus 4.5 standard errors of the 0.25 mm bin); the
 * moderate scene's share (ss Z = 0.1) about a third of the thick one's (0.25 to 0.42: second
 * order grows like (ss Z)^2 against single scattering's ss Z, slightly less than linear here). */
static void test_ms_scene_designs(void **state)
{
    (void)state;
    static const char *const files[2] = {"tests/scenes/ms_hg09_moderate.scene", "tests/scenes/ms_hg09_thick.scene"};
    double share[2][2], sd[2][2];
    for (int f = 0; f < 2; f++) {
        struct sim_scene s;
        load_scene(files[f], &s);
        struct sim_bench *b = make_bench(&s);
        double halo = s.exposure_us * sim_bench_phi_e_per_mm_us(b, 1.15) / (2.0 * M_PI * 1.15) * 0.05 * 0.05;
        check_rel("halo at 23 px", halo, 3000.0, 2e-3);
        struct sim_ms_stats st;
        assert_int_equal(sim_bench_ms_stats(b, 0, &st), 0);
        static const double deg[2] = {1.5, 37.0};
        for (int a = 0; a < 2; a++) {
            double r = s.depth_mm * tan(deg[a] * M_PI / 180.0);
            uint32_t k = (uint32_t)(r / st.bin_mm);
            double single = 0.0;
            for (int q = 0; q < 4; q++)
                single += gl8(phi_of, b, (k + 0.25 * q) * st.bin_mm, (k + 0.25 * (q + 1)) * st.bin_mm);
            share[f][a] = st.bin_e_per_us[k] / single;
            sd[f][a] = st.bin_err_e_per_us[k] / single;
        }
        print_message("%s: multiply scattered share %.4f +- %.4f at 1.5 deg, %.4f +- %.4f at 37 deg\n", files[f],
                      share[f][0], sd[f][0], share[f][1], sd[f][1]);
        sim_bench_destroy(b);
    }
    check_abs("thick share at 1.5 deg", share[1][0], 0.08, 0.01 + 4.5 * sd[1][0]);
    check_abs("thick share at 37 deg", share[1][1], 0.47, 0.06 + 4.5 * sd[1][1]);
    double third = share[0][0] / share[1][0];
    assert_true(third > 0.25 && third < 0.42);
}

/* ---- glare ---- */

/* The PSF of tests/scenes/README.md "glare", written here from its formula (px, per px^2). */
static double psf(double r, double c, double a, double n, double w)
{
    double core = exp(-0.5 * r * r / (c * c)) / (2.0 * M_PI * c * c);
    double tail = (n - 1.0) / (M_PI * a * a) * pow(1.0 + r * r / (a * a), -n);
    return (1.0 - w) * core + w * tail;
}

/* Brute force: the pixel [x0, x0+1) x [y0, y0+1) (px from the spot centre) of the spot, a
 * uniform disc of radius b, seen through the PSF: (1 / pi b^2) Int_pixel Int_disc K(|x - y|).
 * Tensor Gauss-Legendre over the pixel (its own 8-point rule, twice in each direction), polar
 * over the disc (16 GL radii, 96 trapezoid azimuths, spectral for a periodic integrand). */
static double glare_pixel_brute(double x0, double y0, double b, double c, double a, double n, double w)
{
    static const double x8[8] = {-0.9602898564975363, -0.7966664774136267, -0.5255324099163290, -0.1834346424956498,
                                 0.1834346424956498,  0.5255324099163290,  0.7966664774136267,  0.9602898564975363};
    static const double w8[8] = {0.1012285362903763, 0.2223810344533745, 0.3137066458778873, 0.3626837833783620,
                                 0.3626837833783620, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763};
    double sum = 0.0;
    for (int pa = 0; pa < 2; pa++)
        for (int ia = 0; ia < 8; ia++)
            for (int pb = 0; pb < 2; pb++)
                for (int ib = 0; ib < 8; ib++) {
                    double px = x0 + 0.25 * (2 * pa + 1 + x8[ia]), py = y0 + 0.25 * (2 * pb + 1 + x8[ib]);
                    double wp = 0.25 * w8[ia] * w8[ib] * 0.25, disc = 0.0;
                    for (int pr = 0; pr < 2; pr++)
                        for (int ir = 0; ir < 8; ir++) {
                            double rho = 0.25 * b * (2 * pr + 1 + x8[ir]), wr = 0.25 * b * w8[ir] * rho;
                            for (int k = 0; k < 96; k++) {
                                double al = 2.0 * M_PI * k / 96.0;
                                double dx = px - rho * cos(al), dy = py - rho * sin(al);
                                disc += wr * (2.0 * M_PI / 96.0) * psf(sqrt(dx * dx + dy * dy), c, a, n, w);
                            }
                        }
                    sum += wp * disc;
                }
    return sum / (M_PI * b * b);
}

/* The glare alone (clear water, no spot stage) against brute force at pixels from the spot's
 * middle to 500 px: tolerance 1e-5 relative, the renderer's target for every pixel (as for the
 * halo in tests/test_sim.c); the brute force's own error is below 1e-9 (smooth integrands,
 * Gauss-Legendre and a periodic trapezoid), the measured agreement 8e-8. */
static void test_glare_brute_force(void **state)
{
    (void)state;
    struct sim_scene s;
    sim_scene_default(&s);
    s.medium_none = 1;
    s.ss_per_mm = 0.0;
    s.st_per_mm = 0.0005;
    s.beam_power_e_per_us = 1.0;
    s.exposure_us = 1;
    s.beam_x_px = 1014.3;
    s.beam_y_px = 760.6;
    s.effects = FX(GLARE);
    s.glare_fraction = 0.02;
    s.glare_core_px = 2.0;
    s.glare_tail_px = 30.0;
    s.glare_tail_power = 1.5;
    s.glare_tail_weight = 0.4;
    struct sim_bench *b = make_bench(&s);
    double *e = expected(b, 1);
    double d = exp(-s.st_per_mm * s.depth_mm), bpx = s.beam_radius_mm / s.pixel_mm;
    static const int off[][2] = {{0, 0}, {1, 0}, {-3, 2}, {4, -4}, {7, 1}, {-12, 5}, {25, 0}, {40, -33}, {-90, 60},
                                 {200, 10}, {-500, 300}};
    double worst = 0.0;
    for (size_t k = 0; k < sizeof off / sizeof off[0]; k++) {
        int i = 1014 + off[k][0], j = 760 + off[k][1];
        double want = s.glare_fraction * d *
                      glare_pixel_brute(i - s.beam_x_px, j - s.beam_y_px, bpx, 2.0, 30.0, 1.5, 0.4);
        double got = e[(size_t)j * 2028 + i];
        worst = fmax(worst, fabs(got / want - 1.0));
        char what[64];
        snprintf(what, sizeof what, "glare pixel (%d, %d)", i, j);
        check_rel(what, got, want, 1e-5);
    }
    print_message("glare vs brute force: worst relative error %.2e\n", worst);
    /* the power: inside the frame the PSF's mass, beyond it the tail's (1 + R^2/a^2)^{1-n} */
    double sum = 0.0;
    for (size_t q = 0; q < (size_t)2028 * 1520; q++)
        sum += e[q];
    double r_in = 760.0, out_in = 0.4 * pow(1.0 + r_in * r_in / 900.0, -0.5);
    double r_out = hypot(1014.3, 760.6), out_out = 0.4 * pow(1.0 + r_out * r_out / 900.0, -0.5);
    /* the frame holds between the mass inside its inscribed and its circumscribed circles */
    assert_true(sum > s.glare_fraction * d * (1.0 - out_in) && sum < s.glare_fraction * d * (1.0 - out_out));
    free(e);
    sim_bench_destroy(b);
}

/* Glare is linear in the direct power: milk minus (D / D_ref) times clear water (both with
 * glare) leaves the milk's halo alone, spot and glare removed, to rounding (docs/PHYSICS.md "A
 * reference frame of clear water"); the glare's share is taken from the spot, so the spot and its glare
 * hold D together. Without the stage nothing is spread and the spot holds D alone. */
static void test_glare_linear_and_reference(void **state)
{
    (void)state;
    struct sim_scene m, w, m0;
    load_scene("tests/scenes/glare_hg09_12bit.scene", &m);
    load_scene("tests/scenes/glare_clear_water.scene", &w);
    assert_true(sim_scene_has(&m, SIM_FX_GLARE) && sim_scene_has(&w, SIM_FX_GLARE) && w.medium_none);
    m0 = m;
    m0.effects &= ~(FX(GLARE) | FX(DIRECT_SPOT));
    struct sim_bench *bm = make_bench(&m), *bw = make_bench(&w), *b0 = make_bench(&m0);
    double *em = expected(bm, 1), *ew = expected(bw, 1), *e0 = expected(b0, 1);
    double ratio = exp(-(m.st_per_mm - w.st_per_mm) * m.depth_mm); /* D / D_ref */
    double worst = 0.0, peak = 0.0, sum_w = 0.0;
    size_t npx = (size_t)2028 * 1520;
    for (size_t q = 0; q < npx; q++) {
        worst = fmax(worst, fabs(em[q] - ratio * ew[q] - e0[q]));
        peak = fmax(peak, em[q]);
        sum_w += ew[q];
    }
    print_message("milk - (D/D_ref) water - milk's halo: worst %.2e e- of a %.3g e- peak\n", worst, peak);
    assert_true(worst < 1e-9 * peak); /* sums of the same terms in another order */
    /* the reference frame: spot + glare = D_ref less the tail beyond the frame (< 1.5 %) */
    double d_ref = w.beam_power_e_per_us * w.exposure_us * exp(-w.st_per_mm * w.depth_mm);
    assert_true(sum_w < d_ref && sum_w > d_ref * (1.0 - 0.015 * w.glare_fraction / 0.01));
    /* the design number: at 23 px the tail adds 0.005 D (n-1)/(pi a^2) (1 + 23^2/30^2)^-1.5 */
    double d_m = m.beam_power_e_per_us * m.exposure_us * exp(-m.st_per_mm * m.depth_mm);
    double tail23 = 0.5 * 0.01 * d_m * 0.5 / (M_PI * 900.0) * pow(1.0 + 529.0 / 900.0, -1.5);
    check_rel("glare design at 23 px (124 e-)", tail23, 124.0, 0.005);
    assert_true(sim_bench_stage_runs(bm, SIM_FX_GLARE) == 1 && sim_bench_stage_runs(b0, SIM_FX_GLARE) == 0);
    free(em);
    free(ew);
    free(e0);
    sim_bench_destroy(bm);
    sim_bench_destroy(bw);
    sim_bench_destroy(b0);
}

/* ---- vignetting ---- */

/* cos^4 of the field angle of a lens camera_distance_mm under the sensor's middle, from this
 * test's own formula, at every pixel (the ratio to the unvignetted frame, to rounding); the
 * flat-field table linear in r between its rows and its last gain beyond; neither without the
 * stage. */
static void test_vignetting(void **state)
{
    (void)state;
    struct sim_scene s;
    load_scene("tests/scenes/vignetting_hg09_12bit.scene", &s);
    s.effects = FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(VIGNETTING);
    struct sim_bench *bv = make_bench(&s);
    s.effects &= ~FX(VIGNETTING);
    struct sim_bench *b0 = make_bench(&s);
    double *ev = expected(bv, 1), *e0 = expected(b0, 1);
    double worst = 0.0, corner = 0.0;
    for (int j = 0; j < 1520; j++)
        for (int i = 0; i < 2028; i++) {
            size_t q = (size_t)j * 2028 + i;
            if (e0[q] == 0.0)
                continue;
            double x = (i + 0.5 - 1014.0) * 0.05, y = (j + 0.5 - 760.0) * 0.05, d = s.camera_distance_mm;
            double c = d / sqrt(d * d + x * x + y * y), want = c * c * c * c;
            worst = fmax(worst, fabs(ev[q] / e0[q] / want - 1.0));
            if (i == 0 && j == 0)
                corner = ev[q] / e0[q];
        }
    assert_true(worst < 1e-12); /* one multiplication per pixel: rounding only */
    check_rel("corner gain (scene design 0.72)", corner, 0.72, 0.005); /* the design's 2 digits */
    assert_true(sim_bench_stage_runs(bv, SIM_FX_VIGNETTING) == 1 && sim_bench_stage_runs(b0, SIM_FX_VIGNETTING) == 0);
    free(ev);
    sim_bench_destroy(bv);

    /* a flat-field table */
    tmp_write("flat.csv", "r_mm,gain\n0,1\n20,0.9\n50,0.6\n");
    const char *path = tmp_write("flat.scene", "vignetting_table = flat.csv\n"
                                               "effects = single_scattering vignetting\n");
    load_scene(path, &s);
    assert_true(s.flat_n == 3);
    s.effects = FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(VIGNETTING);
    s.ss_per_mm = 0.004;
    s.st_per_mm = 0.0045;
    s.beam_x_px = 1014.0;
    s.beam_y_px = 760.0;
    bv = make_bench(&s);
    ev = expected(bv, 1);
    worst = 0.0;
    for (int j = 0; j < 1520; j += 7)
        for (int i = 0; i < 2028; i += 5) {
            size_t q = (size_t)j * 2028 + i;
            double r = hypot((i + 0.5 - 1014.0) * 0.05, (j + 0.5 - 760.0) * 0.05);
            double want = r < 20.0 ? 1.0 - 0.1 * r / 20.0 : r < 50.0 ? 0.9 - 0.3 * (r - 20.0) / 30.0 : 0.6;
            worst = fmax(worst, fabs(ev[q] / e0[q] / want - 1.0));
        }
    assert_true(worst < 1e-12);
    free(ev);
    free(e0);
    sim_bench_destroy(bv);
    sim_bench_destroy(b0);
}

/* ---- the sensor's fixed patterns ---- */

/* Per-pixel dark offsets: a noise-free F32 dark frame minus the black level is the pattern; its
 * mean within 5 sd of 0 (sd fpn / sqrt(N)), its rms within 5 sd of fpn_dn (sd fpn / sqrt(2N)),
 * its kurtosis 3 within 5 sd (sqrt(24 / N)): Gaussian offsets. The same in every frame, dark or
 * light, and at any exposure; another sensor_seed, another pattern; none without the stage. */
static void test_fixed_pattern(void **state)
{
    (void)state;
    struct sim_scene s;
    load_scene("tests/scenes/fixed_pattern_hg09_12bit.scene", &s);
    s.effects = FX(BLACK_LEVEL) | FX(FIXED_PATTERN) | FX(SINGLE_SCATTERING);
    const size_t npx = (size_t)2028 * 1520;
    float *f1 = malloc(npx * sizeof *f1), *f2 = malloc(npx * sizeof *f2);
    assert_true(f1 && f2);
    struct rig g;
    rig_open(&g, &s, HAL_PIXFMT_F32);
    assert_int_equal(hal_camera_capture(&g.cam, f1, npx * 4, 0, NULL), 0);
    double s1 = 0.0, s2 = 0.0, s4 = 0.0;
    for (size_t q = 0; q < npx; q++) {
        double v = f1[q] - 256.0;
        s1 += v;
        s2 += v * v;
        s4 += v * v * v * v;
    }
    double n = (double)npx, sd = s.fpn_dn, mean = s1 / n, var = s2 / n - mean * mean;
    print_message("fixed pattern: mean %.4f DN, rms %.4f DN (fpn_dn %.1f), kurtosis %.3f\n", mean, sqrt(var), sd,
                  s4 / n / (var * var));
    assert_true(fabs(mean) < 5.0 * sd / sqrt(n));
    assert_true(fabs(sqrt(var) - sd) < 5.0 * sd / sqrt(2.0 * n));
    assert_true(fabs(s4 / n / (var * var) - 3.0) < 5.0 * sqrt(24.0 / n));
    /* light on, longer exposure: frame - expected - black is the same pattern */
    assert_int_equal(hal_light_set(&g.light, 1), 0);
    assert_int_equal(hal_camera_set_exposure_us(&g.cam, 3000), 0);
    assert_int_equal(hal_camera_capture(&g.cam, f2, npx * 4, 0, NULL), 0);
    double *e = expected(g.b, 1);
    double worst = 0.0;
    for (size_t q = 0; q < npx; q++)
        worst = fmax(worst, fabs((f2[q] - e[q] - 256.0) - (f1[q] - 256.0)) / fmax(256.0, e[q]));
    print_message("fixed pattern in a light frame at 3000 us: worst %.2e of the sample\n", worst);
    assert_true(worst < 2.4e-7); /* float samples: half an ulp, 2^-24 of the value, for each of two */
    assert_true(sim_bench_stage_runs(g.b, SIM_FX_FIXED_PATTERN) == 2);
    free(e);
    sim_bench_destroy(g.b);
    /* another sensor, another pattern; the noise seed does not move it */
    s.sensor_seed = 8;
    rig_open(&g, &s, HAL_PIXFMT_F32);
    assert_int_equal(hal_camera_capture(&g.cam, f2, npx * 4, 0, NULL), 0);
    assert_memory_not_equal(f1, f2, npx * 4);
    sim_bench_destroy(g.b);
    s.sensor_seed = 7;
    s.seed = 99;
    rig_open(&g, &s, HAL_PIXFMT_F32);
    assert_int_equal(hal_camera_capture(&g.cam, f2, npx * 4, 0, NULL), 0);
    assert_memory_equal(f1, f2, npx * 4);
    sim_bench_destroy(g.b);
    /* not listed: the dark frame is the black level exactly */
    s.effects &= ~FX(FIXED_PATTERN);
    rig_open(&g, &s, HAL_PIXFMT_F32);
    assert_int_equal(hal_camera_capture(&g.cam, f2, npx * 4, 0, NULL), 0);
    for (size_t q = 0; q < npx; q++)
        assert_true(f2[q] == 256.0f);
    assert_null(g.b->fpn_dn);
    assert_true(sim_bench_stage_runs(g.b, SIM_FX_FIXED_PATTERN) == 0);
    sim_bench_destroy(g.b);
    free(f1);
    free(f2);
}

/* Hot and dead pixels: their count is binomial (N, fraction), within 5 sd; a hot pixel holds
 * hot_pixel_e_per_s times the exposure more, exactly, linear in the exposure, at the same
 * places in every frame; a dead pixel holds nothing, even in the halo and the spot; each kind
 * keeps its places whether or not the other is listed. */
static void test_hot_and_dead_pixels(void **state)
{
    (void)state;
    struct sim_scene s;
    load_scene("tests/scenes/hot_pixels_hg09_12bit.scene", &s);
    s.effects = FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(HOT_PIXELS);
    const size_t npx = (size_t)2028 * 1520;
    struct sim_bench *bh = make_bench(&s);
    double *dark1 = expected(bh, 0);
    struct rig g;
    g.b = bh;
    assert_int_equal(sim_camera_init(&g.cam, bh), 0);
    assert_int_equal(hal_camera_set_exposure_us(&g.cam, 2500), 0);
    double *dark2 = expected(bh, 0);
    size_t hot = 0;
    for (size_t q = 0; q < npx; q++) {
        if (dark1[q] != 0.0) {
            hot++;
            assert_true(dark1[q] == s.hot_pixel_e_per_s * 1e-6 * 1000.0);
            assert_true(dark2[q] == s.hot_pixel_e_per_s * 1e-6 * 2500.0);
        } else
            assert_true(dark2[q] == 0.0);
    }
    double mu = npx * s.hot_fraction, sd = sqrt(mu * (1.0 - s.hot_fraction));
    print_message("hot pixels: %zu (binomial mean %.1f, sd %.1f)\n", hot, mu, sd);
    assert_true(fabs((double)hot - mu) < 5.0 * sd);

    /* dead pixels, with and without the hot ones */
    s.dead_fraction = 1e-3;
    s.effects = FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(DEAD_PIXELS);
    struct sim_bench *bd = make_bench(&s);
    s.effects |= FX(HOT_PIXELS);
    struct sim_bench *bhd = make_bench(&s);
    s.effects = FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT);
    struct sim_bench *b0 = make_bench(&s);
    double *ed = expected(bd, 1), *ehd = expected(bhd, 1), *e0 = expected(b0, 1), *darkhd = expected(bhd, 0);
    size_t dead = 0;
    for (size_t q = 0; q < npx; q++) {
        assert_true(e0[q] > 0.0); /* the halo reaches every pixel: a zero is a dead pixel */
        if (ed[q] == 0.0) {
            dead++;
            assert_true(ehd[q] == 0.0 && darkhd[q] == 0.0);
        } else
            assert_true(ed[q] == e0[q]);
        /* the hot pixels of the combined scene are those of the hot-only scene */
        assert_true((darkhd[q] != 0.0) == (dark1[q] != 0.0));
    }
    mu = npx * s.dead_fraction;
    sd = sqrt(mu * (1.0 - s.dead_fraction));
    print_message("dead pixels: %zu (binomial mean %.1f, sd %.1f)\n", dead, mu, sd);
    assert_true(fabs((double)dead - mu) < 5.0 * sd);
    assert_true(sim_bench_stage_runs(b0, SIM_FX_HOT_PIXELS) == 0 && sim_bench_stage_runs(b0, SIM_FX_DEAD_PIXELS) == 0);
    assert_null(b0->defect);
    free(dark1);
    free(dark2);
    free(ed);
    free(ehd);
    free(e0);
    free(darkhd);
    sim_bench_destroy(bh);
    sim_bench_destroy(bd);
    sim_bench_destroy(bhd);
    sim_bench_destroy(b0);
}

/* Response non-uniformity: the ratio of the light to the uniform response has mean 1 within 5
 * sd (prnu / sqrt(N)) and rms prnu_sigma within 5 sd (prnu / sqrt(2N)); it scales light only
 * (dark current is not multiplied) and is the same at every exposure. */
static void test_prnu(void **state)
{
    (void)state;
    struct sim_scene s;
    load_scene("tests/scenes/prnu_hg09_12bit.scene", &s);
    s.effects = FX(SINGLE_SCATTERING) | FX(PRNU) | FX(DARK_CURRENT);
    s.prnu_sigma = 0.02;
    struct sim_bench *bp = make_bench(&s);
    s.effects &= ~FX(PRNU);
    struct sim_bench *b0 = make_bench(&s);
    double *ep = expected(bp, 1), *e0 = expected(b0, 1), *dp = expected(bp, 0), *d0 = expected(b0, 0);
    const size_t npx = (size_t)2028 * 1520;
    double dark = s.dark_current_e_per_s * 1e-6 * s.exposure_us, s1 = 0.0, s2 = 0.0;
    for (size_t q = 0; q < npx; q++) {
        assert_true(dp[q] == d0[q] && d0[q] == dark);
        double ratio = (ep[q] - dark) / (e0[q] - dark);
        s1 += ratio;
        s2 += ratio * ratio;
    }
    double n = (double)npx, mean = s1 / n, sd = sqrt(s2 / n - mean * mean);
    print_message("prnu: gain mean %.6f, rms %.6f (prnu_sigma %.3f)\n", mean, sd, s.prnu_sigma);
    assert_true(fabs(mean - 1.0) < 5.0 * s.prnu_sigma / sqrt(n));
    assert_true(fabs(sd - s.prnu_sigma) < 5.0 * s.prnu_sigma / sqrt(2.0 * n));
    /* the same gain at another exposure */
    struct hal_camera cam;
    assert_int_equal(sim_camera_init(&cam, bp), 0);
    assert_int_equal(hal_camera_set_exposure_us(&cam, 4000), 0);
    assert_int_equal(sim_camera_init(&cam, b0), 0);
    assert_int_equal(hal_camera_set_exposure_us(&cam, 4000), 0);
    double *ep4 = expected(bp, 1), *e04 = expected(b0, 1);
    /* the gain is one float per pixel, applied the same way at both exposures: rounding only */
    for (size_t q = 0; q < npx; q += 13)
        check_abs("prnu gain at 4000 us", (ep4[q] - 4 * dark) / (e04[q] - 4 * dark), (ep[q] - dark) / (e0[q] - dark),
                  1e-9);
    assert_true(sim_bench_stage_runs(b0, SIM_FX_PRNU) == 0);
    assert_null(b0->prnu);
    free(ep);
    free(e0);
    free(dp);
    free(d0);
    free(ep4);
    free(e04);
    sim_bench_destroy(bp);
    sim_bench_destroy(b0);
}

/* ---- exposure, gain and dark current ---- */

/* Mean and variance of (frame - black) over a pixel list. */
static void frame_stats(const float *f, const double *e, size_t n, double *mean, double *var, double *e_mean)
{
    double s1 = 0.0, s2 = 0.0, se = 0.0;
    for (size_t q = 0; q < n; q++) {
        double v = f[q] - 256.0;
        s1 += v;
        s2 += v * v;
        se += e ? e[q] : 0.0;
    }
    *mean = s1 / n;
    *var = s2 / n - *mean * *mean;
    *e_mean = se / n;
}

/* Dark current through the camera: the dark frame's mean is dark_current x exposure and its
 * variance that plus the read noise^2 (Poisson plus Gaussian), each within 5 sd of its
 * estimate over the frame, at 1 ms and at 100 ms (linear in the exposure); without the stage
 * the mean is 0. F32 frames: no quantisation. */
static void test_dark_current(void **state)
{
    (void)state;
    struct sim_scene s;
    load_scene("tests/scenes/dark_current_hg09_12bit.scene", &s);
    s.effects = FX(DARK_CURRENT) | FX(SHOT_NOISE) | FX(READ_NOISE) | FX(BLACK_LEVEL);
    const size_t npx = (size_t)2028 * 1520;
    float *f = malloc(npx * sizeof *f);
    assert_non_null(f);
    struct rig g;
    rig_open(&g, &s, HAL_PIXFMT_F32);
    static const uint32_t t_us[2] = {1000, 100000};
    for (int k = 0; k < 2; k++) {
        assert_int_equal(hal_camera_set_exposure_us(&g.cam, t_us[k]), 0);
        assert_int_equal(hal_camera_capture(&g.cam, f, npx * 4, 0, NULL), 0);
        double *e = expected(g.b, 0);
        double lam = s.dark_current_e_per_s * 1e-6 * t_us[k];
        assert_true(e[0] == lam && e[npx - 1] == lam);
        double mean, var, em;
        frame_stats(f, NULL, npx, &mean, &var, &em);
        double want_var = lam + s.read_noise_e * s.read_noise_e, n = (double)npx;
        /* the variance of a sample variance: (mu4 - var^2) / N, mu4 = 3 var^2 + lam (Poisson's
         * excess kurtosis 1/lam) */
        double sd_var = sqrt((2.0 * want_var * want_var + lam) / n);
        print_message("dark current at %u us: mean %.4f e- (want %.4f), variance %.4f (want %.4f)\n", t_us[k], mean,
                      lam, var, want_var);
        assert_true(fabs(mean - lam) < 5.0 * sqrt(want_var / n));
        assert_true(fabs(var - want_var) < 5.0 * sd_var);
        free(e);
    }
    /* listed, the stage ran for each frame (two captures, two expected_e); not listed, never,
     * and the dark frame holds no electrons */
    assert_true(sim_bench_stage_runs(g.b, SIM_FX_DARK_CURRENT) == 4);
    sim_bench_destroy(g.b);
    s.effects &= ~FX(DARK_CURRENT);
    rig_open(&g, &s, HAL_PIXFMT_F32);
    assert_int_equal(hal_camera_capture(&g.cam, f, npx * 4, 0, NULL), 0);
    double *e = expected(g.b, 0);
    assert_true(e[0] == 0.0 && e[npx / 2] == 0.0);
    assert_true(sim_bench_stage_runs(g.b, SIM_FX_DARK_CURRENT) == 0);
    free(e);
    sim_bench_destroy(g.b);
    free(f);
}

/* An exposure bracket on the sensor: the signal (frame - black, over the halo's pixels from 20
 * to 60 px) grows in proportion to the exposure, within 5 sd of its shot and read noise; the
 * dark frames' read noise stays 2.5 e- at every exposure (its variance within 5 sd); the
 * analogue gain multiplies DN, signal and read noise alike, and not the electrons. */
static void test_exposure_and_gain(void **state)
{
    (void)state;
    struct sim_scene s;
    unit_scene(&s, FX(SINGLE_SCATTERING) | FX(SHOT_NOISE) | FX(READ_NOISE) | FX(BLACK_LEVEL));
    s.width_px = 2028;
    s.height_px = 1520;
    s.beam_x_px = 1014.0;
    s.beam_y_px = 760.0;
    s.beam_power_e_per_us = 2000.0;
    const size_t npx = (size_t)2028 * 1520;
    float *f = malloc(npx * sizeof *f);
    float *sel = malloc(npx * sizeof *sel);
    double *esel = malloc(npx * sizeof *esel);
    assert_true(f && sel && esel);
    struct rig g;
    rig_open(&g, &s, HAL_PIXFMT_F32);
    static const uint32_t t_us[3] = {100, 1000, 20000};
    static const double gain[3] = {1.0, 1.0, 4.0};
    double sig[3], e_per_us = 0.0;
    for (int k = 0; k < 3; k++) {
        assert_int_equal(hal_camera_set_exposure_us(&g.cam, t_us[k]), 0);
        assert_int_equal(hal_camera_set_gain(&g.cam, gain[k]), 0);
        /* the dark frame: read noise only */
        assert_int_equal(hal_light_set(&g.light, 0), 0);
        assert_int_equal(hal_camera_capture(&g.cam, f, npx * 4, 0, NULL), 0);
        double mean, var, em;
        frame_stats(f, NULL, npx, &mean, &var, &em);
        double want_var = pow(s.read_noise_e * gain[k], 2.0), n = (double)npx;
        print_message("exposure %u us, gain %.0f: dark rms %.4f DN (want %.4f)\n", t_us[k], gain[k], sqrt(var),
                      sqrt(want_var));
        assert_true(fabs(var - want_var) < 5.0 * want_var * sqrt(2.0 / n));
        assert_true(fabs(mean) < 5.0 * sqrt(want_var / n));
        /* the light frame over the ring */
        assert_int_equal(hal_light_set(&g.light, 1), 0);
        assert_int_equal(hal_camera_capture(&g.cam, f, npx * 4, 0, NULL), 0);
        double *e = expected(g.b, 1);
        size_t m = 0;
        for (int j = 700; j < 820; j++)
            for (int i = 954; i < 1074; i++) {
                double r = hypot(i + 0.5 - 1014.0, j + 0.5 - 760.0);
                if (r >= 20.0 && r < 60.0) {
                    sel[m] = f[(size_t)j * 2028 + i];
                    esel[m] = e[(size_t)j * 2028 + i];
                    m++;
                }
            }
        frame_stats(sel, esel, m, &mean, &var, &em);
        sig[k] = mean / gain[k];
        /* expected electrons scale with the exposure alone, not with the gain (rounding only) */
        if (k == 0)
            e_per_us = em / t_us[0];
        check_rel("expected electrons per us", em / t_us[k], e_per_us, 1e-12);
        double sd = gain[k] * sqrt((em + s.read_noise_e * s.read_noise_e) / m);
        check_abs("signal = gain x expected electrons", mean, gain[k] * em, 5.0 * sd);
        if (k > 0)
            check_rel("signal in proportion to the exposure", sig[k] / sig[0], (double)t_us[k] / t_us[0],
                      5.0 * sqrt(1.0 / (em / t_us[k] * t_us[0] * m)));
        free(e);
    }
    free(f);
    free(sel);
    free(esel);
    sim_bench_destroy(g.b);
}

/* ---- colour ---- */

/* A mono bench of one channel of a bayer scene: that channel's medium as the main one. */
static struct sim_bench *channel_bench(const struct sim_scene *bayer, int ch)
{
    struct sim_scene m = *bayer;
    m.effects &= ~FX(BAYER);
    m.channel_media = 0; /* the main medium alone, not the three primaries' sum */
    m.phase = bayer->chan[ch].phase;
    m.medium_none = bayer->chan[ch].medium_none;
    m.ss_per_mm = bayer->chan[ch].ss_per_mm;
    m.st_per_mm = bayer->chan[ch].st_per_mm;
    m.beam_power_e_per_us = bayer->chan[ch].beam_power_e_per_us;
    return make_bench(&m);
}

/* The mosaic in all four orders: each pixel holds what a mono sensor under that pixel's
 * filter would hold with that channel's medium (ss, st, phase function, power), the channel
 * read from the order's own letters here; the mono renders are the checked ones of
 * tests/test_sim.c. RGB16_PLANAR delivers the three channels whole, R, G, B. */
static void test_bayer_orders_and_channels(void **state)
{
    (void)state;
    struct sim_scene s;
    load_scene("tests/scenes/bayer_rggb_12bit.scene", &s);
    assert_true(s.bayer_order == SIM_BAYER_RGGB);
    assert_true(s.chan[0].phase.g == 0.85 && s.chan[1].phase.g == 0.9 && s.chan[2].phase.g == 0.93);
    assert_true(s.chan[0].ss_per_mm == 0.003 && s.chan[2].st_per_mm == 0.0055);
    s.width_px = SW;
    s.height_px = SH;
    s.beam_x_px = 128.4;
    s.beam_y_px = 95.3;
    s.effects = FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(BAYER);
    struct sim_bench *mono[3];
    double *em[3];
    for (int ch = 0; ch < 3; ch++) {
        mono[ch] = channel_bench(&s, ch);
        em[ch] = expected(mono[ch], 1);
    }
    /* the channels differ: the test would not see a swap otherwise */
    assert_true(em[0][1000] != em[1][1000] && em[1][1000] != em[2][1000]);
    static const char *const names[4] = {"RGGB", "BGGR", "GRBG", "GBRG"};
    static const sim_bayer order[4] = {SIM_BAYER_RGGB, SIM_BAYER_BGGR, SIM_BAYER_GRBG, SIM_BAYER_GBRG};
    for (int o = 0; o < 4; o++) {
        s.bayer_order = order[o];
        struct sim_bench *b = make_bench(&s);
        double *e = expected(b, 1);
        for (int j = 0; j < SH; j++)
            for (int i = 0; i < SW; i++) {
                char c = names[o][2 * (j & 1) + (i & 1)]; /* the 2x2 cell, row by row */
                int ch = c == 'R' ? 0 : c == 'G' ? 1 : 2;
                assert_true(e[j * SW + i] == em[ch][j * SW + i]);
            }
        assert_true(sim_bench_stage_runs(b, SIM_FX_BAYER) == 1);
        free(e);
        sim_bench_destroy(b);
    }
    /* the planar output, noise-free: plane p is channel p rounded */
    s.effects = FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(BAYER) | FX(QUANTISATION) | FX(CLIPPING);
    s.bit_depth = 16;
    s.beam_power_e_per_us = 1.0; /* keep the halo below 65535 DN */
    for (int ch = 0; ch < 3; ch++)
        s.chan[ch].beam_power_e_per_us *= 0.02;
    s.exposure_us = 1000;
    for (int ch = 0; ch < 3; ch++) {
        sim_bench_destroy(mono[ch]);
        free(em[ch]);
        mono[ch] = channel_bench(&s, ch);
        em[ch] = expected(mono[ch], 1);
    }
    struct rig g;
    rig_open(&g, &s, HAL_PIXFMT_RGB16_PLANAR);
    static uint16_t planes[3 * SMALL_PX];
    assert_int_equal(hal_light_set(&g.light, 1), 0);
    assert_int_equal(hal_camera_capture(&g.cam, planes, sizeof planes - 1, 0, NULL), -ENOSPC);
    struct hal_frame_info info;
    assert_int_equal(hal_camera_capture(&g.cam, planes, sizeof planes, 0, &info), 0);
    assert_true(info.format == HAL_PIXFMT_RGB16_PLANAR);
    int saturated = 0;
    for (int ch = 0; ch < 3; ch++)
        for (int q = 0; q < SMALL_PX; q++) {
            double want = floor(em[ch][q] + 0.5);
            want = want > 65535.0 ? 65535.0 : want;
            saturated += want == 65535.0;
            assert_true(planes[ch * SMALL_PX + q] == want);
        }
    assert_true(saturated < 300); /* the spot only, about 50 pixels per channel */
    sim_bench_destroy(g.b);
    /* a mono scene: one channel, no mosaic, no planar output */
    s.effects &= ~FX(BAYER);
    struct sim_bench *b = make_bench(&s);
    struct hal_camera cam;
    assert_int_equal(sim_camera_init(&cam, b), 0);
    assert_int_equal(hal_camera_configure(&cam, SW, SH, HAL_PIXFMT_RGB16_PLANAR), -EINVAL);
    double *e = expected(b, 1);
    assert_true(b->n_ch == 1 && sim_bench_stage_runs(b, SIM_FX_BAYER) == 0);
    free(e);
    sim_bench_destroy(b);
    for (int ch = 0; ch < 3; ch++) {
        sim_bench_destroy(mono[ch]);
        free(em[ch]);
    }
}

/* The design numbers of bayer_rggb_12bit.scene: each channel's halo 3000 e- at 23 px (its
 * power rounded to 4 digits: 2e-3); a channel's keys left out follow the main medium, its
 * absorption st - ss too. */
static void test_bayer_scene_keys(void **state)
{
    (void)state;
    struct sim_scene s;
    load_scene("tests/scenes/bayer_rggb_12bit.scene", &s);
    for (int ch = 0; ch < 3; ch++) {
        struct sim_bench *b = channel_bench(&s, ch);
        double r = 1.15, halo = s.exposure_us * sim_bench_phi_e_per_mm_us(b, r) / (2.0 * M_PI * r) * 0.05 * 0.05;
        check_rel("channel halo at 23 px", halo, 3000.0, 2e-3);
        sim_bench_destroy(b);
    }
    const char *path = tmp_write("ch.scene", "medium = hg 0.8\nss_per_mm = 0.004\nst_per_mm = 0.005\n"
                                             "medium_g = tthg 0.9 -0.2 0.8\nss_b_per_mm = 0.002\n"
                                             "beam_power_r_e_per_us = 7\nbayer_order = GBRG\n"
                                             "medium_r = none\nst_r_per_mm = 0.0003\n");
    load_scene(path, &s);
    assert_true(s.bayer_order == SIM_BAYER_GBRG);
    assert_true(s.chan[0].medium_none && s.chan[0].ss_per_mm == 0.0 && s.chan[0].st_per_mm == 0.0003);
    assert_true(s.chan[0].beam_power_e_per_us == 7.0 && s.chan[1].beam_power_e_per_us == s.beam_power_e_per_us);
    assert_true(s.chan[1].phase.kind == PC_PHASE_TTHG && s.chan[1].phase.g2 == -0.2 && s.chan[1].ss_per_mm == 0.004);
    assert_true(fabs(s.chan[1].st_per_mm - 0.005) < 1e-15);
    assert_true(s.chan[2].phase.kind == PC_PHASE_HG && s.chan[2].phase.g == 0.8 && s.chan[2].ss_per_mm == 0.002);
    assert_true(fabs(s.chan[2].st_per_mm - 0.003) < 1e-15); /* absorption 0.001 kept */
}

/* ---- geometry ---- */

#define GOLDEN_ROWS_MAX 200
/* A unit-power scene from a row of the scipy goldens: columns 1-7 are the medium (kind 0 HG,
 * else TTHG; g, g2, w, ss, st) and the depth; the effects as given. */
static void golden_case_scene(struct sim_scene *s, double c[][GOLDEN_ROWS_MAX], int i, uint32_t effects)
{
    sim_scene_default(s);
    s->beam_power_e_per_us = 1.0;
    s->exposure_us = 1;
    s->effects = effects;
    s->phase.kind = c[1][i] == 0 ? PC_PHASE_HG : PC_PHASE_TTHG;
    s->phase.g = c[2][i];
    s->phase.g2 = c[3][i];
    s->phase.w = c[4][i];
    s->ss_per_mm = c[5][i];
    s->st_per_mm = c[6][i];
    s->depth_mm = c[7][i];
}


/* The tilted beam's irradiance against tests/golden/sim_tilt.csv (an integral along the
 * beam in scipy, good to 1e-9): 1e-6 relative. The simulator keeps the harmonics above 1e-7
 * of the mean and its cubic grid in sqrt(r) is good to ~1e-8 here (measured worst 5e-8; 20x
 * margin, and 10x below the pixel rules' 1e-5). The direct spot holds P e^{-st Z / cos(tilt)};
 * a tilt angle without the stage changes nothing. */
static void test_beam_tilt(void **state)
{
    (void)state;
    enum { ROWS = GOLDEN_ROWS_MAX };
    static double c[13][ROWS];
    double *cols[13];
    for (int i = 0; i < 13; i++)
        cols[i] = c[i];
    int n = tu_read_csv(tu_path("tests/golden/sim_tilt.csv"), 13, cols, ROWS);
    assert_true(n >= 150);
    struct sim_bench *b = NULL;
    int last = -1;
    double worst = 0.0;
    for (int i = 0; i < n; i++) {
        if ((int)c[0][i] != last) {
            sim_bench_destroy(b);
            struct sim_scene s;
            golden_case_scene(&s, c, i, FX(SINGLE_SCATTERING) | FX(BEAM_TILT));
            s.beam_tilt_deg = c[8][i];
            s.beam_tilt_azimuth_deg = c[9][i];
            b = make_bench(&s);
            last = (int)c[0][i];
        }
        double got = sim_bench_halo_e_per_mm2_us(b, 0, c[10][i], c[11][i]);
        worst = fmax(worst, fabs(got / c[12][i] - 1.0));
        char what[96];
        snprintf(what, sizeof what, "tilt case %d at (%.3g, %.3g) mm", last, c[10][i], c[11][i]);
        check_rel(what, got, c[12][i], 1e-6);
    }
    sim_bench_destroy(b);
    print_message("tilted beam vs golden: worst relative error %.2e over %d points\n", worst, n);

    struct sim_scene s;
    unit_scene(&s, FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(BEAM_TILT));
    s.beam_tilt_deg = 8.0;
    s.beam_tilt_azimuth_deg = 40.0;
    struct sim_bench *bt = make_bench(&s);
    double *et = expected(bt, 1);
    s.effects = FX(DIRECT_SPOT) | FX(BEAM_TILT);
    struct sim_bench *bspot = make_bench(&s);
    double *es = expected(bspot, 1), sum = 0.0;
    for (int q = 0; q < SMALL_PX; q++)
        sum += es[q];
    check_rel("tilted spot total", sum, exp(-s.st_per_mm * s.depth_mm / cos(8.0 * M_PI / 180.0)), 1e-9);
    /* the halo leans toward the tilt: more light on the side the beam comes from */
    s.effects = FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT);
    struct sim_bench *b0 = make_bench(&s);
    double *e0 = expected(b0, 1);
    unit_scene(&s, FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT));
    struct sim_bench *b00 = make_bench(&s);
    double *e00 = expected(b00, 1);
    assert_memory_equal(e0, e00, SMALL_PX * sizeof(double));
    assert_memory_not_equal(et, e0, SMALL_PX * sizeof(double));
    assert_true(sim_bench_stage_runs(b0, SIM_FX_BEAM_TILT) == 0 && sim_bench_stage_runs(bt, SIM_FX_BEAM_TILT) == 1);
    free(et);
    free(es);
    free(e0);
    free(e00);
    sim_bench_destroy(bt);
    sim_bench_destroy(bspot);
    sim_bench_destroy(b0);
    sim_bench_destroy(b00);
}

/* The glass bottom's Phi against tests/golden/sim_glass.csv (an integral over the scattering
 * height with Snell's landing point solved by brentq, good to 1e-9): 5e-8 relative (the
 * simulator's theta quadrature between Snell's two limits; measured worst 2.4e-9, 20x margin).
 * Without the stage the halo is the plain one, whatever the glass keys say. */
static void test_glass_bottom(void **state)
{
    (void)state;
    enum { ROWS = GOLDEN_ROWS_MAX };
    static double c[13][ROWS];
    double *cols[13];
    for (int i = 0; i < 13; i++)
        cols[i] = c[i];
    int n = tu_read_csv(tu_path("tests/golden/sim_glass.csv"), 13, cols, ROWS);
    assert_true(n >= 80);
    struct sim_bench *b = NULL;
    int last = -1;
    double worst = 0.0;
    for (int i = 0; i < n; i++) {
        if ((int)c[0][i] != last) {
            sim_bench_destroy(b);
            struct sim_scene s;
            golden_case_scene(&s, c, i, FX(SINGLE_SCATTERING) | FX(GLASS_BOTTOM));
            s.glass_thickness_mm = c[8][i];
            s.medium_index = c[9][i];
            s.glass_index = c[10][i];
            b = make_bench(&s);
            last = (int)c[0][i];
        }
        double got = sim_bench_phi_e_per_mm_us(b, c[11][i]);
        worst = fmax(worst, fabs(got / c[12][i] - 1.0));
        char what[96];
        snprintf(what, sizeof what, "glass case %d at r %.3g mm", last, c[11][i]);
        check_rel(what, got, c[12][i], 5e-8);
    }
    sim_bench_destroy(b);
    print_message("glass bottom vs golden: worst relative error %.2e over %d radii\n", worst, n);
    struct sim_scene s;
    load_scene("tests/scenes/glass_hg09_12bit.scene", &s);
    struct sim_bench *bg = make_bench(&s);
    s.effects &= ~FX(GLASS_BOTTOM);
    struct sim_bench *b0 = make_bench(&s);
    struct sim_scene p;
    unit_scene(&p, 0);
    p.beam_power_e_per_us = s.beam_power_e_per_us;
    for (double r = 0.1; r < 50.0; r *= 2.0) {
        double plain = sim_bench_phi_e_per_mm_us(b0, r), glass = sim_bench_phi_e_per_mm_us(bg, r);
        assert_true(plain != glass);
    }
    /* Psi is finite at the spot with glass (Phi -> 0 like r), it diverges like 1/r without */
    assert_true(sim_bench_phi_e_per_mm_us(bg, 1e-4) < 1e-3 * sim_bench_phi_e_per_mm_us(b0, 1e-4));
    assert_true(sim_bench_stage_runs(b0, SIM_FX_GLASS_BOTTOM) == 0);
    sim_bench_destroy(bg);
    sim_bench_destroy(b0);
}

/* Rotating the camera about its axis turns the image about the sensor's middle: the spot
 * lands at the point turned by the angle (x toward y), its centroid there to 1e-9 px; the
 * halo is the same radial profile about it (the frame equals an unrotated bench's with the
 * beam at the turned point, to rounding), and a tilted beam's azimuth turns with it. */
static void test_camera_rotation(void **state)
{
    (void)state;
    struct sim_scene s;
    load_scene("tests/scenes/rotation_hg09_12bit.scene", &s);
    double a = s.camera_rotation_deg * M_PI / 180.0, mx = 1014.0, my = 760.0;
    double bx = s.beam_x_px - mx, by = s.beam_y_px - my;
    double want_x = mx + cos(a) * bx - sin(a) * by, want_y = my + sin(a) * bx + cos(a) * by;
    s.effects = FX(DIRECT_SPOT) | FX(CAMERA_ROTATION);
    s.beam_power_e_per_us = 1.0;
    s.exposure_us = 1;
    struct sim_bench *b = make_bench(&s);
    double x, y;
    sim_bench_spot_px(b, &x, &y);
    check_abs("spot x", x, want_x, 1e-9);
    check_abs("spot y", y, want_y, 1e-9);
    double *e = expected(b, 1), m0 = 0.0, m1x = 0.0, m1y = 0.0;
    for (int j = 0; j < 1520; j++)
        for (int i = 0; i < 2028; i++) {
            double v = e[(size_t)j * 2028 + i];
            m0 += v;
            m1x += v * (i + 0.5);
            m1y += v * (j + 0.5);
        }
    /* a gross check of where the light is: moments about pixel centres put a cut pixel's light
     * at its centre, off by up to a few 1e-3 px for a 4 px disc (measured 2.7e-3): 1e-2 */
    print_message("rotated %.0f deg: spot at (%.4f, %.4f) px, centroid (%.4f, %.4f)\n", s.camera_rotation_deg, want_x,
                  want_y, m1x / m0, m1y / m0);
    check_abs("centroid x", m1x / m0, want_x, 1e-2);
    check_abs("centroid y", m1y / m0, want_y, 1e-2);
    free(e);
    sim_bench_destroy(b);
    /* the halo about the turned point, and a tilt's azimuth turned with it */
    for (int tilt = 0; tilt < 2; tilt++) {
        struct sim_scene r, u;
        unit_scene(&r, FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(CAMERA_ROTATION) | (tilt ? FX(BEAM_TILT) : 0));
        r.beam_x_px = 140.2;
        r.beam_y_px = 80.9;
        r.camera_rotation_deg = -23.0;
        r.beam_tilt_deg = 6.0;
        r.beam_tilt_azimuth_deg = 50.0;
        double ar = r.camera_rotation_deg * M_PI / 180.0, dx = r.beam_x_px - 128.0, dy = r.beam_y_px - 96.0;
        u = r;
        u.effects &= ~FX(CAMERA_ROTATION);
        u.beam_x_px = 128.0 + cos(ar) * dx - sin(ar) * dy;
        u.beam_y_px = 96.0 + sin(ar) * dx + cos(ar) * dy;
        u.beam_tilt_azimuth_deg = r.beam_tilt_azimuth_deg + r.camera_rotation_deg;
        struct sim_bench *br = make_bench(&r), *bu = make_bench(&u);
        double *er = expected(br, 1), *eu = expected(bu, 1), worst = 0.0, peak = 0.0;
        for (int q = 0; q < SMALL_PX; q++) {
            worst = fmax(worst, fabs(er[q] - eu[q]));
            peak = fmax(peak, eu[q]);
        }
        assert_true(worst < 1e-12 * peak);
        assert_true(sim_bench_stage_runs(br, SIM_FX_CAMERA_ROTATION) == 1 &&
                    sim_bench_stage_runs(bu, SIM_FX_CAMERA_ROTATION) == 0);
        free(er);
        free(eu);
        sim_bench_destroy(br);
        sim_bench_destroy(bu);
    }
    /* a rotation angle without the stage moves nothing */
    unit_scene(&s, FX(DIRECT_SPOT));
    s.camera_rotation_deg = 30.0;
    b = make_bench(&s);
    sim_bench_spot_px(b, &x, &y);
    assert_true(x == s.beam_x_px && y == s.beam_y_px);
    sim_bench_destroy(b);
}

/* ---- clear water ---- */

/* medium = none: no halo anywhere (every pixel the disc does not reach holds exactly 0), the
 * same spot attenuated by water's st alone: P e^{-st_water Z} in total, each spot pixel the
 * milk's times e^{(st_milk - st_water) Z}, so ln(D_ref / D) = ss Z (docs/PHYSICS.md "A reference
 * frame of clear water"); truth p is 0; no Monte Carlo photon is traced. */
static void test_clear_water(void **state)
{
    (void)state;
    struct sim_scene w, m;
    load_scene("tests/scenes/clear_water.scene", &w);
    load_scene("tests/scenes/hg09_12bit.scene", &m);
    assert_true(w.medium_none && w.ss_per_mm == 0.0 && w.st_per_mm == 0.0005);
    w.effects = m.effects = FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(MULTIPLE_SCATTERING);
    w.ms_photons = m.ms_photons = 20000;
    struct sim_bench *bw = make_bench(&w);
    m.effects = FX(DIRECT_SPOT);
    struct sim_bench *bm = make_bench(&m);
    double *ew = expected(bw, 1), *em = expected(bm, 1);
    double a_px = w.beam_radius_mm / w.pixel_mm, sum_w = 0.0, sum_m = 0.0;
    size_t lit = 0;
    for (int j = 0; j < 1520; j++)
        for (int i = 0; i < 2028; i++) {
            size_t q = (size_t)j * 2028 + i;
            double dx = fmax(fmax(i - w.beam_x_px, w.beam_x_px - (i + 1)), 0.0);
            double dy = fmax(fmax(j - w.beam_y_px, w.beam_y_px - (j + 1)), 0.0);
            sum_w += ew[q];
            sum_m += em[q];
            if (dx * dx + dy * dy >= a_px * a_px)
                assert_true(ew[q] == 0.0);
            else if (em[q] > 0.0) {
                lit++;
                check_rel("spot pixel ratio", ew[q] / em[q], exp((m.st_per_mm - w.st_per_mm) * 50.0), 1e-12);
            }
        }
    /* 1e-12 per pixel and 1e-9 for sums over the frame: double rounding of the same exact
     * areas (test_sim.c checks the areas themselves) */
    double p = w.beam_power_e_per_us * w.exposure_us;
    assert_true(lit > 40);
    check_rel("D_ref", sum_w, p * exp(-w.st_per_mm * w.depth_mm), 1e-9);
    check_rel("ln(D_ref / D) = ss Z", log(sum_w / sum_m), m.ss_per_mm * m.depth_mm, 1e-8);
    assert_true(sim_bench_truth_p(bw, 10.0) == 0.0 && sim_bench_phi_e_per_mm_us(bw, 1.0) == 0.0);
    struct sim_ms_stats st;
    assert_int_equal(sim_bench_ms_stats(bw, 0, &st), 0);
    for (uint32_t k = 0; k < st.n_bins; k++)
        assert_true(st.bin_e_per_us[k] == 0.0);
    assert_true(st.order_e_per_us[1] == 0.0 && st.order_e_per_us[2] == 0.0);
    free(ew);
    free(em);
    sim_bench_destroy(bw);
    sim_bench_destroy(bm);
}

/* ---- every stage only when listed ---- */

/* For each effect of issue 3: a scene listing all the others (glass and tilt exclude each
 * other, so each leaves the other out too) runs every listed stage on every frame it applies
 * to and never runs the missing one. Two light-on frames and one dark frame through the
 * camera: light stages run twice, sensor stages three times. */
static void test_every_stage_only_when_listed(void **state)
{
    (void)state;
    static float buf[3 * SMALL_PX];
    const uint32_t light_only = FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(MULTIPLE_SCATTERING) | FX(GLARE) |
                                FX(VIGNETTING) | FX(BEAM_TILT) | FX(GLASS_BOTTOM) | FX(CAMERA_ROTATION) | FX(PRNU) |
                                FX(BAYER);
    for (int skip = SIM_FX_MULTIPLE_SCATTERING; skip < SIM_FX_COUNT; skip++) {
        struct sim_scene s;
        unit_scene(&s, ((1u << SIM_FX_COUNT) - 1u) & ~(1u << skip));
        s.effects &= ~(skip == SIM_FX_BEAM_TILT ? 0u : FX(BEAM_TILT));
        s.beam_tilt_deg = 2.0;
        s.ms_photons = 2000;
        struct rig g;
        rig_open(&g, &s, HAL_PIXFMT_F32);
        assert_int_equal(hal_light_set(&g.light, 1), 0);
        for (int k = 0; k < 2; k++)
            assert_int_equal(hal_camera_capture(&g.cam, buf, sizeof buf, 0, NULL), 0);
        assert_int_equal(hal_light_set(&g.light, 0), 0);
        assert_int_equal(hal_camera_capture(&g.cam, buf, sizeof buf, 0, NULL), 0);
        for (int fx = 0; fx < SIM_FX_COUNT; fx++) {
            uint64_t runs = sim_bench_stage_runs(g.b, (sim_effect)fx);
            uint64_t want = !sim_scene_has(&s, (sim_effect)fx) ? 0 : (light_only >> fx) & 1u ? 2 : 3;
            if (runs != want)
                print_message("without %s: %s ran %llu times, want %llu\n", sim_effect_name((sim_effect)skip),
                              sim_effect_name((sim_effect)fx), (unsigned long long)runs, (unsigned long long)want);
            assert_true(runs == want);
        }
        assert_true(!sim_scene_has(&s, (sim_effect)skip));
        sim_bench_destroy(g.b);
    }
}

/* ---- the scene keys of the effects ---- */
struct bad_case {
    const char *text;
    int line;
    const char *says;
};

static void test_effect_keys_refused(void **state)
{
    (void)state;
    tmp_write("flat_bad.csv", "r_mm,gain\n0,1\n10,0\n");
    tmp_write("flat_bad2.csv", "r_mm,gain\n1,1\n10,0.5\n");
    static const struct bad_case bad[] = {
        {"ms_photons = 0\n", 1, "ms_photons = 0 is out of range"},
        {"ms_photons = 2.5\n", 1, "bad value '2.5' for ms_photons"},
        {"ms_photons = 20000000000\n", 1, "out of range"},
        {"ms_min_order = 0\n", 1, "out of range"},
        {"ms_max_order = 1001\n", 1, "out of range"},
        {"ms_min_order = 3\nms_max_order = 2\n", 2, "ms_min_order 3 above ms_max_order 2"},
        {"ms_bin_mm = 0\n", 1, "out of range"},
        {"glare_fraction = 1.5\n", 1, "out of range"},
        {"glare_core_px = 0\n", 1, "out of range"},
        {"glare_tail_px = -3\n", 1, "out of range"},
        {"glare_tail_power = 1\n", 1, "out of range"},
        {"glare_tail_weight = x\n", 1, "bad value 'x' for glare_tail_weight"},
        {"camera_distance_mm = 0\n", 1, "out of range"},
        {"vignetting_table = missing.csv\n", 1, "cannot open table"},
        {"sensor_seed = -1\n", 1, "bad value"},
        {"fpn_dn = 1001\n", 1, "out of range"},
        {"prnu_sigma = 0.6\n", 1, "out of range"},
        {"hot_fraction = 0.7\n", 1, "out of range"},
        {"hot_pixel_e_per_s = -1\n", 1, "out of range"},
        {"dead_fraction = nan\n", 1, "bad value"},
        {"dark_current_e_per_s = 1e10\n", 1, "out of range"},
        {"bayer_order = RGBG\n", 1, "bad value 'RGBG' for bayer_order"},
        {"bayer_order = rggb\n", 1, "bad value"},
        {"medium_r = hg 2\n", 1, "medium_r out of range"},
        {"medium_b = mie\n", 1, "bad medium_b 'mie'"},
        {"ss_g_per_mm = 1.5\n", 1, "out of range"},
        {"ss_r_per_mm = 0.01\nst_r_per_mm = 0.005\n", 2, "st_r_per_mm 0.005 is below ss_r_per_mm 0.01"},
        {"medium_g = none\nss_g_per_mm = 0.003\n", 2, "ss_g_per_mm 0.003 with medium_g none"},
        {"medium = none\nss_per_mm = 0.004\n", 2, "ss_per_mm 0.004 with medium none"},
        {"beam_power_b_e_per_us = -5\n", 1, "out of range"},
        {"beam_tilt_deg = 20\n", 1, "out of range"},
        {"beam_tilt_azimuth_deg = 400\n", 1, "out of range"},
        {"glass_thickness_mm = 0\n", 1, "out of range"},
        {"glass_index = 3.5\n", 1, "out of range"},
        {"glass_index = 1.2\n", 1, "glass_index 1.2 below medium_index 1.333"},
        {"medium_index = 0.9\n", 1, "out of range"},
        {"camera_rotation_deg = -361\n", 1, "out of range"},
        {"# both\neffects = beam_tilt glass_bottom\n", 2, "beam_tilt with glass_bottom is not modelled"},
        {"effects = multiple_scattering bayer sparkle\n", 1, "unknown effect 'sparkle'"},
        {"effects = glare glare\n", 1, "listed twice"},
        {"\n\nglare_width_px = 3\n", 3, "unknown key 'glare_width_px'"},
    };
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
        struct sim_scene s;
        memset(&s, 0x5a, sizeof s);
        char err[2048] = "", want[64];
        const char *path = tmp_write("t.scene", bad[k].text);
        int rc = sim_scene_load(path, &s, err, sizeof err);
        snprintf(want, sizeof want, "t.scene:%d: ", bad[k].line);
        int ok = (rc == -EINVAL || rc == -ENOENT) && strstr(err, want) && strstr(err, bad[k].says) &&
                 strstr(err, ", expected ");
        if (!ok)
            print_message("case %zu '%s': rc %d, message '%s'\n", k, bad[k].text, rc, err);
        assert_true(ok);
        assert_true(((unsigned char *)&s)[0] == 0x5a);
    }
    /* a flat-field table's own lines */
    static const struct bad_case flat[] = {
        {"flat_bad.csv", 3, "gain = 0, expected a positive value"},
        {"flat_bad2.csv", 2, "expected it to start at 0"},
    };
    for (size_t k = 0; k < 2; k++) {
        char text[128], err[512] = "", want[64];
        snprintf(text, sizeof text, "vignetting_table = %s\n", flat[k].text);
        struct sim_scene s;
        int rc = sim_scene_load(tmp_write("t.scene", text), &s, err, sizeof err);
        snprintf(want, sizeof want, "%s:%d: ", flat[k].text, flat[k].line);
        int ok = rc == -EINVAL && strstr(err, want) && strstr(err, flat[k].says);
        if (!ok)
            print_message("flat case %zu: rc %d, message '%s'\n", k, rc, err);
        assert_true(ok);
    }
    /* every scene file of the effects loads, and lists the effect it is named for */
    static const struct {
        const char *file;
        sim_effect fx;
    } files[] = {
        {"bayer_rggb_12bit", SIM_FX_BAYER},          {"clear_water", SIM_FX_DIRECT_SPOT},
        {"dark_current_hg09_12bit", SIM_FX_DARK_CURRENT}, {"dead_pixels_hg09_12bit", SIM_FX_DEAD_PIXELS},
        {"fixed_pattern_hg09_12bit", SIM_FX_FIXED_PATTERN}, {"glare_clear_water", SIM_FX_GLARE},
        {"glare_hg09_12bit", SIM_FX_GLARE},          {"glass_hg09_12bit", SIM_FX_GLASS_BOTTOM},
        {"hot_pixels_hg09_12bit", SIM_FX_HOT_PIXELS}, {"ms_hg09_moderate", SIM_FX_MULTIPLE_SCATTERING},
        {"ms_hg09_thick", SIM_FX_MULTIPLE_SCATTERING}, {"prnu_hg09_12bit", SIM_FX_PRNU},
        {"rotation_hg09_12bit", SIM_FX_CAMERA_ROTATION}, {"tilt_hg09_12bit", SIM_FX_BEAM_TILT},
        {"vignetting_hg09_12bit", SIM_FX_VIGNETTING},
    };
    for (size_t k = 0; k < sizeof files / sizeof files[0]; k++) {
        char rel[128];
        snprintf(rel, sizeof rel, "tests/scenes/%s.scene", files[k].file);
        struct sim_scene s;
        load_scene(rel, &s);
        assert_true(sim_scene_has(&s, files[k].fx));
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_ms_first_order_matches_exact),
        cmocka_unit_test(test_ms_first_order_render),
        cmocka_unit_test(test_ms_orders_match_quadrature),
        cmocka_unit_test(test_ms_fraction_grows_with_thickness),
        cmocka_unit_test(test_ms_table_medium),
        cmocka_unit_test(test_ms_seeded),
        cmocka_unit_test(test_ms_only_when_listed),
        cmocka_unit_test(test_ms_scene_designs),
        cmocka_unit_test(test_glare_brute_force),
        cmocka_unit_test(test_glare_linear_and_reference),
        cmocka_unit_test(test_vignetting),
        cmocka_unit_test(test_fixed_pattern),
        cmocka_unit_test(test_hot_and_dead_pixels),
        cmocka_unit_test(test_prnu),
        cmocka_unit_test(test_dark_current),
        cmocka_unit_test(test_exposure_and_gain),
        cmocka_unit_test(test_bayer_orders_and_channels),
        cmocka_unit_test(test_bayer_scene_keys),
        cmocka_unit_test(test_beam_tilt),
        cmocka_unit_test(test_glass_bottom),
        cmocka_unit_test(test_camera_rotation),
        cmocka_unit_test(test_clear_water),
        cmocka_unit_test(test_every_stage_only_when_listed),
        cmocka_unit_test(test_effect_keys_refused),
    };
    return cmocka_run_group_tests(tests, setup_tmp, teardown_tmp);
}
