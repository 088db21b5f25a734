/* Unit tests of the pipeline's stages on synthetic frames built here, with expected values
 * from brute-force loops written independently of the pipeline's incremental ones. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "test_noise.h"
#include "pc.h"
#include "pc_limits.h"
#include "testutil.h"

#define XSTR(x) #x
#define STR(x) XSTR(x)
static pc_annuli tu_annuli; /* the binning stage on its own */

static pc_workspace ws;
static pc_result res;

#define W 160
#define H 120
static float fbuf[W * H], dbuf[W * H];
static uint16_t ubuf[W * H], udark[W * H];

static pc_frame frame_f32(float *b, uint32_t w, uint32_t h, double sat)
{
    pc_frame f = {b, PC_PIXFMT_F32, w, h, w, sat};
    return f;
}

/* xorshift for test noise, independent of the simulator's generator */
static uint64_t rng_state = 88172645463325252ull;
static double urand(void) { return tn_uniform(&rng_state); }
static double nrand(void) { return tn_normal(&rng_state); }

/* disc coverage of a pixel by 32x32 sub-samples; halo A / (r + 1) */
static void render_spot_halo(float *b, uint32_t w, uint32_t h, double cx, double cy, double a,
                             double spot, double halo, double sat, double noise)
{
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) {
            double cover = 0;
            double dx0 = x + 0.5 - cx, dy0 = y + 0.5 - cy;
            if (dx0 * dx0 + dy0 * dy0 < (a + 1.5) * (a + 1.5)) {
                for (int i = 0; i < 32; i++)
                    for (int j = 0; j < 32; j++) {
                        double sx = x + (i + 0.5) / 32 - cx, sy = y + (j + 0.5) / 32 - cy;
                        cover += sx * sx + sy * sy < a * a;
                    }
                cover /= 1024.0;
            }
            double r = sqrt(dx0 * dx0 + dy0 * dy0);
            double v = spot * cover + halo / (r + 1.0) + noise * nrand();
            b[y * w + x] = (float)(v < sat ? v : sat);
        }
}

static void test_settings_defaults_pass(void **state)
{
    (void)state;
    pc_settings s;
    pc_settings_default(&s);
    char msg[200];
    assert_int_equal(pc_settings_check(&s, msg, sizeof msg), PC_OK);
}

static void expect_refused(pc_settings *s, const char *name)
{
    char msg[200] = "";
    assert_int_equal(pc_settings_check(s, msg, sizeof msg), PC_ERR_ARGUMENT);
    assert_non_null(strstr(msg, name));
}

static void test_settings_refuse_bad_values(void **state)
{
    (void)state;
    pc_settings s;
    pc_settings_default(&s); s.depth_mm = 0; expect_refused(&s, "depth_mm");
    pc_settings_default(&s); s.depth_mm = -3; expect_refused(&s, "depth_mm");
    pc_settings_default(&s); s.depth_mm = NAN; expect_refused(&s, "depth_mm");
    pc_settings_default(&s); s.pixel_mm = 0; expect_refused(&s, "pixel_mm");
    pc_settings_default(&s); s.pixel_mm = -0.1; expect_refused(&s, "pixel_mm");
    pc_settings_default(&s); s.pixel_mm = INFINITY; expect_refused(&s, "pixel_mm");
    pc_settings_default(&s); s.bins = 0; expect_refused(&s, "bins");
    pc_settings_default(&s); s.bins = PC_MAX_BINS + 1; expect_refused(&s, "bins");
    pc_settings_default(&s); s.center_given = 1; s.center_x_px = NAN; expect_refused(&s, "centre");
    pc_settings_default(&s); s.snr_min = -1; expect_refused(&s, "snr_min");
    /* pc_measure refuses them too, without touching the frame */
    pc_settings_default(&s); s.depth_mm = 0;
    pc_frame f = frame_f32(fbuf, W, H, 1e9);
    assert_int_equal(pc_measure(tu_measurement(), &f, NULL, &s, &ws, &res), PC_ERR_ARGUMENT);
}

/* Each range of pc_limits.h the check applies: the edges pass, just outside is refused with
 * the value and the range in the message. */
enum { F_DEPTH, F_PIXEL, F_GAIN, F_ST, F_CX, F_CY };
static void set_field(pc_settings *s, int f, double v)
{
    pc_settings_default(s);
    s->center_given = f == F_CX || f == F_CY;
    switch (f) {
    case F_DEPTH: s->depth_mm = v; break;
    case F_PIXEL: s->pixel_mm = v; break;
    case F_GAIN: s->gain_dn_per_e = v; break;
    case F_ST: s->st_per_mm = v; break;
    case F_CX: s->center_x_px = v; break;
    default: s->center_y_px = v; break;
    }
}

static void test_settings_range_edges(void **state)
{
    (void)state;
    const double c = PC_CENTER_PX_ABS_MAX;
    struct { int f; const char *name; double in_lo, in_hi, out_lo, out_hi; const char *range; } k[] = {
        {F_DEPTH, "depth_mm", DBL_MIN, PC_DEPTH_MM_MAX, PC_DEPTH_MM_MIN_EXCL, nextafter(PC_DEPTH_MM_MAX, INFINITY),
         "above 0 and at most " STR(PC_DEPTH_MM_MAX)},
        {F_PIXEL, "pixel_mm", DBL_MIN, PC_PIXEL_MM_MAX, PC_PIXEL_MM_MIN_EXCL, nextafter(PC_PIXEL_MM_MAX, INFINITY),
         "above 0 and at most " STR(PC_PIXEL_MM_MAX)},
        {F_GAIN, "gain_dn_per_e", DBL_MIN, PC_GAIN_DN_PER_E_MAX, PC_GAIN_DN_PER_E_MIN_EXCL,
         nextafter(PC_GAIN_DN_PER_E_MAX, INFINITY), "above 0 and at most " STR(PC_GAIN_DN_PER_E_MAX)},
        /* below the range is "unknown": only the top is refused */
        {F_ST, "st_per_mm", -1.0, PC_ST_PER_MM_MAX, NAN, nextafter(PC_ST_PER_MM_MAX, INFINITY),
         STR(PC_ST_PER_MM_MIN) " to " STR(PC_ST_PER_MM_MAX) " per mm"},
        {F_CX, "centre", -c, c, nextafter(-c, -INFINITY), nextafter(c, INFINITY), "-1e6 to 1e6"},
        {F_CY, "centre", -c, c, nextafter(-c, -INFINITY), nextafter(c, INFINITY), "-1e6 to 1e6"},
    };
    char msg[200], shown[40];
    pc_settings s;
    for (size_t i = 0; i < sizeof k / sizeof k[0]; i++) {
        set_field(&s, k[i].f, k[i].in_lo);
        assert_int_equal(pc_settings_check(&s, msg, sizeof msg), PC_OK);
        set_field(&s, k[i].f, k[i].in_hi);
        assert_int_equal(pc_settings_check(&s, msg, sizeof msg), PC_OK);
        for (int e = 0; e < 2; e++) {
            double v = e ? k[i].out_hi : k[i].out_lo;
            if (isnan(v)) continue;
            set_field(&s, k[i].f, v);
            msg[0] = '\0';
            snprintf(shown, sizeof shown, "%g", v);
            if (pc_settings_check(&s, msg, sizeof msg) != PC_ERR_ARGUMENT || !strstr(msg, k[i].name) ||
                !strstr(msg, shown) || !strstr(msg, k[i].range))
                fail_msg("%s = %.17g: got '%s', expected it refused with '%s'", k[i].name, v, msg, k[i].range);
        }
    }
    const uint32_t bins[4] = {PC_BINS_MIN, PC_BINS_MAX, PC_BINS_MIN - 1, PC_BINS_MAX + 1};
    for (int e = 0; e < 4; e++) {
        pc_settings_default(&s);
        s.bins = bins[e];
        msg[0] = '\0';
        assert_int_equal(pc_settings_check(&s, msg, sizeof msg), e < 2 ? PC_OK : PC_ERR_ARGUMENT);
        if (e >= 2) {
            snprintf(shown, sizeof shown, "bins is %u, expected %d to %d", bins[e], PC_BINS_MIN, PC_BINS_MAX);
            assert_string_equal(msg, shown);
        }
    }
}

static void test_frames_check(void **state)
{
    (void)state;
    pc_frame f = frame_f32(fbuf, W, H, 1e9), d = frame_f32(dbuf, W, H, 1e9);
    assert_int_equal(pc_frames_check(&f, &d), PC_OK);
    pc_frame d2 = frame_f32(dbuf, W - 1, H, 1e9);
    assert_int_equal(pc_frames_check(&f, &d2), PC_ERR_FRAME);
    pc_frame d3 = {udark, PC_PIXFMT_U16, W, H, W, 4095};
    assert_int_equal(pc_frames_check(&f, &d3), PC_ERR_FRAME);
    pc_frame z = frame_f32(fbuf, 0, H, 1e9);
    assert_int_equal(pc_frames_check(&z, NULL), PC_ERR_FRAME);
    pc_frame n = frame_f32(NULL, W, H, 1e9);
    assert_int_equal(pc_frames_check(&n, NULL), PC_ERR_FRAME);
    pc_frame big = frame_f32(fbuf, PC_MAX_FRAME_SIDE + 1, 1, 1e9);
    assert_int_equal(pc_frames_check(&big, NULL), PC_ERR_FRAME);
}

static void test_dark_stats_ignore_hot_pixels(void **state)
{
    (void)state;
    for (int i = 0; i < W * H; i++) dbuf[i] = (float)(256.0 + 3.0 * nrand());
    for (int i = 0; i < W * H; i += 97) dbuf[i] = 4095; /* ~1 % hot */
    pc_frame d = frame_f32(dbuf, W, H, 4095);
    double mean, spread;
    pc_dark_stats(&d, &mean, &spread);
    /* 19200 samples: the mean is within 0.1 DN, the spread within 5 % of 3 DN */
    assert_true(fabs(mean - 256.0) < 0.1);
    assert_true(fabs(spread - 3.0) < 0.15);
}

/* The one-pass 16-bit dark statistics against the two-pass reference: darks with hot pixels,
 * stuck ones at full scale, a wide stride, and a constant dark. The same samples selected; only
 * the summation differs (exact integers against doubles), so 1e-12 relative. */
static void test_dark_stats_u16_equals_reference(void **state)
{
    (void)state;
    const struct { double level, noise; int hot_every; uint32_t w; } cases[] = {
        {256.0, 3.0, 97, W}, {64.0, 1.5, 0, W}, {4000.0, 40.0, 13, W - 5}, {100.0, 0.0, 0, W},
        {60000.0, 800.0, 7, W}};
    for (unsigned c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        for (int i = 0; i < W * H; i++)
            udark[i] = (uint16_t)lround(fmin(fmax(cases[c].level + cases[c].noise * nrand(), 0), 65535));
        if (cases[c].hot_every)
            for (int i = 0; i < W * H; i += cases[c].hot_every) udark[i] = i % 2 ? 65535 : 1000;
        pc_frame d = {udark, PC_PIXFMT_U16, cases[c].w, H, W, 65535};
        double mean_ref, spread_ref, mean, spread;
        pc_dark_stats(&d, &mean_ref, &spread_ref);
        pc_dark_stats_u16(&d, &ws, &mean, &spread);
        print_message("  dark %u: mean %.9f / %.9f, spread %.9f / %.9f\n", c, mean, mean_ref, spread,
                      spread_ref);
        assert_true(fabs(mean - mean_ref) <= 1e-12 * mean_ref);
        assert_true(fabs(spread - spread_ref) <= 1e-12 * spread_ref + 1e-12);
        if (cases[c].noise > 0 && !cases[c].hot_every) /* the reference clips only far outliers */
            assert_true(fabs(spread - cases[c].noise) < 0.1 * cases[c].noise);
    }
    /* a float dark goes through the reference itself */
    for (int i = 0; i < W * H; i++) dbuf[i] = (float)(256.0 + 3.0 * nrand());
    pc_frame fd = frame_f32(dbuf, W, H, 4095);
    double m1, s1, m2, s2;
    pc_dark_stats(&fd, &m1, &s1);
    pc_dark_stats_u16(&fd, &ws, &m2, &s2);
    assert_true(m1 == m2 && s1 == s2);
}

/* Annuli of a constant frame: counts equal a brute-force count of pixel centres per annulus. */
static void test_binning_counts_and_sums(void **state)
{
    (void)state;
    const double cx = 70.3, cy = 55.8, r_max = 40.0;
    const uint32_t bins = 16;
    for (int i = 0; i < W * H; i++) { fbuf[i] = 107.0f; dbuf[i] = 7.0f; }
    pc_frame f = frame_f32(fbuf, W, H, 1e9), d = frame_f32(dbuf, W, H, 1e9);
    pc_bin_annuli(&f, &d, cx, cy, r_max, bins, 6.0, 1.0, 1.0, &tu_annuli);
    uint32_t expect[16] = {0};
    for (uint32_t y = 0; y < H; y++)
        for (uint32_t x = 0; x < W; x++) {
            double r = hypot(x + 0.5 - cx, y + 0.5 - cy);
            if (r < r_max) expect[(int)floor(r / (r_max / bins))]++;
        }
    for (uint32_t k = 0; k < bins; k++) {
        assert_int_equal(tu_annuli.count[k], expect[k]);
        assert_true(fabs(tu_annuli.sum[k] - 100.0 * expect[k]) < 1e-6);
        assert_int_equal(tu_annuli.outliers[k], 0);
        assert_int_equal(tu_annuli.saturated[k], 0);
    }
}

/* Hot, dead and saturated pixels: each is rejected and counted where it is. */
static void test_binning_rejects_hot_dead_saturated(void **state)
{
    (void)state;
    const double cx = 80.0, cy = 60.0;
    for (uint32_t y = 0; y < H; y++)
        for (uint32_t x = 0; x < W; x++)
            fbuf[y * W + x] = (float)(1000.0 + 2.0 * nrand());
    fbuf[60 * W + 100] = 3000;  /* hot, r = 20.5 */
    fbuf[39 * W + 80] = 10;     /* dead, r = 20.5 */
    fbuf[70 * W + 90] = 4095;   /* saturated alone: an outlier, r = 14.1 */
    fbuf[50 * W + 70] = 4095;   /* a saturated pair: saturation, r = 14.1 */
    fbuf[50 * W + 71] = 4095;
    pc_frame f = frame_f32(fbuf, W, H, 4095);
    pc_bin_annuli(&f, NULL, cx, cy, 50.0, 10, 6.0, 1.0, 2.0, &tu_annuli);
    uint32_t out = 0, sat = 0;
    for (uint32_t k = 0; k < 10; k++) { out += tu_annuli.outliers[k]; sat += tu_annuli.saturated[k]; }
    assert_int_equal(out, 3);
    assert_int_equal(sat, 2);
    assert_int_equal(tu_annuli.outliers[4], 2); /* r = 20.5 with bins of 5 px */
    /* with the test off, the hot and dead pixels are kept */
    pc_bin_annuli(&f, NULL, cx, cy, 50.0, 10, 0.0, 1.0, 2.0, &tu_annuli);
    assert_int_equal(tu_annuli.outliers[4], 0);
}

/* A u16 frame bins exactly like the same samples as floats. */
static void test_binning_u16_equals_f32(void **state)
{
    (void)state;
    for (int i = 0; i < W * H; i++) {
        ubuf[i] = (uint16_t)(500 + (i * 7919) % 300);
        udark[i] = (uint16_t)(100 + (i * 104729) % 50);
        fbuf[i] = ubuf[i];
        dbuf[i] = udark[i];
    }
    pc_frame fu = {ubuf, PC_PIXFMT_U16, W, H, W, 4095}, du = {udark, PC_PIXFMT_U16, W, H, W, 4095};
    pc_frame ff = frame_f32(fbuf, W, H, 4095), df = frame_f32(dbuf, W, H, 4095);
    static pc_annuli a1, a2;
    pc_bin_annuli(&fu, &du, 77.7, 61.1, 55, 20, 0, 1, 1, &a1);
    pc_bin_annuli(&ff, &df, 77.7, 61.1, 55, 20, 0, 1, 1, &a2);
    for (int k = 0; k < 20; k++) {
        assert_int_equal(a1.count[k], a2.count[k]);
        assert_true(a1.sum[k] == a2.sum[k]);
    }
}

/* The fast 16-bit row kernels against the plain scalar reference (pc_annuli.reference_kernel 1)
 * on frames with everything the tests can reject: noise on a steep profile, hot and dead
 * pixels, 3x3 clusters, a saturated region, saturated pairs and lone stuck pixels, a random
 * dark (v below 0 in places) or none, centres inside, at the corner and outside the frame, few
 * and many bins, a frame narrower than its stride, the neighbour test on and off, plain and
 * robust. Counts, rejections, the sums of v and v^2 (exact integers in both) and the robust
 * pass's histograms must be equal; the r^2 moments (summed per run of a bin, then added, against
 * added pixel by pixel) within 1e-10 of their scale (the samples the bin saw times its range of
 * q = r^2 - edge^2, or q^2, or |v| q): the orders of summation differ by rounding, about 1e-16
 * of that. A float frame takes the reference kernels in both settings: identical. */
static void expect_same_annuli(const pc_annuli *fa, const pc_annuli *ra, const char *what)
{
    assert_int_equal(fa->bins, ra->bins);
    for (uint32_t k = 0; k < ra->bins; k++) {
        if (fa->count[k] != ra->count[k] || fa->outliers[k] != ra->outliers[k] ||
            fa->saturated[k] != ra->saturated[k] || fa->sum[k] != ra->sum[k] ||
            fa->sum_sq[k] != ra->sum_sq[k])
            fail_msg("%s: bin %u: count %u/%u outliers %u/%u saturated %u/%u sum %.17g/%.17g "
                     "sum_sq %.17g/%.17g (fast/reference)", what, k, fa->count[k], ra->count[k],
                     fa->outliers[k], ra->outliers[k], fa->saturated[k], ra->saturated[k],
                     fa->sum[k], ra->sum[k], fa->sum_sq[k], ra->sum_sq[k]);
        /* the scale: every sample the bin saw (the rejected are taken back out), its q range */
        const double e0 = ra->dr_px * k, e1 = ra->dr_px * (k + 1), q_range = e1 * e1 - e0 * e0;
        const double seen = (double)ra->count[k] + ra->outliers[k] + ra->saturated[k];
        const double s_q = seen * q_range + 1.0, s_q2 = seen * q_range * q_range + 1.0;
        const double s_vq = sqrt(ra->sum_sq[k] * seen) * q_range + 1.0;
        if (!(fabs(fa->sum_r2[k] - ra->sum_r2[k]) <= 1e-10 * s_q) ||
            !(fabs(fa->sum_r4[k] - ra->sum_r4[k]) <= 1e-10 * s_q2) ||
            !(fabs(fa->sum_v_r2[k] - ra->sum_v_r2[k]) <= 1e-10 * s_vq))
            fail_msg("%s: bin %u: r^2 moments %.17g/%.17g %.17g/%.17g %.17g/%.17g", what, k,
                     fa->sum_r2[k], ra->sum_r2[k], fa->sum_r4[k], ra->sum_r4[k], fa->sum_v_r2[k],
                     ra->sum_v_r2[k]);
    }
}

static void render_defective_u16(double cx, double cy, int with_dark)
{
    for (uint32_t y = 0; y < H; y++)
        for (uint32_t x = 0; x < W; x++) {
            double dx = x + 0.5 - cx, dy = y + 0.5 - cy, r2 = dx * dx + dy * dy;
            double dark = with_dark ? 100.0 + 3.0 * nrand() : 0.0;
            double v = 30000.0 / (1.0 + r2 / 400.0) + 20.0 + dark;
            v += sqrt(v) * nrand();
            udark[y * W + x] = (uint16_t)(with_dark ? lround(dark) : 0);
            ubuf[y * W + x] = (uint16_t)lround(v < 0 ? 0 : v > 65535 ? 65535 : v);
        }
    for (int i = 0; i < 300; i++) { /* hot, dead, stuck */
        uint32_t x = (uint32_t)(urand() * W), y = (uint32_t)(urand() * H);
        double u = urand();
        ubuf[y * W + x] = (uint16_t)(u < 0.4 ? 60000 : u < 0.8 ? 0 : 4095);
    }
    for (int i = 0; i < 12; i++) { /* 3x3 clusters */
        uint32_t x = 1 + (uint32_t)(urand() * (W - 3)), y = 1 + (uint32_t)(urand() * (H - 3));
        for (uint32_t j = 0; j < 9; j++) ubuf[(y - 1 + j / 3) * W + x - 1 + j % 3] = 50000;
    }
    for (uint32_t y = 10; y < 16; y++) /* a saturated region at the frame's edge */
        for (uint32_t x = 0; x < 20; x++) ubuf[y * W + x] = 4095;
    ubuf[100 * W + 50] = ubuf[100 * W + 51] = 4095; /* a saturated pair */
    ubuf[0] = 4095;                                  /* the corners */
    ubuf[W * H - 1] = 0;
}

static void test_binning_fast_equals_reference(void **state)
{
    (void)state;
    static pc_annuli fast, ref;
    static pc_annulus_hist hist_ref;
    const double centres[][2] = {{81.3, 57.6}, {2.3, 3.7}, {157.9, 118.2}, {-20.5, 60.2},
                                 {170.0, 130.0}, {80.0, 60.0}};
    const uint32_t bins[] = {10, 37, 160};
    const double sigmas[] = {6.0, 0.0};
    char what[160];
    for (int dk = 0; dk < 2; dk++)
        for (size_t ci = 0; ci < sizeof centres / sizeof centres[0]; ci++) {
            const double cx = centres[ci][0], cy = centres[ci][1];
            render_defective_u16(cx, cy, dk);
            pc_frame f = {ubuf, PC_PIXFMT_U16, W, H, W, 4095}, d = f;
            d.data = udark;
            for (size_t bi = 0; bi < 3; bi++)
                for (size_t si = 0; si < 2; si++)
                    for (int robust = 0; robust < 2; robust++) {
                        const double r_max = 120.0;
                        snprintf(what, sizeof what, "u16 dark %d centre (%g, %g) %u bins sigma %g %s",
                                 dk, cx, cy, bins[bi], sigmas[si], robust ? "robust" : "plain");
                        pc_annuli_reset(&fast, r_max, bins[bi]);
                        pc_annuli_reset(&ref, r_max, bins[bi]);
                        ref.reference_kernel = 1;
                        if (robust) {
                            pc_bin_annuli_robust_add(&f, dk ? &d : NULL, cx, cy, sigmas[si], 1.0, 2.5,
                                                     &ws.hist, &fast);
                            pc_bin_annuli_robust_add(&f, dk ? &d : NULL, cx, cy, sigmas[si], 1.0, 2.5,
                                                     &hist_ref, &ref);
                            assert_int_equal(ws.hist.windows, hist_ref.windows);
                            assert_memory_equal(ws.hist.cells, hist_ref.cells,
                                                bins[bi] * sizeof hist_ref.cells[0]);
                        } else {
                            pc_bin_annuli_add(&f, dk ? &d : NULL, cx, cy, sigmas[si], 1.0, 2.5, &fast);
                            pc_bin_annuli_add(&f, dk ? &d : NULL, cx, cy, sigmas[si], 1.0, 2.5, &ref);
                        }
                        expect_same_annuli(&fast, &ref, what);
                    }
        }
    /* a frame narrower than its rows (stride past the width) */
    render_defective_u16(60.2, 57.6, 1);
    pc_frame fn = {ubuf, PC_PIXFMT_U16, W - 37, H - 5, W, 4095}, dn = fn;
    dn.data = udark;
    for (int robust = 0; robust < 2; robust++) {
        pc_annuli_reset(&fast, 80.0, 50);
        pc_annuli_reset(&ref, 80.0, 50);
        ref.reference_kernel = 1;
        if (robust) {
            pc_bin_annuli_robust_add(&fn, &dn, 60.2, 57.6, 6.0, 1.0, 2.5, &ws.hist, &fast);
            pc_bin_annuli_robust_add(&fn, &dn, 60.2, 57.6, 6.0, 1.0, 2.5, &hist_ref, &ref);
            assert_memory_equal(ws.hist.cells, hist_ref.cells, 50 * sizeof hist_ref.cells[0]);
        } else {
            pc_bin_annuli_add(&fn, &dn, 60.2, 57.6, 6.0, 1.0, 2.5, &fast);
            pc_bin_annuli_add(&fn, &dn, 60.2, 57.6, 6.0, 1.0, 2.5, &ref);
        }
        expect_same_annuli(&fast, &ref, robust ? "stride, robust" : "stride, plain");
    }
    /* a float frame: the reference kernels either way */
    render_defective_u16(81.3, 57.6, 1);
    for (int i = 0; i < W * H; i++) { fbuf[i] = ubuf[i]; dbuf[i] = udark[i]; }
    pc_frame ff = frame_f32(fbuf, W, H, 4095), df = frame_f32(dbuf, W, H, 4095);
    pc_annuli_reset(&fast, 120.0, 37);
    pc_annuli_reset(&ref, 120.0, 37);
    ref.reference_kernel = 1;
    pc_bin_annuli_robust_add(&ff, &df, 81.3, 57.6, 6.0, 1.0, 2.5, &ws.hist, &fast);
    pc_bin_annuli_robust_add(&ff, &df, 81.3, 57.6, 6.0, 1.0, 2.5, &hist_ref, &ref);
    for (uint32_t k = 0; k < 37; k++) {
        assert_true(fast.sum_r2[k] == ref.sum_r2[k] && fast.sum_v_r2[k] == ref.sum_v_r2[k]);
        assert_true(fast.count[k] == ref.count[k] && fast.outliers[k] == ref.outliers[k]);
    }
}

/* Centre within 0.05 px of the truth, saturated spot, at several sub-pixel offsets and near the
 * frame's edge; the halo's symmetry does the refinement. */
static void test_center_subpixel_saturated(void **state)
{
    (void)state;
    const double pos[][2] = {{80.0, 60.0}, {80.37, 59.81}, {23.71, 97.12}, {140.55, 18.3}};
    for (unsigned i = 0; i < 4; i++) {
        render_spot_halo(fbuf, W, H, pos[i][0], pos[i][1], 3.2, 1e6, 20000, 4095, 0.0);
        pc_frame f = frame_f32(fbuf, W, H, 4095);
        pc_settings s;
        pc_settings_default(&s);
        pc_center c;
        assert_int_equal(pc_find_center(&f, NULL, &s, &ws, &c), PC_OK);
        assert_true(c.found);
        assert_true(fabs(c.x_px - pos[i][0]) < 0.05);
        assert_true(fabs(c.y_px - pos[i][1]) < 0.05);
        assert_true(c.spot_radius_px > 3.0);
    }
}

static void test_center_with_noise_and_hot_pixels(void **state)
{
    (void)state;
    render_spot_halo(fbuf, W, H, 61.27, 70.66, 3.0, 1e6, 8000, 4095, 3.0);
    for (int i = 13; i < W * H; i += 100) fbuf[i] = 4095; /* 1 % hot, some brighter than the halo */
    pc_frame f = frame_f32(fbuf, W, H, 4095);
    pc_settings s;
    pc_settings_default(&s);
    pc_center c;
    assert_int_equal(pc_find_center(&f, NULL, &s, &ws, &c), PC_OK);
    assert_true(fabs(c.x_px - 61.27) < 0.1);
    assert_true(fabs(c.y_px - 70.66) < 0.1);
}

static void test_center_none_in_flat_or_noise(void **state)
{
    (void)state;
    pc_settings s;
    pc_settings_default(&s);
    pc_center c;
    for (int i = 0; i < W * H; i++) fbuf[i] = (float)(300 + 3 * nrand());
    pc_frame f = frame_f32(fbuf, W, H, 4095);
    assert_int_equal(pc_find_center(&f, NULL, &s, &ws, &c), PC_ERR_NO_BEAM);
    for (int i = 0; i < W * H; i++) fbuf[i] = 4095;
    assert_int_equal(pc_find_center(&f, NULL, &s, &ws, &c), PC_ERR_NO_BEAM);
    for (int i = 0; i < W * H; i++) fbuf[i] = 0;
    assert_int_equal(pc_find_center(&f, NULL, &s, &ws, &c), PC_ERR_NO_BEAM);
}

/* HG fit on exact HG values recovers g; the scale is the data's. */
/* The fast centre search (16-bit samples read directly, bands below the level skipped) against
 * the scalar reference on 16-bit frames: spots saturated or not, with and without a dark (some
 * samples below it), hot pixels, 3x3 clusters of defects (the dense search), a stride wider
 * than the frame, saturation levels between integers or none, and frames without a beam. The same status, spot and centre: the two sum
 * the same samples in the same order, but for the eroded image's mean, summed exactly in the
 * fast path (its level moves by ~1e-12 DN, which no integer sample is that close to), so
 * the centre agrees to 1e-9 px and the spot's pixel counts exactly. */
static void test_center_fast_equals_reference(void **state)
{
    (void)state;
    static uint16_t wide[W * H], wide_dark[W * H];
    const struct { double cx, cy, a, spot, halo, noise, dark_dn; int hot, defects, narrow; double sat; } cases[] = {
        {80.3, 59.7, 3.2, 1e6, 20000, 2.0, 0, 0, 0, 0, 4095},     /* saturated, no dark */
        {80.3, 59.7, 3.2, 1e6, 20000, 2.0, 0, 0, 0, 0, 4094.5},   /* a saturation level between integers */
        {80.3, 59.7, 3.2, 1e6, 20000, 2.0, 0, 0, 0, 0, INFINITY}, /* never saturated */
        {47.9, 31.2, 4.0, 2000, 3000, 3.0, 0, 0, 0, 0, 4095},    /* unsaturated */
        {80.3, 59.7, 3.2, 1e6, 20000, 2.0, 200, 0, 0, 0, 4095},  /* dark subtracted */
        {23.5, 97.5, 3.0, 1e6, 8000, 3.0, 150, 1, 0, 0, 4095},   /* hot pixels, near an edge */
        {61.27, 70.66, 3.0, 1e6, 8000, 3.0, 100, 0, 1, 0, 4095}, /* 3x3 clusters: the dense search */
        {61.27, 70.66, 3.0, 1e6, 8000, 3.0, 0, 0, 2, 0, 4095},   /* more clusters, no dark */
        {70.1, 15.9, 3.5, 1e6, 20000, 2.0, 120, 0, 0, 1, 4095},  /* stride wider than the frame */
        {0, 0, 0, 0, 0, 3.0, 100, 0, 0, 0, 4095},                /* noise: no beam */
    };
    for (unsigned i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        const uint32_t w = cases[i].narrow ? W - 7 : W;
        if (cases[i].spot > 0)
            render_spot_halo(fbuf, W, H, cases[i].cx, cases[i].cy, cases[i].a, cases[i].spot,
                             cases[i].halo, 4095, cases[i].noise);
        else
            for (int k = 0; k < W * H; k++) fbuf[k] = (float)(cases[i].noise * nrand());
        for (int k = 0; k < W * H; k++) {
            double dv = cases[i].dark_dn > 0 ? cases[i].dark_dn + 3.0 * nrand() : 0.0;
            double v = fbuf[k] + dv;
            wide_dark[k] = (uint16_t)lround(fmax(dv, 0.0));
            wide[k] = (uint16_t)lround(fmin(fmax(v, 0.0), 4095.0));
        }
        if (cases[i].hot)
            for (int k = 13; k < W * H; k += 100) wide[k] = 4095;
        if (cases[i].defects) {
            tu_defects def = {0.02 * cases[i].defects, 1.0, 3, 7 + i, 4095, 0, 0};
            tu_defect_counts n;
            assert_int_equal(tu_add_defects(wide, W, H, &def, &n), 0);
        }
        pc_frame f = {wide, PC_PIXFMT_U16, w, H, W, cases[i].sat};
        pc_frame d = f;
        d.data = wide_dark;
        const pc_frame *dp = cases[i].dark_dn > 0 ? &d : NULL;
        pc_settings s;
        pc_settings_default(&s);
        pc_center fast, ref;
        pc_status st_fast = pc_find_center(&f, dp, &s, &ws, &fast);
        pc_status st_ref = pc_find_center_reference(&f, dp, &s, &ws, &ref);
        print_message("  case %u: status %d/%d, centre (%.6f, %.6f) / (%.6f, %.6f), saturated %u/%u\n",
                      i, st_fast, st_ref, fast.x_px, fast.y_px, ref.x_px, ref.y_px,
                      fast.spot_saturated_px, ref.spot_saturated_px);
        assert_int_equal(st_fast, st_ref);
        assert_int_equal(fast.found, ref.found);
        if (cases[i].spot > 0) assert_int_equal(st_ref, PC_OK);
        else assert_int_equal(st_ref, PC_ERR_NO_BEAM);
        if (st_ref != PC_OK) continue;
        assert_int_equal(fast.spot_saturated_px, ref.spot_saturated_px);
        assert_true(fabs(fast.spot_radius_px - ref.spot_radius_px) <= 1e-12 * ref.spot_radius_px);
        assert_true(fast.spot_peak_dn == ref.spot_peak_dn);
        assert_true(fabs(fast.spot_total_dn - ref.spot_total_dn) <= 1e-9 * fabs(ref.spot_total_dn) + 1e-9);
        assert_true(fabs(fast.x_px - ref.x_px) < 1e-9);
        assert_true(fabs(fast.y_px - ref.y_px) < 1e-9);
        assert_true(fabs(fast.err_px - ref.err_px) <= 1e-9 * ref.err_px);
        /* the spot found where it was drawn (what this test compares is the two paths; 2-4 %
         * defects in 3x3 clusters on this small frame move the reference's centre by up to ~0.2 px) */
        const double tol = cases[i].defects ? 0.5 : 0.1;
        assert_true(fabs(ref.x_px - cases[i].cx) < tol && fabs(ref.y_px - cases[i].cy) < tol);
    }
}

static void test_fit_hg_exact(void **state)
{
    (void)state;
    const double gs[] = {0.0, 0.3, 0.6, 0.9, 0.97, 0.99};
    double th[200], p[200], e[200];
    uint8_t v[200];
    for (unsigned i = 0; i < 6; i++) {
        for (int k = 0; k < 200; k++) {
            th[k] = 1.0 + 0.17 * k;
            p[k] = 3.5 * pc_hg(gs[i], cos(th[k] * M_PI / 180));
            e[k] = 0.01 * p[k];
            v[k] = 1;
        }
        pc_hg_fit fit;
        pc_fit_hg(th, p, e, v, 200, &fit);
        assert_true(fit.ok);
        assert_true(fabs(fit.g - gs[i]) < 1e-5);
        assert_true(fabs(fit.scale / 3.5 - 1) < 1e-5);
        assert_true(fit.chi2_red < 1e-6);
    }
}

/* Its uncertainty is honest: over 200 noisy sets the pulls (g - g_true) / g_err have unit spread. */
static void test_fit_hg_uncertainty_calibrated(void **state)
{
    (void)state;
    double th[120], p[120], e[120], pull_sum = 0, pull_sq = 0;
    uint8_t v[120];
    const int sets = 200;
    for (int t = 0; t < sets; t++) {
        for (int k = 0; k < 120; k++) {
            th[k] = 1.5 + 0.28 * k;
            double truth = pc_hg(0.85, cos(th[k] * M_PI / 180));
            e[k] = 0.03 * truth;
            p[k] = truth + e[k] * nrand();
            v[k] = 1;
        }
        pc_hg_fit fit;
        pc_fit_hg(th, p, e, v, 120, &fit);
        assert_true(fit.ok);
        double pull = (fit.g - 0.85) / fit.g_err;
        pull_sum += pull;
        pull_sq += pull * pull;
    }
    double mean = pull_sum / sets, sd = sqrt(pull_sq / sets - mean * mean);
    /* 200 sets: the spread of the pulls is known to ~5 %, the mean to ~0.07 */
    assert_true(fabs(mean) < 0.25);
    assert_true(sd > 0.8 && sd < 1.25);
}

/* Two-term HG recovers its three parameters from exact values; on pure HG data it is no worse
 * than HG. Tolerances: the data are exact, so only the optimiser's convergence limits them. */
static void test_fit_tthg_exact(void **state)
{
    (void)state;
    double th[200], p[200], e[200];
    uint8_t v[200];
    const double cases[][3] = {{0.95, -0.3, 0.9}, {0.8, 0.2, 0.6}, {0.99, 0.5, 0.5}};
    for (unsigned c = 0; c < 3; c++) {
        for (int k = 0; k < 200; k++) {
            th[k] = 1.5 + 0.17 * k;
            double ct = cos(th[k] * M_PI / 180);
            p[k] = 2.0 * (cases[c][2] * pc_hg(cases[c][0], ct) + (1 - cases[c][2]) * pc_hg(cases[c][1], ct));
            e[k] = 0.01 * p[k];
            v[k] = 1;
        }
        pc_tthg_fit f;
        pc_fit_tthg(th, p, e, v, 200, &f);
        assert_true(f.ok);
        assert_true(fabs(f.g1 - cases[c][0]) < 2e-3);
        assert_true(fabs(f.g2 - cases[c][1]) < 2e-2);
        assert_true(fabs(f.w - cases[c][2]) < 1e-2);
        assert_true(f.chi2_red < 1e-3);
        pc_hg_fit h;
        pc_fit_hg(th, p, e, v, 200, &h);
        assert_true(h.chi2_red > 100 * f.chi2_red); /* HG cannot describe it: the user sees so */
    }
}

static void test_fit_hg_too_few_bins(void **state)
{
    (void)state;
    double th[2] = {1, 2}, p[2] = {1, 1}, e[2] = {1, 1};
    uint8_t v[2] = {1, 1};
    pc_hg_fit fit;
    pc_fit_hg(th, p, e, v, 2, &fit);
    assert_false(fit.ok);
}

static void assert_result_finite(const pc_result *r)
{
    for (uint32_t k = 0; k < r->bins; k++) {
        assert_true(isfinite(r->p[k]));
        assert_true(isfinite(r->p_err[k]));
        assert_true(isfinite(r->theta_deg[k]));
        assert_true(r->valid[k] == 0 || r->valid[k] == 1);
        if (r->valid[k]) assert_true(r->p[k] > 0);
    }
    assert_true(isfinite(r->fit.g) || !r->fit.ok);
}

/* ---- exact annular flux (pc_flux.c) ----
 * The analytic frame of tests/bench_frame.h, I = A / (1 + r^2 / a^2), as floats (no rounding to
 * integers), each pixel its area average by 4x4 Gauss-Legendre. The golden flux of annulus
 * [r1, r2) inside the frame is integrated here in polar coordinates, independently of
 * pc_flux.c's chords: the angle of each circle inside the frame from its crossings with the
 * four sides, times I r, over r in 64 five-point Gauss-Legendre panels between the distances to
 * the sides and corners (where that angle has kinks); without clipping it matches the closed
 * form pi A a^2 ln((a^2 + r2^2) / (a^2 + r1^2)) to 1e-10. */
#define AF_W 2028
#define AF_H 1520
#define AF_A 60000.0
#define AF_WIDTH 60.0
static float af_frame[AF_W * AF_H];

static double af_profile(double r2) { return AF_A / (1.0 + r2 / (AF_WIDTH * AF_WIDTH)); }

static double af_angle_inside(double cx, double cy, double r)
{
    double ang[8];
    int n = 0;
    const double sides[4] = {-cx, AF_W - cx, -cy, AF_H - cy};
    for (int i = 0; i < 4; i++)
        if (fabs(sides[i]) < r) {
            const double t = acos(sides[i] / r);
            ang[n++] = i < 2 ? t : M_PI / 2 - t;
            ang[n++] = i < 2 ? -t : M_PI / 2 + t;
        }
    if (n == 0) return cx > 0 && cx < AF_W && cy > 0 && cy < AF_H ? 2 * M_PI : 0;
    for (int i = 0; i < n; i++) ang[i] = fmod(ang[i] + 4 * M_PI, 2 * M_PI);
    for (int i = 1; i < n; i++)
        for (int j = i; j > 0 && ang[j] < ang[j - 1]; j--) { double t = ang[j]; ang[j] = ang[j - 1]; ang[j - 1] = t; }
    double total = 0;
    for (int i = 0; i < n; i++) {
        const double t0 = ang[i], t1 = i + 1 < n ? ang[i + 1] : ang[0] + 2 * M_PI, tm = 0.5 * (t0 + t1);
        const double x = cx + r * cos(tm), y = cy + r * sin(tm);
        if (x > 0 && x < AF_W && y > 0 && y < AF_H) total += t1 - t0;
    }
    return total;
}

static double af_golden(double cx, double cy, double r1, double r2)
{
    static const double x5[5] = {-0.9061798459386640, -0.5384693101056831, 0, 0.5384693101056831, 0.9061798459386640};
    static const double w5[5] = {0.2369268850561891, 0.4786286704993665, 0.5688888888888889, 0.4786286704993665, 0.2369268850561891};
    double cuts[10] = {r1, r2};
    int n = 2;
    const double d[8] = {cx, AF_W - cx, cy, AF_H - cy, hypot(cx, cy), hypot(AF_W - cx, cy),
                         hypot(cx, AF_H - cy), hypot(AF_W - cx, AF_H - cy)};
    for (int i = 0; i < 8; i++) if (d[i] > r1 && d[i] < r2) cuts[n++] = d[i];
    for (int i = 1; i < n; i++)
        for (int j = i; j > 0 && cuts[j] < cuts[j - 1]; j--) { double t = cuts[j]; cuts[j] = cuts[j - 1]; cuts[j - 1] = t; }
    double total = 0;
    for (int p = 0; p + 1 < n; p++) {
        const double h = (cuts[p + 1] - cuts[p]) / 64;
        for (int i = 0; i < 64; i++)
            for (int q = 0; q < 5; q++) {
                const double r = cuts[p] + i * h + 0.5 * h * (1 + x5[q]);
                total += 0.5 * h * w5[q] * af_profile(r * r) * r * af_angle_inside(cx, cy, r);
            }
    }
    return total;
}

static void af_render(double cx, double cy)
{
    static const double n4[4] = {-0.8611363115940526, -0.3399810435848563, 0.3399810435848563, 0.8611363115940526};
    static const double w4[4] = {0.3478548451374538, 0.6521451548625461, 0.6521451548625461, 0.3478548451374538};
    for (uint32_t y = 0; y < AF_H; y++)
        for (uint32_t x = 0; x < AF_W; x++) {
            double v = 0;
            for (int i = 0; i < 4; i++)
                for (int j = 0; j < 4; j++) {
                    const double dx = x + 0.5 + 0.5 * n4[i] - cx, dy = y + 0.5 + 0.5 * n4[j] - cy;
                    v += 0.25 * w4[i] * w4[j] * af_profile(dx * dx + dy * dy);
                }
            af_frame[(size_t)y * AF_W + x] = (float)v;
        }
}

/* The exact geometry: a disc inside the frame has area pi R^2 and mean r^2 R^2 / 2 summed over
 * its annuli; annuli past the farthest corner have none, and all of them together cover the
 * frame. */
static void test_annulus_geometry_exact(void **state)
{
    (void)state;
    static double area[PC_MAX_BINS], mean_r2[PC_MAX_BINS];
    pc_annulus_geometry(1001.3, 772.6, AF_W, AF_H, 747.0 / 256, 256, area, mean_r2);
    double total = 0, moment = 0;
    for (uint32_t k = 0; k < 256; k++) {
        const double r1 = 747.0 / 256 * k, r2 = r1 + 747.0 / 256;
        assert_true(fabs(area[k] - M_PI * (r2 * r2 - r1 * r1)) <= 1e-9 * area[k]);
        total += area[k];
        moment += area[k] * mean_r2[k];
    }
    assert_true(fabs(total - M_PI * 747.0 * 747.0) <= 1e-10 * total);
    assert_true(fabs(moment - M_PI * pow(747.0, 4) / 2) <= 1e-10 * moment);
    pc_annulus_geometry(300.7, 200.2, AF_W, AF_H, 10.0, 256, area, mean_r2);
    total = 0;
    for (uint32_t k = 0; k < 256; k++) total += area[k];
    assert_true(fabs(total - (double)AF_W * AF_H) <= 1e-9 * total); /* 2560 px > the farthest corner */
    assert_true(area[255] == 0.0);
}

/* Per-bin relative error of the exact flux at most 1e-5 at 256 bins, centre inside the frame,
 * every annulus inside it (bench_frame.h's geometry) and annuli cut by the frame (centre near a
 * corner, r up to 1500 px). Measured: 3.3e-6 and 6.3e-6 at most (RMS 5e-7, 8e-7); what is left
 * is the pixels' fourth-order averaging and the profile's third derivative across a bin, and
 * the float samples' rounding (6e-8). The sum over pixel centres errs by more than 1e-3 in some
 * bin of both, which the bound tells apart. (64 bins: 1.4e-5 at most; a centre outside the frame:
 * 4e-5 in its first bins, slivers; 1024 bins: bins with fewer than 3 pixel centres get none.) */
static void test_annular_flux_exact(void **state)
{
    (void)state;
    static double area[PC_MAX_BINS], mean_r2[PC_MAX_BINS], flux[PC_MAX_BINS], flux_err[PC_MAX_BINS];
    const double geo[2][3] = {{1001.3, 772.6, 747.0}, {300.7, 200.2, 1500.0}};
    /* the golden itself against the closed form, no clipping */
    const double a2 = AF_WIDTH * AF_WIDTH;
    assert_true(fabs(af_golden(1001.3, 772.6, 100, 103) /
                     (M_PI * AF_A * a2 * log((a2 + 103.0 * 103.0) / (a2 + 100.0 * 100.0))) - 1) < 1e-10);
    for (int g = 0; g < 2; g++) {
        const double cx = geo[g][0], cy = geo[g][1], r_max = geo[g][2];
        af_render(cx, cy);
        pc_frame f = frame_f32(af_frame, AF_W, AF_H, 1e30);
        pc_bin_annuli(&f, NULL, cx, cy, r_max, 256, 6.0, 1.0, 2.5, &tu_annuli);
        pc_annulus_geometry(cx, cy, AF_W, AF_H, tu_annuli.dr_px, 256, area, mean_r2);
        pc_annular_flux(&tu_annuli, area, mean_r2, flux, flux_err);
        double worst = 0, worst_sum = 0;
        uint32_t at = 0;
        for (uint32_t k = 0; k < 256; k++) {
            const double r1 = tu_annuli.dr_px * k, gold = af_golden(cx, cy, r1, r1 + tu_annuli.dr_px);
            assert_true(gold > 0);
            const double e = fabs(flux[k] / gold - 1), es = fabs(tu_annuli.sum[k] / gold - 1);
            if (e > worst) { worst = e; at = k; }
            if (es > worst_sum) worst_sum = es;
            assert_true(flux_err[k] > 0 && flux_err[k] < 1e-3 * flux[k]);
        }
        printf("  centre (%.1f, %.1f), r < %.0f px, 256 bins: exact flux err %.2e at most (bin %u), "
               "pixel-centre sums %.2e\n", cx, cy, r_max, worst, at, worst_sum);
        assert_true(worst <= 1e-5);
        assert_true(worst_sum > 1e-3);
    }
}

/* Hard inputs end with finite outputs or flags, never a crash. */
static void test_measure_hard_inputs(void **state)
{
    (void)state;
    pc_settings s;
    pc_settings_default(&s);
    s.bins = 64;
    pc_frame f = frame_f32(fbuf, W, H, 4095);
    /* all dark */
    for (int i = 0; i < W * H; i++) fbuf[i] = 0;
    assert_int_equal(pc_measure(tu_measurement(), &f, NULL, &s, &ws, &res), PC_ERR_NO_BEAM);
    assert_true(res.global_flags & PC_GFLAG_NO_BEAM);
    assert_result_finite(&res);
    /* all saturated */
    for (int i = 0; i < W * H; i++) fbuf[i] = 4095;
    assert_int_not_equal(pc_measure(tu_measurement(), &f, NULL, &s, &ws, &res), PC_OK);
    assert_result_finite(&res);
    s.center_given = 1; s.center_x_px = 80; s.center_y_px = 60;
    assert_int_not_equal(pc_measure(tu_measurement(), &f, NULL, &s, &ws, &res), PC_OK);
    assert_true(res.global_flags & PC_GFLAG_ALL_SATURATED);
    assert_int_equal(res.n_valid, 0);
    assert_result_finite(&res);
    /* centre outside the frame */
    render_spot_halo(fbuf, W, H, 80, 60, 3, 1e6, 8000, 4095, 1.0);
    s.center_x_px = -500; s.center_y_px = 3000;
    assert_int_not_equal(pc_measure(tu_measurement(), &f, NULL, &s, &ws, &res), PC_OK);
    assert_true(res.global_flags & PC_GFLAG_CENTER_OUTSIDE);
    assert_int_equal(res.n_valid, 0);
    assert_result_finite(&res);
    /* more bins than pixels of radius */
    s.center_given = 0;
    s.bins = PC_MAX_BINS;
    pc_status st = pc_measure(tu_measurement(), &f, NULL, &s, &ws, &res);
    assert_true(st == PC_OK || st == PC_ERR_NO_DATA);
    assert_true(res.global_flags & PC_GFLAG_TOO_FEW_RADII);
    assert_result_finite(&res);
    /* 1x1 and 2x3 images */
    pc_frame one = frame_f32(fbuf, 1, 1, 4095);
    s.bins = 8;
    assert_int_not_equal(pc_measure(tu_measurement(), &one, NULL, &s, &ws, &res), PC_OK);
    assert_result_finite(&res);
    s.center_given = 1; s.center_x_px = 0.5; s.center_y_px = 0.5;
    assert_int_not_equal(pc_measure(tu_measurement(), &one, NULL, &s, &ws, &res), PC_OK);
    assert_result_finite(&res);
    pc_frame tiny = frame_f32(fbuf, 2, 3, 4095);
    assert_int_not_equal(pc_measure(tu_measurement(), &tiny, NULL, &s, &ws, &res), PC_OK);
    assert_result_finite(&res);
    /* NaN and infinite samples in a float frame */
    render_spot_halo(fbuf, W, H, 80, 60, 3, 1e6, 8000, 4095, 1.0);
    fbuf[5000] = NAN; fbuf[6000] = INFINITY; fbuf[7000] = -INFINITY;
    s.center_given = 0; s.bins = 32;
    st = pc_measure(tu_measurement(), &f, NULL, &s, &ws, &res);
    assert_true(st == PC_OK || st == PC_ERR_NO_DATA);
    assert_result_finite(&res);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_settings_defaults_pass),
        cmocka_unit_test(test_settings_refuse_bad_values),
        cmocka_unit_test(test_settings_range_edges),
        cmocka_unit_test(test_frames_check),
        cmocka_unit_test(test_dark_stats_ignore_hot_pixels),
        cmocka_unit_test(test_dark_stats_u16_equals_reference),
        cmocka_unit_test(test_binning_counts_and_sums),
        cmocka_unit_test(test_binning_rejects_hot_dead_saturated),
        cmocka_unit_test(test_binning_u16_equals_f32),
        cmocka_unit_test(test_center_subpixel_saturated),
        cmocka_unit_test(test_center_with_noise_and_hot_pixels),
        cmocka_unit_test(test_center_none_in_flat_or_noise),
        cmocka_unit_test(test_center_fast_equals_reference),
        cmocka_unit_test(test_binning_fast_equals_reference),
        cmocka_unit_test(test_fit_hg_exact),
        cmocka_unit_test(test_fit_hg_uncertainty_calibrated),
        cmocka_unit_test(test_fit_tthg_exact),
        cmocka_unit_test(test_fit_hg_too_few_bins),
        cmocka_unit_test(test_measure_hard_inputs),
        cmocka_unit_test(test_annulus_geometry_exact),
        cmocka_unit_test(test_annular_flux_exact),
    };
    return cmocka_run_group_tests_name("pipeline", tests, NULL, NULL);
}
