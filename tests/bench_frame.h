/* The benchmarks' analytic frame: I(r) = A / (1 + (r/a)^2) about a centre inside the frame, each
 * pixel its area average (3x3 Gauss-Legendre, exact to ~1e-9 for this a), plus a constant dark.
 * Its integral over an annulus is pi A a^2 ln((a^2 + r2^2) / (a^2 + r1^2)), the golden value of
 * a bin's sum (tests/bench_pyfai.py computes it on its own). Header-only: bench_bin, bench_instr. */
#ifndef BENCH_FRAME_H
#define BENCH_FRAME_H
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define BF_W 2028
#define BF_H 1520
#define BF_CX 1001.3
#define BF_CY 772.6
#define BF_R_MAX 747.0     /* the largest circle inside the frame is 772.6 */
#define BF_A_DN 60000.0    /* the peak above the dark: no sample saturates (65535) */
#define BF_WIDTH_PX 60.0
#define BF_DARK_DN 100

static inline double bf_profile(double r2) { return BF_A_DN / (1.0 + r2 / (BF_WIDTH_PX * BF_WIDTH_PX)); }

/* Integral of the profile over [r1, r2), DN px^2. */
static inline double bf_annulus_integral(double r1, double r2)
{
    const double a2 = BF_WIDTH_PX * BF_WIDTH_PX;
    return M_PI * BF_A_DN * a2 * log((a2 + r2 * r2) / (a2 + r1 * r1));
}

/* frame (dark added, rounded) and dark, BF_W x BF_H, stride BF_W */
static inline void bf_render(uint16_t *frame, uint16_t *dark)
{
    static const double node[3] = {-0.7745966692414834, 0.0, 0.7745966692414834};
    static const double wt[3] = {5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0};
    for (uint32_t y = 0; y < BF_H; y++)
        for (uint32_t x = 0; x < BF_W; x++) {
            double v = 0;
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++) {
                    double dx = x + 0.5 + 0.5 * node[i] - BF_CX, dy = y + 0.5 + 0.5 * node[j] - BF_CY;
                    v += wt[i] * wt[j] * 0.25 * bf_profile(dx * dx + dy * dy);
                }
            frame[(size_t)y * BF_W + x] = (uint16_t)lround(v + BF_DARK_DN);
            dark[(size_t)y * BF_W + x] = BF_DARK_DN;
        }
}

/* The benches' baseline: every sample of both buffers read once, frame minus dark summed. */
static inline int64_t bf_plain_sum(const uint16_t *f, const uint16_t *d, size_t n)
{
    int64_t s = 0;
    for (size_t i = 0; i < n; i++) s += (int32_t)f[i] - (int32_t)d[i];
    return s;
}
#endif
