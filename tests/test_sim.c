/* The simulated bench (hal/sim/): its Phi against an independent quadrature, its pixels against
 * brute force, the direct spot, the sensor stages, the HAL devices, and the scene parser. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <errno.h>
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "hal.h"
#include "pc_limits.h"
#include "sim/sim.h"
#include "sim/sim_internal.h" /* the samplers, tested on their own */
#include "testutil.h"

#define W_FULL 2028
#define H_FULL 1520

/* ---- helpers ---- */
static void check_rel(const char *what, double got, double want, double tol)
{
    double err = fabs(got - want) / fabs(want);
    if (!(err <= tol))
        print_message("%s: got %.12g, want %.12g, relative error %.3g > %.3g\n", what, got, want, err, tol);
    assert_true(err <= tol);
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

/* A scene with only the listed effects, 1 e-/us of beam, exposure 1 us: expected_e is e-/us. */
static void unit_scene(struct sim_scene *s, uint32_t effects)
{
    sim_scene_default(s);
    s->ss_per_mm = 0.004;
    s->st_per_mm = 0.0045;
    s->beam_power_e_per_us = 1.0;
    s->exposure_us = 1;
    s->effects = effects;
}

#define FX(x) (1u << SIM_FX_##x)
/* the seven stages of the classic scenes; the effects of issue 3 are tested in test_sim_effects.c */
#define FX_ALL SIM_FX_DEFAULT_MASK

static char tmp_dir[64];

static const char *tmp_write(const char *name, const char *text, size_t len)
{
    const char *path = tu_write_file(tmp_dir, name, text, len);
    assert_non_null(path);
    return path;
}

static int setup_tmp(void **state)
{
    (void)state;
    return tu_mkdtemp(tmp_dir, sizeof tmp_dir, "/tmp/test_sim_XXXXXX");
}

static int teardown_tmp(void **state)
{
    (void)state;
    return tu_rm_rf(tmp_dir);
}

/* ---- Phi against the independent quadrature over the scattering height ---- */
#define GOLDEN_ROWS 400
static void test_phi_golden(void **state)
{
    (void)state;
    static double c[10][GOLDEN_ROWS];
    double *cols[10];
    for (int i = 0; i < 10; i++)
        cols[i] = c[i];
    int n = tu_read_csv(tu_path("tests/golden/sim_phi.csv"), 10, cols, GOLDEN_ROWS);
    assert_true(n >= 300);
    /* Tolerance 1e-8 relative. The golden values agree with themselves to 1e-10 (two angle
     * ladders in gen_sim_phi.py); the simulator's theta quadrature is good to ~1e-13, and its
     * cubic Hermite grid in sqrt(r) to ~3e-10 at g = 0.99 (the narrowest peak tested). 1e-8
     * keeps a 30x margin over that and stays 1000x below the 1e-5 pixel target. */
    const double tol = 1e-8;
    double worst = 0.0;
    struct sim_bench *b = NULL;
    int last = -1;
    for (int i = 0; i < n; i++) {
        int id = (int)c[0][i];
        if (id != last) {
            sim_bench_destroy(b);
            struct sim_scene s;
            unit_scene(&s, FX(SINGLE_SCATTERING));
            s.phase.kind = c[1][i] == 0 ? PC_PHASE_HG : PC_PHASE_TTHG;
            s.phase.g = c[2][i];
            s.phase.g2 = c[3][i];
            s.phase.w = c[4][i];
            s.ss_per_mm = c[5][i];
            s.st_per_mm = c[6][i];
            s.depth_mm = c[7][i];
            b = make_bench(&s);
            last = id;
        }
        double got = sim_bench_phi_e_per_mm_us(b, c[8][i]);
        double err = fabs(got / c[9][i] - 1.0);
        if (err > worst)
            worst = err;
        char what[64];
        snprintf(what, sizeof what, "case %d r %.4g mm", id, c[8][i]);
        check_rel(what, got, c[9][i], tol);
    }
    sim_bench_destroy(b);
    print_message("Phi vs quadrature over h: worst relative error %.2e over %d radii\n", worst, n);
}

/* Phi(0) has a closed form for isotropic scattering without slant loss:
 * (ss e^{-st Z} / 2) Int_0^{pi/2} cos = ss e^{-st Z} / 2. And Phi at r = 0 is finite. */
static void test_phi_closed_form(void **state)
{
    (void)state;
    struct sim_scene s;
    unit_scene(&s, FX(SINGLE_SCATTERING));
    s.phase.g = 0.0;
    struct sim_bench *b = make_bench(&s);
    check_rel("isotropic Phi(0)", sim_bench_phi_e_per_mm_us(b, 0.0), 0.5 * 0.004 * exp(-0.0045 * 50.0), 1e-12);
    assert_true(isnan(sim_bench_phi_e_per_mm_us(b, -1.0)));
    check_rel("truth p iso", sim_bench_truth_p(b, 33.0), 1.0, 1e-15);
    sim_bench_destroy(b);
}

/* ---- pixels against brute force ---- */
/* Int over [0,a] x [0,b] of 1/r, signed by quadrant (for the singular part of the centre pixel) */
static double inv_r_corner(double x, double y)
{
    double a = fabs(x), b = fabs(y);
    if (a == 0.0 || b == 0.0)
        return 0.0;
    double v = a * asinh(b / a) + b * asinh(a / b);
    return ((x < 0) != (y < 0)) ? -v : v;
}

/* Brute force: 256 x 256 midpoint samples of Psi over the pixel. Near the centre (a pixel
 * within 2 px of it) Psi ~ Phi(0) / (2 pi r) is split off and integrated in closed form, and
 * only the bounded rest (Phi(r) - Phi(0)) / (2 pi r) is sampled: plain sampling of 1/r a
 * distance d away errs by ~ h^2 / (24 d), 3e-5 at d = 0.02 px. Elsewhere the midpoint error is
 * (h^2/24) Lap Psi with h = 1/256 px, below 1e-6 relative. */
static double brute_pixel(struct sim_bench *b, int i, int j, double cx, double cy, double pmm)
{
    const int n = 256;
    double x0 = (i - cx) * pmm, y0 = (j - cy) * pmm, h = pmm / n;
    double dx = fmax(fmax(i - cx, cx - (i + 1)), 0.0), dy = fmax(fmax(j - cy, cy - (j + 1)), 0.0);
    int near = dx * dx + dy * dy < 4.0;
    double phi0 = near ? sim_bench_phi_e_per_mm_us(b, 0.0) : 0.0, sum = 0.0;
    for (int q = 0; q < n; q++)
        for (int p = 0; p < n; p++) {
            double x = x0 + (p + 0.5) * h, y = y0 + (q + 0.5) * h, r = sqrt(x * x + y * y);
            sum += (sim_bench_phi_e_per_mm_us(b, r) - phi0) / (2.0 * M_PI * r);
        }
    sum *= h * h;
    if (near) {
        double x1 = x0 + pmm, y1 = y0 + pmm;
        sum += phi0 / (2.0 * M_PI) *
               (inv_r_corner(x1, y1) - inv_r_corner(x0, y1) - inv_r_corner(x1, y0) + inv_r_corner(x0, y0));
    }
    return sum;
}

static void pixels_vs_brute(double g, double cx, double cy)
{
    struct sim_scene s;
    unit_scene(&s, FX(SINGLE_SCATTERING));
    s.phase.g = g;
    s.beam_x_px = cx;
    s.beam_y_px = cy;
    struct sim_bench *b = make_bench(&s);
    size_t npx = (size_t)W_FULL * H_FULL;
    double *e = malloc(npx * sizeof *e);
    assert_non_null(e);
    assert_int_equal(sim_bench_expected_e(b, 1, e, npx), 0);
    int ci = (int)floor(cx), cj = (int)floor(cy);
    /* the centre pixel, its neighbours, and pixels at the edges of every rule (4, 8, 16, 32 px) */
    static const int off[][2] = {{0, 0},  {1, 0},  {-1, 1}, {0, -1}, {2, 2},   {-3, 1},  {4, 0},
                                 {-5, 0}, {0, 8},  {6, -6}, {-9, 3}, {16, 1},  {12, 12}, {-17, -2},
                                 {33, 0}, {-24, 24}, {100, 7}, {-300, 250}, {600, 3}, {-900, -700}};
    double worst_near = 0.0, worst_far = 0.0;
    for (size_t k = 0; k < sizeof off / sizeof off[0]; k++) {
        int i = ci + off[k][0], j = cj + off[k][1];
        double want = brute_pixel(b, i, j, cx, cy, s.pixel_mm);
        double got = e[(size_t)j * W_FULL + (size_t)i];
        double err = fabs(got / want - 1.0);
        double r = hypot(i + 0.5 - cx, j + 0.5 - cy);
        if (r > 3.0 && err > worst_far)
            worst_far = err;
        if (r <= 3.0 && err > worst_near)
            worst_near = err;
        char what[96];
        snprintf(what, sizeof what, "g %.2f pixel (%d, %d), r %.1f px", g, i, j, r);
        /* the 1e-5 target of the renderer, for every pixel; the brute force is good to ~1e-6 */
        check_rel(what, got, want, 1e-5);
    }
    print_message("g %.2f beam (%.1f, %.1f): pixel vs brute force, worst %.2e (r <= 3 px), %.2e (r > 3 px)\n",
                  g, cx, cy, worst_near, worst_far);
    free(e);
    sim_bench_destroy(b);
}

static void test_pixels_brute_force(void **state)
{
    (void)state;
    pixels_vs_brute(0.9, 1014.3, 760.7);
    pixels_vs_brute(0.99, 1014.71, 760.02);
    pixels_vs_brute(0.0, 1001.5, 772.5);
}

/* The beam on a pixel corner: the frame is point-symmetric about it. */
static void test_halo_symmetry(void **state)
{
    (void)state;
    struct sim_scene s;
    unit_scene(&s, FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT));
    s.width_px = 400;
    s.height_px = 300;
    s.beam_x_px = 200;
    s.beam_y_px = 150;
    struct sim_bench *b = make_bench(&s);
    static double e[400 * 300];
    assert_int_equal(sim_bench_expected_e(b, 1, e, 400 * 300), 0);
    double worst = 0.0;
    for (int j = 0; j < 300; j++)
        for (int i = 0; i < 400; i++) {
            double a = e[j * 400 + i], c = e[(299 - j) * 400 + (399 - i)];
            double err = fabs(a - c) / a;
            if (err > worst)
                worst = err;
        }
    assert_true(worst < 1e-12);
    sim_bench_destroy(b);
}

/* Sum over a square centred on the beam = Int_0^{A sqrt 2} Phi(r) frac(r) dr, frac the share
 * of the circle inside the square (1 - (4/pi) acos(A/r) beyond A). */
static void test_flux_conservation(void **state)
{
    (void)state;
    struct sim_scene s;
    unit_scene(&s, FX(SINGLE_SCATTERING));
    struct sim_bench *b = make_bench(&s);
    size_t npx = (size_t)W_FULL * H_FULL;
    double *e = malloc(npx * sizeof *e);
    assert_non_null(e);
    assert_int_equal(sim_bench_expected_e(b, 1, e, npx), 0);
    const int half = 200;
    double sum = 0.0;
    for (int j = 760 - half; j < 760 + half; j++)
        for (int i = 1014 - half; i < 1014 + half; i++)
            sum += e[(size_t)j * W_FULL + (size_t)i];
    /* reference: 8-point Gauss-Legendre on panels graded toward r = 0, then r = A / cos(phi) */
    static const double x8[8] = {-0.9602898564975363, -0.7966664774136267, -0.5255324099163290, -0.1834346424956498,
                                 0.1834346424956498,  0.5255324099163290,  0.7966664774136267,  0.9602898564975363};
    static const double w8[8] = {0.1012285362903763, 0.2223810344533745, 0.3137066458778873, 0.3626837833783620,
                                 0.3626837833783620, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763};
    double a_mm = half * s.pixel_mm, ref = 0.0;
    const int panels = 400;
    for (int k = 0; k < panels; k++) {
        double u0 = (double)k / panels, u1 = (double)(k + 1) / panels;
        double r0 = a_mm * u0 * u0, r1 = a_mm * u1 * u1; /* fine near the forward peak */
        for (int q = 0; q < 8; q++) {
            double r = 0.5 * (r0 + r1) + 0.5 * (r1 - r0) * x8[q];
            ref += 0.5 * (r1 - r0) * w8[q] * sim_bench_phi_e_per_mm_us(b, r);
        }
        double p0 = (M_PI / 4) * k / panels, p1 = (M_PI / 4) * (k + 1) / panels;
        for (int q = 0; q < 8; q++) {
            double ph = 0.5 * (p0 + p1) + 0.5 * (p1 - p0) * x8[q], c = cos(ph);
            double r = a_mm / c, dr = a_mm * sin(ph) / (c * c);
            ref += 0.5 * (p1 - p0) * w8[q] * sim_bench_phi_e_per_mm_us(b, r) * (1.0 - 4.0 * ph / M_PI) * dr;
        }
    }
    print_message("halo flux in a %d px square: pixels %.12g, radial integral %.12g, rel %.2e\n", 2 * half, sum,
                  ref, fabs(sum / ref - 1.0));
    /* each pixel's rule is good to 2e-6; their errors do not add up beyond that */
    check_rel("flux in the square", sum, ref, 2e-6);
    free(e);
    sim_bench_destroy(b);
}

/* ---- direct spot ---- */
/* Area of the disc inside the rectangle by a fine 1-D midpoint rule over x (independent of the
 * simulator's closed form; error ~ h^1.5 at the disc's edge, below 1e-9 here). */
static double disc_rect_numeric(double a, double x0, double x1, double y0, double y1)
{
    const int n = 2000000;
    double lo = x0 > -a ? x0 : -a, hi = x1 < a ? x1 : a, sum = 0.0;
    if (hi <= lo)
        return 0.0;
    double h = (hi - lo) / n;
    for (int k = 0; k < n; k++) {
        double x = lo + (k + 0.5) * h, c = sqrt(a * a - x * x);
        double top = c < y1 ? c : y1, bot = -c > y0 ? -c : y0;
        if (top > bot)
            sum += top - bot;
    }
    return sum * h;
}

static void test_direct_spot(void **state)
{
    (void)state;
    struct sim_scene s;
    unit_scene(&s, FX(DIRECT_SPOT));
    s.beam_x_px = 1014.3;
    s.beam_y_px = 760.7;
    struct sim_bench *b = make_bench(&s);
    size_t npx = (size_t)W_FULL * H_FULL;
    double *e = malloc(npx * sizeof *e);
    assert_non_null(e);
    assert_int_equal(sim_bench_expected_e(b, 1, e, npx), 0);
    double d = exp(-s.st_per_mm * s.depth_mm), sum = 0.0;
    for (size_t i = 0; i < npx; i++)
        sum += e[i];
    check_rel("spot total = P exp(-st Z)", sum, d, 1e-9);
    double a_px = s.beam_radius_mm / s.pixel_mm;
    /* a pixel wholly inside the disc, and two the edge cuts */
    check_rel("inner pixel", e[760 * W_FULL + 1014], d / (M_PI * a_px * a_px), 1e-12);
    static const int edge[][2] = {{1018, 760}, {1012, 757}, {1011, 763}, {1014, 764}};
    for (int k = 0; k < 4; k++) {
        int i = edge[k][0], j = edge[k][1];
        double area = disc_rect_numeric(a_px, i - s.beam_x_px, i + 1 - s.beam_x_px, j - s.beam_y_px, j + 1 - s.beam_y_px);
        assert_true(area > 0.01 && area < 0.99);
        check_rel("edge pixel", e[(size_t)j * W_FULL + (size_t)i], d * area / (M_PI * a_px * a_px), 1e-8);
    }
    sim_bench_destroy(b);
    /* the closed form itself, including discs cut by the rectangle on every side */
    check_rel("disc in a big rectangle", sim_disc_rect_area(2.0, -5, 5, -5, 5), 4.0 * M_PI, 1e-15);
    check_rel("half disc", sim_disc_rect_area(2.0, 0, 5, -5, 5), 2.0 * M_PI, 1e-15);
    check_rel("cut disc", sim_disc_rect_area(2.0, -1.3, 0.4, 0.2, 1.9), disc_rect_numeric(2.0, -1.3, 0.4, 0.2, 1.9), 1e-8);
    assert_true(fabs(sim_disc_rect_area(2.0, 3, 4, 0, 1)) == 0.0);
    free(e);
}

/* ---- samplers ---- */
static void test_poisson_sampler(void **state)
{
    (void)state;
    struct sim_rng r;
    sim_rng_seed(&r, 12345);
    static const double means[] = {0.3, 3.0, 9.99, 10.0, 37.5, 1000.0, 2.5e6};
    const int n = 200000;
    for (size_t m = 0; m < sizeof means / sizeof means[0]; m++) {
        double mu = means[m], s1 = 0.0, s2 = 0.0;
        for (int i = 0; i < n; i++) {
            double k = sim_rng_poisson(&r, mu);
            assert_true(k >= 0.0 && k == floor(k));
            s1 += k;
            s2 += k * k;
        }
        double mean = s1 / n, var = s2 / n - mean * mean;
        /* 6 sigma of the sample mean (sd sqrt(mu/n)) and of the sample variance (~ mu sqrt(2/n)) */
        assert_true(fabs(mean - mu) < 6.0 * sqrt(mu / n));
        assert_true(fabs(var - mu) < 6.0 * mu * sqrt((2.0 + 1.0 / mu) / n));
    }
    /* the distribution itself on both branches: chi-square against the pmf */
    static const double pm[] = {3.0, 15.0};
    for (int m = 0; m < 2; m++) {
        double mu = pm[m];
        static int hist[64];
        memset(hist, 0, sizeof hist);
        for (int i = 0; i < n; i++) {
            int k = (int)sim_rng_poisson(&r, mu);
            hist[k < 63 ? k : 63]++;
        }
        double chi2 = 0.0;
        int dof = 0;
        for (int k = 0; k < 63; k++) {
            double expect = n * exp(-mu + k * log(mu) - lgamma(k + 1.0));
            if (expect < 20.0)
                continue;
            chi2 += (hist[k] - expect) * (hist[k] - expect) / expect;
            dof++;
        }
        /* chi-square with dof ~ 15-25 degrees: mean dof, sd sqrt(2 dof); 6 sd is never reached by chance */
        print_message("poisson mean %.0f: chi2 %.1f over %d bins\n", mu, chi2, dof);
        assert_true(chi2 < dof + 6.0 * sqrt(2.0 * dof));
    }
    assert_true(sim_rng_poisson(&r, 0.0) == 0.0);
    assert_true(sim_rng_poisson(&r, -1.0) == 0.0);
}

static void test_normal_sampler(void **state)
{
    (void)state;
    struct sim_rng r;
    sim_rng_seed(&r, 99);
    const int n = 400000;
    double s1 = 0.0, s2 = 0.0, s4 = 0.0;
    for (int i = 0; i < n; i++) {
        double z = sim_rng_normal(&r);
        s1 += z;
        s2 += z * z;
        s4 += z * z * z * z;
    }
    assert_true(fabs(s1 / n) < 6.0 / sqrt(n));
    assert_true(fabs(s2 / n - 1.0) < 6.0 * sqrt(2.0 / n));
    assert_true(fabs(s4 / n - 3.0) < 6.0 * sqrt(96.0 / n));
    /* seeding is reproducible, and different seeds differ */
    struct sim_rng a, b, c;
    sim_rng_seed(&a, 7);
    sim_rng_seed(&b, 7);
    sim_rng_seed(&c, 8);
    int same = 1, diff = 0;
    for (int i = 0; i < 100; i++) {
        uint64_t x = sim_rng_next(&a), y = sim_rng_next(&b), z = sim_rng_next(&c);
        same &= x == y;
        diff |= x != z;
    }
    assert_true(same && diff);
}

/* ---- the camera, light and clock ---- */
struct rig {
    struct sim_bench *b;
    struct hal_camera cam;
    struct hal_light light;
    struct hal_clock clk;
};

static void rig_open(struct rig *g, const struct sim_scene *s)
{
    g->b = make_bench(s);
    assert_int_equal(sim_camera_init(&g->cam, g->b), 0);
    assert_int_equal(sim_light_init(&g->light, g->b), 0);
    assert_int_equal(sim_clock_init(&g->clk, g->b), 0);
}

/* A small 12-bit sensor with every effect: fast to render. */
static void small_scene(struct sim_scene *s)
{
    sim_scene_default(s);
    s->width_px = 256;
    s->height_px = 192;
    s->beam_x_px = 128.4;
    s->beam_y_px = 95.3;
    s->ss_per_mm = 0.004;
    s->st_per_mm = 0.0045;
}

#define SMALL_PX (256 * 192)

static void test_determinism(void **state)
{
    (void)state;
    static uint16_t f[4][SMALL_PX], d[2][SMALL_PX];
    struct sim_scene s;
    small_scene(&s);
    s.seed = 42;
    for (int run = 0; run < 2; run++) {
        struct rig g;
        rig_open(&g, &s);
        assert_int_equal(hal_camera_configure(&g.cam, 256, 192, HAL_PIXFMT_MONO16), 0);
        assert_int_equal(hal_light_set(&g.light, 1), 0);
        assert_int_equal(hal_camera_capture(&g.cam, f[2 * run], sizeof f[0], 0, NULL), 0);
        assert_int_equal(hal_camera_capture(&g.cam, f[2 * run + 1], sizeof f[0], 0, NULL), 0);
        assert_int_equal(hal_light_set(&g.light, 0), 0);
        assert_int_equal(hal_camera_capture(&g.cam, d[run], sizeof d[0], 0, NULL), 0);
        if (run == 1) {
            /* set_seed restarts the stream: the first frame again */
            static uint16_t again[SMALL_PX];
            sim_bench_set_seed(g.b, 42);
            assert_int_equal(hal_light_set(&g.light, 1), 0);
            assert_int_equal(hal_camera_capture(&g.cam, again, sizeof again, 0, NULL), 0);
            assert_memory_equal(again, f[0], sizeof again);
            /* a different seed differs */
            sim_bench_set_seed(g.b, 43);
            assert_int_equal(hal_camera_capture(&g.cam, again, sizeof again, 0, NULL), 0);
            assert_memory_not_equal(again, f[0], sizeof again);
        }
        sim_bench_destroy(g.b);
    }
    /* fresh benches, same scene and seed: bit for bit */
    assert_memory_equal(f[0], f[2], sizeof f[0]);
    assert_memory_equal(f[1], f[3], sizeof f[0]);
    assert_memory_equal(d[0], d[1], sizeof d[0]);
    /* each capture continues the stream */
    assert_memory_not_equal(f[0], f[1], sizeof f[0]);
}

static void test_stage_runs(void **state)
{
    (void)state;
    static float frame[SMALL_PX];
    for (int skip = 0; skip < SIM_FX_MULTIPLE_SCATTERING; skip++) {
        struct sim_scene s;
        small_scene(&s);
        s.effects = FX_ALL & ~(1u << skip);
        struct rig g;
        rig_open(&g, &s);
        assert_int_equal(hal_camera_configure(&g.cam, 256, 192, HAL_PIXFMT_F32), 0);
        assert_int_equal(hal_light_set(&g.light, 1), 0);
        for (int k = 0; k < 2; k++)
            assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, NULL), 0);
        assert_int_equal(hal_light_set(&g.light, 0), 0);
        assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, NULL), 0);
        for (int fx = 0; fx < SIM_FX_COUNT; fx++) {
            uint64_t runs = sim_bench_stage_runs(g.b, (sim_effect)fx);
            int optics = fx == SIM_FX_SINGLE_SCATTERING || fx == SIM_FX_DIRECT_SPOT;
            /* the dark frame has no optics; the stages not listed never run */
            uint64_t want = fx == skip || fx >= SIM_FX_MULTIPLE_SCATTERING ? 0 : optics ? 2 : 3;
            if (runs != want)
                print_message("without %s: %s ran %llu times, want %llu\n", sim_effect_name((sim_effect)skip),
                              sim_effect_name((sim_effect)fx), (unsigned long long)runs, (unsigned long long)want);
            assert_true(runs == want);
        }
        sim_bench_destroy(g.b);
    }
}

/* Noise-free F32: each sample is gain * expected electrons + black, exactly; exposure scales
 * electrons, analogue gain scales DN only. */
static void test_stages_exact(void **state)
{
    (void)state;
    static float frame[SMALL_PX];
    static double e[SMALL_PX];
    struct sim_scene s;
    small_scene(&s);
    s.effects = FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(BLACK_LEVEL);
    s.gain_dn_per_e = 0.37;
    struct rig g;
    rig_open(&g, &s);
    assert_int_equal(hal_camera_configure(&g.cam, 256, 192, HAL_PIXFMT_MONO16), -EINVAL); /* not whole DN */
    assert_int_equal(hal_camera_configure(&g.cam, 256, 192, HAL_PIXFMT_F32), 0);
    assert_int_equal(hal_light_set(&g.light, 1), 0);
    struct hal_frame_info info;
    for (int step = 0; step < 3; step++) {
        uint32_t t = step == 0 ? 1000 : 2500;
        double gain = step == 2 ? 3.5 : 1.0;
        assert_int_equal(hal_camera_set_exposure_us(&g.cam, t), 0);
        assert_int_equal(hal_camera_set_gain(&g.cam, gain), 0);
        assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, &info), 0);
        assert_int_equal(sim_bench_expected_e(g.b, 1, e, SMALL_PX), 0);
        for (int i = 0; i < SMALL_PX; i++)
            assert_true(frame[i] == (float)(e[i] * (0.37 * gain) + 256.0));
        assert_true(info.exposure_us == t && info.analogue_gain == gain);
        assert_true(info.saturation_dn > 1e20); /* no clipping listed */
        assert_true(info.black_level_dn == 256.0);
        assert_true(info.format == HAL_PIXFMT_F32 && info.width == 256 && info.height == 192 && info.stride == 256);
    }
    /* electrons scale with exposure, not with gain */
    static double e1[SMALL_PX];
    assert_int_equal(hal_camera_set_exposure_us(&g.cam, 1000), 0);
    assert_int_equal(sim_bench_expected_e(g.b, 1, e1, SMALL_PX), 0);
    for (int i = 0; i < SMALL_PX; i += 97)
        check_rel("e(2500 us) / e(1000 us)", e[i] / e1[i], 2.5, 1e-14);
    /* light off: the black level alone */
    assert_int_equal(hal_light_set(&g.light, 0), 0);
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, NULL), 0);
    for (int i = 0; i < SMALL_PX; i++)
        assert_true(frame[i] == 256.0f);
    assert_int_equal(sim_bench_expected_e(g.b, 0, e, SMALL_PX), 0);
    for (int i = 0; i < SMALL_PX; i++)
        assert_true(e[i] == 0.0);
    sim_bench_destroy(g.b);
}

/* The dark frame of the realistic sensor: black level plus read noise, whole DN. */
static void test_dark_statistics(void **state)
{
    (void)state;
    static uint16_t frame[SMALL_PX];
    struct sim_scene s;
    small_scene(&s);
    struct rig g;
    rig_open(&g, &s);
    assert_int_equal(hal_camera_configure(&g.cam, 256, 192, HAL_PIXFMT_MONO16), 0);
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, NULL), 0); /* light starts off */
    double s1 = 0.0, s2 = 0.0;
    for (int i = 0; i < SMALL_PX; i++) {
        s1 += frame[i];
        s2 += (double)frame[i] * frame[i];
    }
    double mean = s1 / SMALL_PX, var = s2 / SMALL_PX - mean * mean;
    double want_var = 2.5 * 2.5 + 1.0 / 12.0; /* read noise and rounding */
    assert_true(fabs(mean - 256.0) < 6.0 * sqrt(want_var / SMALL_PX));
    assert_true(fabs(var - want_var) < 6.0 * want_var * sqrt(2.0 / SMALL_PX));
    sim_bench_destroy(g.b);
}

/* Shot noise through the camera: over many pixels of one frame, (frame - expected) / sqrt(expected)
 * has unit variance. */
static void test_shot_noise_frame(void **state)
{
    (void)state;
    static float frame[SMALL_PX];
    static double e[SMALL_PX];
    struct sim_scene s;
    small_scene(&s);
    s.effects = FX(SINGLE_SCATTERING) | FX(SHOT_NOISE);
    struct rig g;
    rig_open(&g, &s);
    assert_int_equal(hal_camera_configure(&g.cam, 256, 192, HAL_PIXFMT_F32), 0);
    assert_int_equal(hal_light_set(&g.light, 1), 0);
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, NULL), 0);
    assert_int_equal(sim_bench_expected_e(g.b, 1, e, SMALL_PX), 0);
    double s2 = 0.0;
    int n = 0;
    for (int i = 0; i < SMALL_PX; i++) {
        assert_true(frame[i] == floorf(frame[i])); /* whole electrons at 1 DN/e- */
        if (e[i] > 20.0) {
            double z = (frame[i] - e[i]) / sqrt(e[i]);
            s2 += z * z;
            n++;
        }
    }
    assert_true(n > 10000);
    assert_true(fabs(s2 / n - 1.0) < 6.0 * sqrt(2.0 / n));
    sim_bench_destroy(g.b);
}

static void test_camera_errors(void **state)
{
    (void)state;
    static uint16_t frame[SMALL_PX];
    struct sim_scene s;
    small_scene(&s);
    s.effects &= ~FX(CLIPPING);
    struct rig g;
    rig_open(&g, &s);
    struct hal_camera_info ci;
    assert_int_equal(hal_camera_get_info(&g.cam, &ci), 0);
    assert_true(ci.max_width == 256 && ci.max_height == 192 && ci.bit_depth == 12 && ci.black_level_dn == 256.0);
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, NULL), -EINVAL); /* not configured */
    assert_int_equal(hal_camera_configure(&g.cam, 256, 192, HAL_PIXFMT_MONO16), -EINVAL); /* no clipping */
    assert_int_equal(hal_camera_configure(&g.cam, 255, 192, HAL_PIXFMT_F32), -EINVAL);
    assert_int_equal(hal_camera_configure(&g.cam, 256, 193, HAL_PIXFMT_F32), -EINVAL);
    assert_int_equal(hal_camera_configure(&g.cam, 256, 192, (hal_pixfmt)7), -EINVAL);
    assert_int_equal(hal_camera_set_exposure_us(&g.cam, PC_EXPOSURE_US_MIN - 1), -EINVAL);
    assert_int_equal(hal_camera_set_exposure_us(&g.cam, PC_EXPOSURE_US_MAX + 1), -EINVAL);
    assert_int_equal(hal_camera_set_exposure_us(&g.cam, PC_EXPOSURE_US_MIN), 0);
    assert_int_equal(hal_camera_set_exposure_us(&g.cam, PC_EXPOSURE_US_MAX), 0);
    assert_int_equal(hal_camera_set_gain(&g.cam, nextafter(PC_ANALOGUE_GAIN_MIN, 0)), -EINVAL);
    assert_int_equal(hal_camera_set_gain(&g.cam, nextafter(PC_ANALOGUE_GAIN_MAX, INFINITY)), -EINVAL);
    assert_int_equal(hal_camera_set_gain(&g.cam, NAN), -EINVAL);
    assert_int_equal(hal_camera_set_gain(&g.cam, PC_ANALOGUE_GAIN_MIN), 0);
    assert_int_equal(hal_camera_set_gain(&g.cam, PC_ANALOGUE_GAIN_MAX), 0); /* as a board allows */
    sim_bench_destroy(g.b);

    small_scene(&s);
    rig_open(&g, &s);
    assert_int_equal(hal_camera_configure(&g.cam, 256, 192, HAL_PIXFMT_MONO16), 0);
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame - 1, 0, NULL), -ENOSPC);
    assert_int_equal(hal_camera_capture(&g.cam, NULL, sizeof frame, 0, NULL), -EINVAL);
    struct hal_frame_info info;
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, &info), 0);
    assert_true(info.saturation_dn == 4095.0 && info.format == HAL_PIXFMT_MONO16 && info.sequence == 0);
    /* fault injection: the next capture fails and changes nothing, the one after succeeds */
    uint64_t t0, t1;
    assert_int_equal(hal_clock_now_ns(&g.clk, &t0), 0);
    sim_bench_fail_next_capture(g.b, -EIO);
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, &info), -EIO);
    assert_int_equal(hal_clock_now_ns(&g.clk, &t1), 0);
    assert_true(t1 == t0);
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, &info), 0);
    assert_true(info.sequence == 1);
    sim_bench_fail_next_capture(g.b, EBUSY); /* positive is taken as -EBUSY */
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, &info), -EBUSY);
    sim_bench_fail_next_capture(g.b, -EIO);
    sim_bench_fail_next_capture(g.b, 0); /* cancelled */
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, &info), 0);
    /* closing unconfigures */
    hal_camera_close(&g.cam);
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 0, &info), -EINVAL);
    sim_bench_destroy(g.b);
}

static void test_clock_and_light(void **state)
{
    (void)state;
    static uint16_t frame[SMALL_PX];
    struct sim_scene s;
    small_scene(&s);
    struct rig g;
    rig_open(&g, &s);
    uint64_t now;
    assert_int_equal(hal_clock_now_ns(&g.clk, &now), 0);
    assert_true(now == 0);
    assert_int_equal(hal_clock_sleep_us(&g.clk, 1500), 0);
    assert_int_equal(hal_clock_now_ns(&g.clk, &now), 0);
    assert_true(now == 1500000u);
    assert_int_equal(hal_camera_configure(&g.cam, 256, 192, HAL_PIXFMT_MONO16), 0);
    assert_int_equal(hal_camera_set_exposure_us(&g.cam, 20000), 0);
    struct hal_frame_info info;
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 100, &info), 0);
    assert_true(info.timestamp_ns == 1500000u);
    assert_int_equal(hal_clock_now_ns(&g.clk, &now), 0);
    assert_true(now == 21500000u);
    /* an exposure longer than the timeout never arrives */
    assert_int_equal(hal_camera_capture(&g.cam, frame, sizeof frame, 5, &info), -ETIMEDOUT);
    assert_int_equal(hal_clock_now_ns(&g.clk, &now), 0);
    assert_true(now == 26500000u);
    assert_int_equal(hal_clock_sleep_us(&g.clk, UINT64_MAX), -EINVAL);
    /* the light */
    int on = -1;
    assert_int_equal(hal_light_get(&g.light, &on), 0);
    assert_int_equal(on, 0);
    assert_int_equal(hal_light_set(&g.light, 1), 0);
    assert_int_equal(hal_light_get(&g.light, &on), 0);
    assert_int_equal(on, 1);
    hal_light_close(&g.light);
    assert_int_equal(hal_light_get(&g.light, &on), 0);
    assert_int_equal(on, 0);
    assert_int_equal(hal_light_get(&g.light, NULL), -EINVAL);
    sim_bench_destroy(g.b);
    assert_int_equal(sim_camera_init(NULL, NULL), -EINVAL);
    assert_int_equal(sim_light_init(&g.light, NULL), -EINVAL);
}

static void test_system_clock_and_formats(void **state)
{
    (void)state;
    struct hal_clock clk;
    assert_int_equal(hal_system_clock_init(&clk), 0);
    uint64_t a, b;
    assert_int_equal(hal_clock_now_ns(&clk, &a), 0);
    assert_int_equal(hal_clock_sleep_us(&clk, 200), 0);
    assert_int_equal(hal_clock_now_ns(&clk, &b), 0);
    assert_true(b >= a + 200000u); /* a monotonic clock after a 200 us sleep: not a timing bound */
    assert_int_equal(hal_system_clock_init(NULL), -EINVAL);
    assert_int_equal(hal_pixfmt_bytes(HAL_PIXFMT_MONO16), 2);
    assert_int_equal(hal_pixfmt_bytes(HAL_PIXFMT_F32), 4);
    assert_int_equal(hal_pixfmt_bytes((hal_pixfmt)0), 0);
}

/* An ideal scene through the camera: no noise, so the frame is the rounded expected DN. */
static void test_ideal_scene_frame(void **state)
{
    (void)state;
    struct sim_scene s;
    char err[256];
    int rc = sim_scene_load(tu_path("tests/scenes/hg09_ideal.scene"), &s, err, sizeof err);
    if (rc)
        print_message("%s\n", err);
    assert_int_equal(rc, 0);
    struct rig g;
    rig_open(&g, &s);
    size_t npx = (size_t)W_FULL * H_FULL;
    uint16_t *frame = malloc(npx * sizeof *frame);
    double *e = malloc(npx * sizeof *e);
    assert_true(frame && e);
    assert_int_equal(hal_camera_configure(&g.cam, W_FULL, H_FULL, HAL_PIXFMT_MONO16), 0);
    assert_int_equal(hal_light_set(&g.light, 1), 0);
    assert_int_equal(hal_camera_capture(&g.cam, frame, npx * 2, 0, NULL), 0);
    assert_int_equal(sim_bench_expected_e(g.b, 1, e, npx), 0);
    for (size_t i = 0; i < npx; i++) {
        double want = floor(e[i] + 0.5);
        assert_true(frame[i] == (want > 65535.0 ? 65535.0 : want));
    }
    assert_true(frame[760 * W_FULL + 1014] == 65535); /* the spot saturates */
    /* about 40000 DN 23 px out (this pixel's centre is 23.5 px out: 10 %) */
    assert_in_range(frame[760 * W_FULL + 1014 + 23], 36000, 44000);
    free(frame);
    free(e);
    sim_bench_destroy(g.b);
}

/* ---- scene files ---- */
struct scene_design {
    const char *name;
    double power_e_per_us;
    double target_e;  /* halo at target_r_mm, e- per pixel */
    double target_r_mm;
    int twelve_bit;
};

static void test_scene_files(void **state)
{
    (void)state;
    const double r20 = 50.0 * tan(20.0 * M_PI / 180.0);
    static const struct scene_design d[] = {
        {"hg06_ideal", 1.738e7, 40000, 1.15, 0},     {"hg08_ideal", 8.427e6, 40000, 1.15, 0},
        {"hg09_ideal", 4.671e6, 40000, 1.15, 0},     {"hg097_ideal", 2.742e6, 40000, 1.15, 0},
        {"tthg_ideal", 3.416e6, 40000, 1.15, 0},     {"hg06_12bit", 1.304e6, 3000, 1.15, 1},
        {"hg08_12bit", 6.321e5, 3000, 1.15, 1},      {"hg09_12bit", 3.503e5, 3000, 1.15, 1},
        {"hg097_12bit", 2.057e5, 3000, 1.15, 1},     {"tthg_12bit", 2.562e5, 3000, 1.15, 1},
        {"offcenter_hg09_12bit", 3.503e5, 3000, 1.15, 1}, {"hg099_12bit", 3.251e5, 3000, 1.15, 1},
        {"iso_12bit", 5.566e6, 3000, 1.15, 1},       {"milk_hg09", 3.503e5, 3000, 1.15, 1},
        {"lowsnr_hg09", 1.31e5, 3.0658, 0.0, 1},     {"dark_only", 0.0, 0.0, 1.15, 1},
    };
    for (size_t k = 0; k < sizeof d / sizeof d[0]; k++) {
        char path[128], err[256];
        snprintf(path, sizeof path, "tests/scenes/%s.scene", d[k].name);
        struct sim_scene s;
        int rc = sim_scene_load(tu_path(path), &s, err, sizeof err);
        if (rc)
            print_message("%s\n", err);
        assert_int_equal(rc, 0);
        assert_true(s.width_px == W_FULL && s.height_px == H_FULL && s.depth_mm == 50.0 && s.pixel_mm == 0.05);
        assert_true(s.beam_radius_mm == 0.2 && s.ss_per_mm == 0.004 && s.st_per_mm == 0.0045);
        assert_true(s.beam_power_e_per_us == d[k].power_e_per_us);
        assert_true(s.bit_depth == (d[k].twelve_bit ? 12u : 16u));
        uint32_t want_fx = d[k].twelve_bit ? FX_ALL
                                           : FX(SINGLE_SCATTERING) | FX(DIRECT_SPOT) | FX(QUANTISATION) | FX(CLIPPING);
        assert_true(s.effects == want_fx);
        if (d[k].power_e_per_us == 0.0)
            continue;
        struct sim_bench *b = make_bench(&s);
        double r = d[k].target_r_mm > 0 ? d[k].target_r_mm : r20;
        double halo = s.exposure_us * sim_bench_phi_e_per_mm_us(b, r) / (2.0 * M_PI * r) * s.pixel_mm * s.pixel_mm;
        char what[96];
        snprintf(what, sizeof what, "%s halo design", d[k].name);
        check_rel(what, halo, d[k].target_e, 2e-3); /* the power is rounded to 4 digits */
        double spot_px = s.exposure_us * s.beam_power_e_per_us * exp(-s.st_per_mm * s.depth_mm) /
                         (M_PI * pow(s.beam_radius_mm / s.pixel_mm, 2.0));
        assert_true(spot_px * s.gain_dn_per_e > 100.0 * (ldexp(1.0, (int)s.bit_depth) - 1.0));
        sim_bench_destroy(b);
    }
    struct sim_scene s;
    char err[256];
    assert_int_equal(sim_scene_load(tu_path("tests/scenes/milk_hg09.scene"), &s, err, sizeof err), 0);
    assert_true(s.beam_x_px == 1001.3 && s.beam_y_px == 772.6);
    assert_int_equal(sim_scene_load(tu_path("tests/scenes/offcenter_hg09_12bit.scene"), &s, err, sizeof err), 0);
    assert_true(s.beam_x_px == 430.7 && s.beam_y_px == 1190.2);
    assert_int_equal(sim_scene_load(tu_path("tests/scenes/tthg_12bit.scene"), &s, err, sizeof err), 0);
    assert_true(s.phase.kind == PC_PHASE_TTHG && s.phase.g == 0.95 && s.phase.g2 == -0.3 && s.phase.w == 0.9);
}

static int load_text(const char *text, struct sim_scene *s, char *err, size_t n)
{
    const char *p = tmp_write("t.scene", text, strlen(text));
    return sim_scene_load(p, s, err, n);
}

static void test_scene_defaults(void **state)
{
    (void)state;
    struct sim_scene s, d;
    char err[256];
    sim_scene_default(&d);
    assert_int_equal(load_text("", &s, err, sizeof err), 0);
    assert_memory_equal(&s, &d, sizeof s);
    assert_int_equal(load_text("# only comments\n\n   \t\n", &s, err, sizeof err), 0);
    /* st follows ss, the beam follows the sensor, comments after values, CRLF, spaces */
    assert_int_equal(load_text("ss_per_mm = 0.006\r\n  sensor_width_px=100 # px\nsensor_height_px = 81\n"
                               "medium =   tthg  0.8 -0.2   0.7  \neffects = none\nseed = 18446744073709551615\n",
                               &s, err, sizeof err),
                     0);
    assert_true(s.st_per_mm == 0.006 && s.beam_x_px == 50.0 && s.beam_y_px == 40.5);
    assert_true(s.phase.kind == PC_PHASE_TTHG && s.phase.g == 0.8 && s.phase.g2 == -0.2 && s.phase.w == 0.7);
    assert_true(s.effects == 0 && s.seed == UINT64_MAX);
    assert_int_equal(load_text("medium = hg -0.9999\n", &s, err, sizeof err), 0);
    assert_int_equal(load_text("effects = clipping single_scattering\n", &s, err, sizeof err), 0);
    assert_true(s.effects == (FX(CLIPPING) | FX(SINGLE_SCATTERING)));
    assert_true(sim_scene_has(&s, SIM_FX_CLIPPING) && !sim_scene_has(&s, SIM_FX_SHOT_NOISE));
    assert_string_equal(sim_effect_name(SIM_FX_QUANTISATION), "quantisation");
    assert_string_equal(sim_effect_name(SIM_FX_COUNT), "unknown");
}

struct bad_case {
    const char *text;
    int line;
    const char *says;
};

/* The keys a board or the pipeline bounds too, at the edges of pc_limits.h. */
static void test_scene_range_edges(void **state)
{
    (void)state;
    struct { const char *key; double lo, hi; int lo_open, whole; } k[] = {
        {"depth_mm", PC_DEPTH_MM_MIN_EXCL, PC_DEPTH_MM_MAX, 1, 0},
        {"pixel_mm", PC_PIXEL_MM_MIN_EXCL, PC_PIXEL_MM_MAX, 1, 0},
        {"analogue_gain", PC_ANALOGUE_GAIN_MIN, PC_ANALOGUE_GAIN_MAX, 0, 0},
        {"gain_dn_per_e", PC_GAIN_DN_PER_E_MIN_EXCL, PC_GAIN_DN_PER_E_MAX, 1, 0},
        {"exposure_us", PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX, 0, 1},
        {"bit_depth", PC_BIT_DEPTH_MIN, PC_BIT_DEPTH_MAX, 0, 1},
        {"sensor_width_px", PC_SENSOR_PX_MIN, PC_SENSOR_PX_MAX, 0, 1},
        {"sensor_height_px", PC_SENSOR_PX_MIN, PC_SENSOR_PX_MAX, 0, 1},
        {"st_per_mm", 0.004, PC_ST_PER_MM_MAX, 0, 0}, /* from ss_per_mm */
    };
    struct sim_scene s;
    char err[512], text[128];
    for (size_t i = 0; i < sizeof k / sizeof k[0]; i++) {
        double in[2] = {k[i].lo_open ? DBL_MIN : k[i].lo, k[i].hi};
        double out[2] = {k[i].whole ? k[i].lo - 1 : k[i].lo_open ? k[i].lo : nextafter(k[i].lo, -INFINITY),
                         k[i].whole ? k[i].hi + 1 : nextafter(k[i].hi, INFINITY)};
        for (int e = 0; e < 4; e++) {
            /* black level 0 fits 8 bits */
            snprintf(text, sizeof text, "black_level_dn = 0\n%s = %.17g\n", k[i].key, e < 2 ? in[e] : out[e - 2]);
            err[0] = '\0';
            int rc = load_text(text, &s, err, sizeof err);
            if (e < 2 ? rc != 0 : rc != -EINVAL || !strstr(err, k[i].key) || !strstr(err, "expected"))
                fail_msg("'%s': got %d '%s'", text, rc, err);
        }
    }
}

static void test_scene_errors(void **state)
{
    (void)state;
    static const struct bad_case bad[] = {
        {"depth_mm = 50\nfoo = 1\n", 2, "unknown key 'foo'"},
        {"depth_mm = 50\n\ndepth_mm = 40\n", 3, "depth_mm repeated (first on line 1)"},
        {"# x\ndepth_mm 50\n", 2, "no '='"},
        {"= 5\n", 1, "no key"},
        {"depth_mm =\n", 1, "depth_mm has no value"},
        {"depth_mm = abc\n", 1, "bad value 'abc' for depth_mm"},
        {"depth_mm = 50 mm\n", 1, "bad value"},
        {"depth_mm = -1\n", 1, "out of range"},
        {"depth_mm = 0\n", 1, "out of range"},
        {"depth_mm = nan\n", 1, "bad value"},
        {"depth_mm = inf\n", 1, "bad value"},
        {"depth_mm = 1e400\n", 1, "bad value"},
        {"pixel_mm = 101\n", 1, "out of range"},
        {"ss_per_mm = 0.01\nst_per_mm = 0.005\n", 2, "st_per_mm 0.005 is below ss_per_mm 0.01"},
        {"st_per_mm = 0.001\n", 1, "below ss_per_mm"},
        {"medium = hg 1.0\n", 1, "medium out of range"},
        {"medium = hg -1\n", 1, "medium out of range"},
        {"medium = hg 0.99995\n", 1, "medium out of range"},
        {"medium = hg\n", 1, "bad medium"},
        {"medium = hg 0.5 0.2\n", 1, "bad medium"},
        {"medium = tthg 0.9 0.1\n", 1, "bad medium"},
        {"medium = tthg 0.9 0.1 1.5\n", 1, "medium out of range"},
        {"medium = mie 3\n", 1, "bad medium 'mie'"},
        {"medium = table\n", 1, "bad medium"},
        {"medium = table nothere.csv\n", 1, "cannot open table"},
        {"sensor_width_px = 12.5\n", 1, "bad value"},
        {"sensor_width_px = -5\n", 1, "bad value"},
        {"sensor_width_px = 0\n", 1, "out of range"},
        {"sensor_width_px = 16385\n", 1, "out of range"},
        {"sensor_width_px = 16384\nsensor_height_px = 16384\n", 2, "too large"},
        {"exposure_us = 60000001\n", 1, "out of range"},
        {"exposure_us = 1e3\n", 1, "bad value"},
        {"analogue_gain = 0.5\n", 1, "out of range"},
        {"gain_dn_per_e = 0\n", 1, "out of range"},
        {"bit_depth = 17\n", 1, "out of range"},
        {"bit_depth = 8\n", 1, "black_level_dn 256 does not fit bit_depth 8"},
        {"bit_depth = 10\nblack_level_dn = 1024\n", 2, "does not fit"},
        {"seed = 18446744073709551616\n", 1, "bad value"},
        {"seed = 0x10\n", 1, "bad value"},
        {"seed = +1\n", 1, "bad value"},
        {"beam_x_px = 5000\n", 1, "beam_x_px 5000 is too far off the sensor"},
        {"beam_y_px = -2000\n", 1, "beam_y_px -2000 is too far off the sensor"},
        {"sensor_height_px = 100\nbeam_y_px = 250.5\n", 2, "too far off the sensor"},
        {"beam_radius_mm = 0\n", 1, "out of range"},
        {"beam_power_e_per_us = -1\n", 1, "out of range"},
        {"read_noise_e = 1001\n", 1, "out of range"},
        {"effects = single_scattering single_scattering\n", 1, "listed twice"},
        {"effects = sparkle\n", 1, "unknown effect 'sparkle'"},
        {"effects = none clipping\n", 1, "'none' with other effects"},
        {"Depth_mm = 5\n", 1, "unknown key"},
    };
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
        struct sim_scene s;
        memset(&s, 0x5a, sizeof s);
        char err[512] = "", want[64];
        int rc = load_text(bad[k].text, &s, err, sizeof err);
        snprintf(want, sizeof want, "t.scene:%d: ", bad[k].line);
        int ok = (rc == -EINVAL || rc == -ENOENT) && strstr(err, want) && strstr(err, bad[k].says) &&
                 strstr(err, ", expected ");
        if (!ok)
            print_message("case %zu '%s': rc %d, message '%s'\n", k, bad[k].text, rc, err);
        assert_true(ok);
        assert_true(((unsigned char *)&s)[0] == 0x5a); /* the output is untouched on error */
    }
    char err[256];
    struct sim_scene s;
    assert_int_equal(sim_scene_load("/nonexistent/x.scene", &s, err, sizeof err), -ENOENT);
    assert_non_null(strstr(err, "/nonexistent/x.scene:0: cannot open"));
    assert_int_equal(sim_scene_load(tmp_dir, &s, err, sizeof err), -EISDIR);
    assert_int_equal(sim_scene_load(NULL, &s, err, sizeof err), -EINVAL);
    assert_int_equal(sim_scene_load("x", NULL, NULL, 0), -EINVAL);
    /* a NUL byte */
    const char *p = tmp_write("nul.scene", "depth_mm = 5\0 0\n", 16);
    assert_int_equal(sim_scene_load(p, &s, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "nul.scene:1: NUL byte"));
    /* a scene built in code is checked by sim_bench_create */
    struct sim_bench *b = (struct sim_bench *)(void *)err; /* must come back NULL */
    sim_scene_default(&s);
    s.st_per_mm = 0.001;
    assert_int_equal(sim_bench_create(&s, &b, err, sizeof err), -EINVAL);
    assert_null(b);
    assert_non_null(strstr(err, "st_per_mm"));
    sim_scene_default(&s);
    s.phase.g = 1.5;
    assert_int_equal(sim_bench_create(&s, &b, err, sizeof err), -EINVAL);
    sim_scene_default(&s);
    s.effects = 1u << SIM_FX_COUNT;
    assert_int_equal(sim_bench_create(&s, &b, err, sizeof err), -EINVAL);
    sim_scene_default(&s);
    s.depth_mm = NAN;
    assert_int_equal(sim_bench_create(&s, &b, err, sizeof err), -EINVAL);
}

/* ---- table media ---- */
static void test_table_medium(void **state)
{
    (void)state;
    /* HG 0.7 sampled every 0.25 degrees, scaled by 3.7: loading must normalise it back */
    static char csv[64 * 1024];
    size_t n = (size_t)snprintf(csv, sizeof csv, "# HG 0.7\ntheta_deg, p\n");
    for (int k = 0; k <= 720; k++) {
        double th = k * 0.25;
        n += (size_t)snprintf(csv + n, sizeof csv - n, "%.2f,%.17g\n", th, 3.7 * pc_hg(0.7, cos(th * M_PI / 180.0)));
    }
    tmp_write("hg07.csv", csv, n);
    struct sim_scene s, h;
    char err[256];
    int rc = load_text("medium = table hg07.csv\nss_per_mm = 0.004\nst_per_mm = 0.0045\n", &s, err, sizeof err);
    if (rc)
        print_message("%s\n", err);
    assert_int_equal(rc, 0);
    assert_true(s.phase.kind == PC_PHASE_TABLE && s.phase.table_n == 721);
    assert_true(s.phase.table_p == s.table_p && strstr(s.table_path, "hg07.csv"));
    check_rel("table normalised", pc_phase_sphere_integral(&s.phase), 4.0 * M_PI, 1e-12);
    /* the bench copies the table: a copied-and-cleared scene does not matter */
    static struct sim_scene copy;
    copy = s;
    struct sim_bench *b = make_bench(&copy);
    memset(&copy, 0, sizeof copy);
    sim_scene_default(&h);
    h.phase.g = 0.7;
    h.ss_per_mm = 0.004;
    h.st_per_mm = 0.0045;
    struct sim_bench *bh = make_bench(&h);
    /* log-linear interpolation at 0.25 degree steps of HG 0.7: ~1e-5 */
    for (double th = 0.1; th < 180.0; th *= 1.7)
        check_rel("table p vs HG", sim_bench_truth_p(b, th), pc_hg(0.7, cos(th * M_PI / 180.0)), 1e-4);
    for (double r = 0.05; r < 60.0; r *= 2.0)
        check_rel("table Phi vs HG Phi", sim_bench_phi_e_per_mm_us(b, r), sim_bench_phi_e_per_mm_us(bh, r), 1e-4);
    sim_bench_destroy(b);
    sim_bench_destroy(bh);

    static const struct bad_case bad[] = {
        {"theta,p\n0,1\n180,1\n", 1, "header"},
        {"0,1\n180,1\n", 1, "header"},
        {"theta_deg,p\n0,1\n", 2, "at least 2 rows"},
        {"theta_deg,p\n0,1\n10,1\n10,2\n180,1\n", 4, "above the row before"},
        {"theta_deg,p\n0,1\n90,0\n180,1\n", 3, "positive"},
        {"theta_deg,p\n0,1\n90,-2\n180,1\n", 3, "positive"},
        {"theta_deg,p\n0,1\n90,nan\n180,1\n", 3, "two numbers"},
        {"theta_deg,p\n0,1\n90\n180,1\n", 3, "two fields"},
        {"theta_deg,p\n0,1,2\n180,1\n", 2, "two fields"},
        {"theta_deg,p\n1,1\n180,1\n", 2, "start at 0"},
        {"theta_deg,p\n0,1\n170,1\n", 3, "end at 180"},
        {"theta_deg,p\n0,1\n181,1\n", 3, "0..180"},
    };
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
        tmp_write("bad.csv", bad[k].text, strlen(bad[k].text));
        char e2[512] = "", want[64];
        rc = load_text("medium = table bad.csv\n", &s, e2, sizeof e2);
        snprintf(want, sizeof want, "bad.csv:%d: ", bad[k].line);
        int ok = rc == -EINVAL && strstr(e2, want) && strstr(e2, bad[k].says) && strstr(e2, ", expected ");
        if (!ok)
            print_message("table case %zu: rc %d, message '%s'\n", k, rc, e2);
        assert_true(ok);
    }
    /* too many rows */
    n = (size_t)snprintf(csv, sizeof csv, "theta_deg,p\n");
    for (int k = 0; k <= SIM_TABLE_MAX; k++)
        n += (size_t)snprintf(csv + n, sizeof csv - n, "%.6f,1\n", k * 180.0 / SIM_TABLE_MAX);
    tmp_write("big.csv", csv, n);
    rc = load_text("medium = table big.csv\n", &s, err, sizeof err);
    assert_int_equal(rc, -EINVAL);
    assert_non_null(strstr(err, "more than 4096 rows"));
}

/* ---- fuzz: garbage must be refused cleanly, never crash ---- */
static void test_scene_fuzz(void **state)
{
    (void)state;
    static const char *const pieces[] = {
        "medium", "=", " ", "hg", "tthg", "table", "0.9", "-0.3", "1e308", "nan", "#", "\n", "\r", "\t",
        "depth_mm", "ss_per_mm", "st_per_mm", "effects", "clipping", "none", "seed", "99999999999999999999",
        "sensor_width_px", "beam_x_px", "bit_depth", "16", "0", "-", ".", ",", "x.csv", "\xff", "\x01", "==",
        "1", "2028", "black_level_dn", "65535", "e", "+", "0x", "inf",
    };
    const size_t np = sizeof pieces / sizeof pieces[0];
    static char text[8192];
    struct sim_rng r;
    sim_rng_seed(&r, 2024);
    struct sim_scene s;
    int accepted = 0;
    for (int it = 0; it < 3000; it++) {
        size_t n = 0;
        int len = 1 + (int)(sim_rng_next(&r) % 60);
        for (int k = 0; k < len && n < sizeof text - 64; k++) {
            uint64_t x = sim_rng_next(&r);
            if (x % 7 == 0) {
                text[n++] = (char)(x >> 8); /* any byte, NUL included */
            } else {
                const char *p = pieces[(x >> 8) % np];
                size_t l = strlen(p);
                memcpy(text + n, p, l);
                n += l;
            }
        }
        const char *path = tmp_write("fuzz.scene", text, n);
        char err[256] = "";
        int rc = sim_scene_load(path, &s, err, sizeof err);
        if (rc == 0) {
            accepted++;
            assert_int_equal(sim_scene_check(&s, err, sizeof err), 0);
        } else {
            assert_true(rc == -EINVAL || rc == -ENOENT || rc == -EISDIR);
            assert_non_null(strstr(err, "fuzz.scene:"));
            assert_non_null(strstr(err, "expected"));
        }
    }
    /* one very long line */
    static char longline[200000];
    memset(longline, 'a', sizeof longline);
    memcpy(longline, "depth_mm = ", 11);
    const char *path = tmp_write("long.scene", longline, sizeof longline);
    char err[256];
    assert_int_equal(sim_scene_load(path, &s, err, sizeof err), -EINVAL);
    assert_true(strlen(err) < sizeof err);
    print_message("fuzz: %d of 3000 garbage scenes were valid, the rest refused with a message\n", accepted);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_phi_golden),
        cmocka_unit_test(test_phi_closed_form),
        cmocka_unit_test(test_pixels_brute_force),
        cmocka_unit_test(test_halo_symmetry),
        cmocka_unit_test(test_flux_conservation),
        cmocka_unit_test(test_direct_spot),
        cmocka_unit_test(test_poisson_sampler),
        cmocka_unit_test(test_normal_sampler),
        cmocka_unit_test(test_determinism),
        cmocka_unit_test(test_stage_runs),
        cmocka_unit_test(test_stages_exact),
        cmocka_unit_test(test_dark_statistics),
        cmocka_unit_test(test_shot_noise_frame),
        cmocka_unit_test(test_camera_errors),
        cmocka_unit_test(test_clock_and_light),
        cmocka_unit_test(test_system_clock_and_formats),
        cmocka_unit_test(test_ideal_scene_frame),
        cmocka_unit_test(test_scene_files),
        cmocka_unit_test(test_scene_defaults),
        cmocka_unit_test(test_scene_errors),
        cmocka_unit_test(test_scene_range_edges),
        cmocka_unit_test(test_table_medium),
        cmocka_unit_test(test_scene_fuzz),
    };
    return cmocka_run_group_tests(tests, setup_tmp, teardown_tmp);
}
