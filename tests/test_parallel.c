/* The pipeline on several threads (pc_parallel through firmware's pool, thread_pool.c) against
 * the one-thread reference path, on frames built here: 16-bit and float, with and without a
 * dark, robust binning on and off, a Bayer frame, and one with stuck clusters that sends the
 * centre search to its dense projections. Expected: every count and histogram cell identical
 * (integers), the centre identical (its sums are integers), and each binning sum within 1e-12
 * of the reference relative to the sum of its terms' magnitudes (the bands change the order of
 * summation alone: about 1e-16 per term of rounding). The whole measurement's p within 1e-9
 * relative (the fits amplify the sums' last bits, nothing else). Run under TSan in CI. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "test_noise.h"
#include "pc.h"
#include "thread_pool.h"

#define W 640
#define H 480
static uint16_t ubuf[W * H], udark[W * H];
static float fbuf[W * H], fdark[W * H];
static pc_workspace ws;
static pc_parallel par;
static pc_annuli ref_a[PC_MAX_CHANNELS], par_a[PC_MAX_CHANNELS];
static pc_annulus_hist ref_h[PC_MAX_CHANNELS], par_h[PC_MAX_CHANNELS];
static pc_measurement meas;
static pc_result res_ref, res_par;

static uint64_t rng_state = 0x9e3779b97f4a7c15ull;
static double urand(void) { return tn_uniform(&rng_state); }
static double nrand(void) { return tn_normal(&rng_state); }

/* A saturated spot of radius 6 at (cx, cy), a halo A / (1 + (r / 15)^2), shot-like noise, hot and
 * dead pixels; stuck: 3x3 clusters of saturated pixels spread over the frame as well. */
static void render(double cx, double cy, int stuck, uint32_t seed)
{
    rng_state = 0x9e3779b97f4a7c15ull ^ ((uint64_t)seed * 0x100000001b3ull);
    for (uint32_t y = 0; y < H; y++)
        for (uint32_t x = 0; x < W; x++) {
            double dx = x + 0.5 - cx, dy = y + 0.5 - cy, r = sqrt(dx * dx + dy * dy);
            double v = r < 6 ? 5000 : 3000.0 / (1.0 + (r / 15.0) * (r / 15.0));
            double d = 100 + 3 * nrand();
            v += d + sqrt(v + 9) * nrand();
            if (urand() < 1e-3) v = 4095;
            if (urand() < 1e-3) v = d;
            v = v < 0 ? 0 : v > 4095 ? 4095 : floor(v + 0.5);
            ubuf[y * W + x] = (uint16_t)v;
            fbuf[y * W + x] = (float)v;
            udark[y * W + x] = (uint16_t)floor(d + 0.5);
            fdark[y * W + x] = (float)floor(d + 0.5);
        }
    for (int i = 0; stuck && i < 40; i++) {
        uint32_t x0 = 3 + (uint32_t)(urand() * (W - 8)), y0 = 3 + (uint32_t)(urand() * (H - 8));
        for (uint32_t y = y0; y < y0 + 3; y++)
            for (uint32_t x = x0; x < x0 + 3; x++) {
                ubuf[y * W + x] = 4095;
                fbuf[y * W + x] = 4095;
            }
    }
}

static pc_frame frame_of(int f32, int dark)
{
    pc_frame f = {f32 ? (const void *)(dark ? fdark : fbuf) : (const void *)(dark ? udark : ubuf),
                  f32 ? PC_PIXFMT_F32 : PC_PIXFMT_U16, W, H, W, 4095};
    return f;
}

static void use_threads(uint32_t threads)
{
    par.run = fw_pool_run;
    par.ctx = NULL;
    par.threads = threads;
}

static int setup(void **state)
{
    (void)state;
    char err[256];
    return fw_pool_start(PC_MAX_THREADS, err, sizeof err);
}

static int teardown(void **state)
{
    (void)state;
    fw_pool_stop();
    return 0;
}

/* |a - b| within 1e-12 of the terms' magnitudes (bound: the sum of |terms|) */
static void near(double a, double b, double magnitude, const char *what, uint32_t k)
{
    if (!(fabs(a - b) <= 1e-12 * magnitude + 1e-300)) {
        fprintf(stderr, "%s[%u]: reference %.17g, threads %.17g, terms' magnitude %.3g\n", what, k,
                a, b, magnitude);
        fail();
    }
}

static void same_annuli(const pc_annuli *a, const pc_annuli *b)
{
    assert_int_equal(a->bins, b->bins);
    assert_int_equal(a->frames, b->frames);
    assert_memory_equal(a->count, b->count, a->bins * sizeof a->count[0]);
    assert_memory_equal(a->saturated, b->saturated, a->bins * sizeof a->saturated[0]);
    assert_memory_equal(a->outliers, b->outliers, a->bins * sizeof a->outliers[0]);
    for (uint32_t k = 0; k < a->bins; k++) {
        /* sum |v| <= sqrt(n sum v^2) and sum |v q| <= sqrt(sum v^2 sum q^2); q >= 0 */
        const double mag_v = sqrt((double)a->count[k] * a->sum_sq[k]);
        near(a->sum[k], b->sum[k], mag_v, "sum", k);
        near(a->sum_sq[k], b->sum_sq[k], a->sum_sq[k], "sum_sq", k);
        near(a->sum_r2[k], b->sum_r2[k], a->sum_r2[k], "sum_r2", k);
        near(a->sum_r4[k], b->sum_r4[k], a->sum_r4[k], "sum_r4", k);
        near(a->sum_v_r2[k], b->sum_v_r2[k], sqrt(a->sum_sq[k] * a->sum_r4[k]), "sum_v_r2", k);
    }
}

static void same_hist(const pc_annulus_hist *a, const pc_annulus_hist *b, uint32_t bins)
{
    assert_int_equal(a->windows, b->windows);
    assert_memory_equal(a->cells, b->cells, bins * sizeof a->cells[0]);
    assert_memory_equal(a->level, b->level, bins * sizeof a->level[0]);
    assert_memory_equal(a->slope, b->slope, bins * sizeof a->slope[0]);
    assert_memory_equal(a->half_width2, b->half_width2, bins * sizeof a->half_width2[0]);
}

/* Two frames (frame averaging) binned by the reference and by `threads` bands. */
static void check_mono(int f32, int with_dark, int robust, uint32_t threads, uint32_t bins)
{
    const pc_frame f = frame_of(f32, 0), d = frame_of(f32, 1);
    const pc_frame *dp = with_dark ? &d : NULL;
    use_threads(threads);
    pc_annuli_reset(&ref_a[0], 230, bins);
    pc_annuli_reset(&par_a[0], 230, bins);
    for (int frame = 0; frame < 2; frame++) {
        render(321.3 + frame, 239.7, 0, 7u + (uint32_t)frame);
        if (robust) {
            pc_bin_annuli_robust_add(&f, dp, 321.3, 239.7, 5, 1, 3, &ref_h[0], &ref_a[0]);
            pc_bin_annuli_add_parallel(&f, dp, 321.3, 239.7, 5, 1, 3, 1, &par_h[0], &par_a[0], &par);
            same_hist(&ref_h[0], &par_h[0], bins);
        } else {
            pc_bin_annuli_add(&f, dp, 321.3, 239.7, 5, 1, 3, &ref_a[0]);
            pc_bin_annuli_add_parallel(&f, dp, 321.3, 239.7, 5, 1, 3, 0, NULL, &par_a[0], &par);
        }
    }
    same_annuli(&ref_a[0], &par_a[0]);
}

static void bin_u16(void **state)
{
    (void)state;
    for (uint32_t t = 2; t <= PC_MAX_THREADS; t++)
        for (int robust = 0; robust < 2; robust++)
            for (int dark = 0; dark < 2; dark++) check_mono(0, dark, robust, t, 256);
    check_mono(0, 1, 1, 2, 64);
    check_mono(0, 1, 1, 3, 1024);
}

static void bin_f32(void **state)
{
    (void)state;
    for (uint32_t t = 2; t <= PC_MAX_THREADS; t++)
        for (int robust = 0; robust < 2; robust++) check_mono(1, 1, robust, t, 256);
}

/* The windows found: the robust case above compares something (not every bin windowless). */
static void robust_has_windows(void **state)
{
    (void)state;
    check_mono(0, 1, 1, 2, 256);
    assert_true(par_h[0].windows > 100);
    assert_true(par_a[0].count[100] > 0);
}

static void bin_cfa(void **state)
{
    (void)state;
    for (int f32 = 0; f32 < 2; f32++)
        for (int robust = 0; robust < 2; robust++)
            for (uint32_t t = 2; t <= PC_MAX_THREADS; t++) {
                render(300.6, 250.2, 0, 11);
                const pc_frame f = frame_of(f32, 0), d = frame_of(f32, 1);
                use_threads(t);
                pc_annulus_hist *rh[3] = {&ref_h[0], &ref_h[1], &ref_h[2]};
                pc_annulus_hist *ph[3] = {&par_h[0], &par_h[1], &par_h[2]};
                pc_annuli *ra[3] = {&ref_a[0], &ref_a[1], &ref_a[2]};
                pc_annuli *pa[3] = {&par_a[0], &par_a[1], &par_a[2]};
                for (int ch = 0; ch < 3; ch++) {
                    pc_annuli_reset(ra[ch], 200, 128);
                    pc_annuli_reset(pa[ch], 200, 128);
                }
                pc_bin_annuli_cfa_add(&f, &d, PC_CFA_RGGB, 300.6, 250.2, 5, 1, 3, robust, rh, ra);
                pc_bin_annuli_cfa_add_parallel(&f, &d, PC_CFA_RGGB, 300.6, 250.2, 5, 1, 3, robust,
                                               ph, pa, &par);
                for (int ch = 0; ch < 3; ch++) {
                    same_annuli(ra[ch], pa[ch]);
                    if (robust) same_hist(rh[ch], ph[ch], 128);
                }
                if (robust) assert_true(ph[1]->windows > 50);
            }
}

static void same_center(const pc_center *a, const pc_center *b)
{
    assert_int_equal(a->found, b->found);
    assert_memory_equal(&a->x_px, &b->x_px, sizeof a->x_px);
    assert_memory_equal(&a->y_px, &b->y_px, sizeof a->y_px);
    assert_memory_equal(&a->err_px, &b->err_px, sizeof a->err_px);
    assert_memory_equal(&a->spot_radius_px, &b->spot_radius_px, sizeof a->spot_radius_px);
    assert_memory_equal(&a->spot_total_dn, &b->spot_total_dn, sizeof a->spot_total_dn);
    assert_int_equal(a->spot_saturated_px, b->spot_saturated_px);
}

static void center(void **state)
{
    (void)state;
    pc_settings s;
    pc_settings_default(&s);
    for (int stuck = 0; stuck < 2; stuck++)
        for (int dark = 0; dark < 2; dark++)
            for (uint32_t t = 2; t <= PC_MAX_THREADS; t++) {
                render(400.4 - 90 * stuck, 130.8 + 200 * stuck, stuck, 3u + (uint32_t)stuck);
                const pc_frame f = frame_of(0, 0), d = frame_of(0, 1);
                pc_center a, b;
                ws.parallel = NULL;
                assert_int_equal(pc_find_center(&f, dark ? &d : NULL, &s, &ws, &a), PC_OK);
                use_threads(t);
                ws.parallel = &par;
                assert_int_equal(pc_find_center(&f, dark ? &d : NULL, &s, &ws, &b), PC_OK);
                ws.parallel = NULL;
                same_center(&a, &b);
                assert_true(fabs(a.x_px - (400.4 - 90 * stuck)) < 0.5);
                assert_true(fabs(a.y_px - (130.8 + 200 * stuck)) < 0.5);
            }
}

/* The scalar path's centre (a Bayer frame through pc_find_center_cfa, a float frame): the same
 * on every thread count (the frames here put no sample within rounding of the level). */
static void center_scalar(void **state)
{
    (void)state;
    pc_settings s;
    pc_settings_default(&s);
    const double scale[PC_MAX_CHANNELS] = {1.0, 0.8, 1.3};
    for (int f32 = 0; f32 < 2; f32++)
        for (int colour = 0; colour < 2; colour++)
            for (uint32_t t = 2; t <= PC_MAX_THREADS; t++) {
                render(250.3 + 40 * colour, 300.2 - 50 * f32, 0, 21u + (uint32_t)f32);
                const pc_frame f = frame_of(f32, 0), d = frame_of(f32, 1);
                s.cfa = colour ? PC_CFA_GRBG : PC_CFA_MONO;
                pc_center a, b;
                ws.parallel = NULL;
                assert_int_equal(pc_find_center_cfa(&f, &d, &s, scale, &ws, &a), PC_OK);
                use_threads(t);
                ws.parallel = &par;
                assert_int_equal(pc_find_center_cfa(&f, &d, &s, scale, &ws, &b), PC_OK);
                ws.parallel = NULL;
                same_center(&a, &b);
                assert_true(fabs(a.x_px - (250.3 + 40 * colour)) < 0.5);
                assert_true(fabs(a.y_px - (300.2 - 50 * f32)) < 0.5);
            }
}

/* The whole single-frame measurement, robust binning on (the default) and off. */
static void measure(void **state)
{
    (void)state;
    render(320.2, 240.9, 0, 5);
    const pc_frame f = frame_of(0, 0), d = frame_of(0, 1);
    for (int robust = 0; robust < 2; robust++) {
        pc_settings s;
        pc_settings_default(&s);
        s.depth_mm = 50;
        s.pixel_mm = 0.05;
        s.robust_annuli = robust;
        s.bins = 64;
        ws.parallel = NULL;
        pc_status a = pc_measure(&meas, &f, &d, &s, &ws, &res_ref);
        use_threads(2);
        ws.parallel = &par;
        pc_status b = pc_measure(&meas, &f, &d, &s, &ws, &res_par);
        ws.parallel = NULL;
        assert_int_equal(a, b);
        assert_int_equal(res_ref.bins, res_par.bins);
        assert_int_equal(res_ref.global_flags, res_par.global_flags);
        uint32_t valid = 0;
        for (uint32_t k = 0; k < res_ref.bins; k++) {
            assert_int_equal(res_ref.valid[k], res_par.valid[k]);
            valid += res_ref.valid[k] != 0;
            assert_true(fabs(res_ref.p[k] - res_par.p[k]) <= 1e-9 * fabs(res_ref.p[k]) + 1e-300);
        }
        assert_true(valid > 20);
    }
}

/* The pool runs each part exactly once, for more parts than threads too. */
static uint32_t part_calls[16];
static void count_part(void *arg, uint32_t part, uint32_t parts)
{
    (void)arg;
    (void)parts;
    part_calls[part]++; /* each part on one thread: no two threads write one entry */
}

static void pool_parts(void **state)
{
    (void)state;
    for (uint32_t parts = 1; parts <= 16; parts++) {
        memset(part_calls, 0, sizeof part_calls);
        fw_pool_run(NULL, count_part, NULL, parts);
        for (uint32_t i = 0; i < 16; i++) assert_int_equal(part_calls[i], i < parts ? 1 : 0);
    }
    assert_int_equal(fw_pool_threads(), PC_MAX_THREADS);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(pool_parts),  cmocka_unit_test(bin_u16),
        cmocka_unit_test(bin_f32),     cmocka_unit_test(robust_has_windows),
        cmocka_unit_test(bin_cfa),     cmocka_unit_test(center),
        cmocka_unit_test(center_scalar),
        cmocka_unit_test(measure),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
