/* Annular binning, the hot path: one pass over the frame, no division and no sqrt per pixel
 * (one sqrt per row bounds the circle). Bins are tracked incrementally against squared edges.
 * Rejected: saturated pixels (counted as saturation when a 4-neighbour is saturated too, as an
 * outlier when alone, which is how a hot pixel shows), and hot or dead pixels that stand out
 * of all four neighbours by more than outlier_sigma times the noise (docs/PHYSICS.md "Dynamic range").
 * The robust variant adds a first pass, a histogram per bin, and rejects what lies outside each
 * annulus's window: defects whose neighbours are defects too (clusters, dense defects). */
#include <math.h>
#include <string.h>
#include "pc_internal.h"

typedef struct {
    double cx, cy, r2_max, k2;       /* k2: outlier_sigma^2 * 2 (two noisy samples compared) */
    double var_read, gain, sat;
    uint32_t bins;
    const double *edge2;             /* bins + 1 squared edges */
    const pc_annulus_hist *win;      /* the robust windows; NULL: neighbour test alone */
    uint32_t reference;              /* 1: the plain scalar kernels (pc_annuli.reference_kernel) */
} bin_ctx;

/* Sum one usable sample into bin k; q = r^2 - edge2[k] keeps the r^2 sums well conditioned. */
static inline void accumulate(pc_annuli *a, uint32_t k, double v, double q)
{
    a->sum[k] += v;
    a->sum_sq[k] += v * v;
    a->sum_r2[k] += q;
    a->sum_r4[k] += q * q;
    a->sum_v_r2[k] += v * q;
    a->count[k]++;
}

static inline int stands_out(double v, double lo, double hi, const bin_ctx *c)
{
    /* the noise of a normal pixel at the neighbours' level, not at v: a test scaled by v itself
     * would keep noisy hot pixels more often above their neighbours than below, a bias */
    if (v > hi) {
        double d = v - hi, var = c->var_read + c->gain * (hi > 0 ? hi : 0);
        return d * d > c->k2 * var;
    }
    if (v < lo) {
        double d = lo - v, var = c->var_read + c->gain * (lo > 0 ? lo : 0);
        return d * d > c->k2 * var;
    }
    return 0;
}

/* The row kernel, once per sample type: T is the sample type of frame and dark. */
#define DEFINE_BIN_ROW(NAME, T)                                                                    \
    static void NAME(const T *f, const T *d, size_t stride, uint32_t width, uint32_t height,       \
                     uint32_t y, uint32_t x0, uint32_t x1, const bin_ctx *c, pc_annuli *a)         \
    {                                                                                              \
        const T *row = f + (size_t)y * stride, *drow = d ? d + (size_t)y * stride : NULL;          \
        const int inner_row = y > 0 && y + 1 < height && c->k2 > 0;                                \
        const double dy = (double)y + 0.5 - c->cy, dy2 = dy * dy;                                  \
        uint32_t k = 0;                                                                            \
        double v_left = NAN; /* the previous usable sample: a pixel close to it cannot stand out */ \
        for (uint32_t x = x0; x < x1; x++) {                                                       \
            const double dx = (double)x + 0.5 - c->cx, r2 = dx * dx + dy2;                         \
            if (r2 >= c->r2_max) continue;                                                         \
            while (k > 0 && r2 < c->edge2[k]) k--;                                                 \
            while (k + 1 < c->bins && r2 >= c->edge2[k + 1]) k++;                                  \
            const double raw = (double)row[x];                                                     \
            const double q = r2 - c->edge2[k];                                                     \
            if (!(raw < c->sat)) {                                                                 \
                /* stuck: its window lies wholly below saturation */                               \
                if (c->win && c->win->level[k] + c->win->slope[k] * q +                            \
                                      sqrt(c->win->half_width2[k]) +                               \
                                      (drow ? (double)drow[x] : 0.0) < c->sat) {                   \
                    a->outliers[k]++;                                                              \
                    continue;                                                                      \
                }                                                                                  \
                int neighbour_sat = (x > 0 && !((double)row[x - 1] < c->sat)) ||                   \
                                    (x + 1 < width && !((double)row[x + 1] < c->sat)) ||           \
                                    (y > 0 && !((double)row[x - stride] < c->sat)) ||              \
                                    (y + 1 < height && !((double)row[x + stride] < c->sat));       \
                if (neighbour_sat) a->saturated[k]++; else a->outliers[k]++;                       \
                continue;                                                                          \
            }                                                                                      \
            const double v = drow ? raw - (double)drow[x] : raw;                                   \
            if (c->win) {                                                                          \
                const double dv = v - (c->win->level[k] + c->win->slope[k] * q);                   \
                if (dv * dv > c->win->half_width2[k]) { a->outliers[k]++; continue; }              \
            }                                                                                      \
            const double dl = v - v_left, var_l = c->var_read + c->gain * (v_left > 0 ? v_left : 0); \
            const int near_left = dl * dl <= c->k2 * var_l;                                        \
            if (inner_row && x > 0 && x + 1 < width && !near_left) {                               \
                double n0 = (double)row[x - 1], n1 = (double)row[x + 1];                           \
                double n2 = (double)row[x - stride], n3 = (double)row[x + stride];                 \
                if (drow) {                                                                        \
                    n0 -= (double)drow[x - 1]; n1 -= (double)drow[x + 1];                          \
                    n2 -= (double)drow[x - stride]; n3 -= (double)drow[x + stride];                \
                }                                                                                  \
                double lo = n0 < n1 ? n0 : n1, hi = n0 < n1 ? n1 : n0;                             \
                lo = n2 < lo ? n2 : lo; hi = n2 > hi ? n2 : hi;                                    \
                lo = n3 < lo ? n3 : lo; hi = n3 > hi ? n3 : hi;                                    \
                if (stands_out(v, lo, hi, c)) { a->outliers[k]++; continue; }                      \
            }                                                                                      \
            if (!isfinite(v)) { a->outliers[k]++; continue; }                                      \
            v_left = v;                                                                            \
            accumulate(a, k, v, q);                                                                \
        }                                                                                          \
    }

DEFINE_BIN_ROW(bin_row_u16_reference, uint16_t)
DEFINE_BIN_ROW(bin_row_f32, float)

/* The histogram's noise units: u(v) has unit noise for shot plus read noise, u = v / s0 below 0
 * and (2 / g) (sqrt(s0^2 + g v) - s0) above (s0^2 the read variance, g the gain, DN per e-). */
typedef struct {
    double s0, s0sq, g, u_lo, cell_u, inv_cell_u, inv_s0, two_over_g;
    int32_t cell_v[PC_HIST_CELLS + 1]; /* 16-bit path: cell j holds the integer v in [cell_v[j], cell_v[j + 1]) */
} hist_ctx;

static inline double u_of_v(double v, const hist_ctx *h)
{
    return v < 0 ? v * h->inv_s0 : (sqrt(h->s0sq + h->g * v) - h->s0) * h->two_over_g;
}

static inline double v_of_u(double u, const hist_ctx *h)
{
    return u < 0 ? u * h->s0 : h->s0 * u + 0.25 * h->g * u * u;
}

#define DEFINE_HIST_ROW(NAME, T)                                                                   \
    static void NAME(const T *f, const T *d, size_t stride, uint32_t y, uint32_t x0, uint32_t x1,  \
                     const bin_ctx *c, const hist_ctx *h, pc_annulus_hist *o)                      \
    {                                                                                              \
        const T *row = f + (size_t)y * stride, *drow = d ? d + (size_t)y * stride : NULL;          \
        const double dy = (double)y + 0.5 - c->cy, dy2 = dy * dy;                                  \
        uint32_t k = 0;                                                                            \
        for (uint32_t x = x0; x < x1; x++) {                                                       \
            const double dx = (double)x + 0.5 - c->cx, r2 = dx * dx + dy2;                         \
            if (r2 >= c->r2_max) continue;                                                         \
            while (k > 0 && r2 < c->edge2[k]) k--;                                                 \
            while (k + 1 < c->bins && r2 >= c->edge2[k + 1]) k++;                                  \
            const double raw = (double)row[x];                                                     \
            uint32_t cell = PC_HIST_CELLS - 1;                                                     \
            if (raw < c->sat) {                                                                    \
                const double v = drow ? raw - (double)drow[x] : raw;                               \
                if (!isfinite(v)) continue;                                                        \
                const double t = (u_of_v(v, h) - h->u_lo) * h->inv_cell_u + 1.0;                   \
                cell = t < 1.0 ? 0 : t < (double)(PC_HIST_CELLS - 1) ? (uint32_t)t : cell;         \
            } else if (isnan(raw)) {                                                               \
                continue;                                                                          \
            }                                                                                      \
            /* the outer half: r^2 past the middle of the bin's r^2 */                             \
            o->cells[k][r2 + r2 >= c->edge2[k] + c->edge2[k + 1]][cell]++;                         \
        }                                                                                          \
    }

DEFINE_HIST_ROW(hist_row_u16_reference, uint16_t)
DEFINE_HIST_ROW(hist_row_f32, float)

/* ---- the fast row kernels for 16-bit frames ----
 * The same decisions as the reference kernels, sample for sample, with the per-pixel work cut
 * down: a bin's sums are kept in registers while the row stays in it (the reference's six
 * read-modify-writes of memory per pixel, each waiting on the previous pixel's, are one flush per
 * run of pixels in a bin); sum v and sum v^2 in int64 (exact, as the reference's doubles are below
 * 2^53); the bin is tested against its two squared edges only; the neighbour test's bound
 * k2 var(v_left) computed once per usable sample; the robust histogram's cell found from integer
 * cell boundaries (no sqrt per pixel) and counted once per run of equal cells. The r^2 moments
 * differ from the reference's by summation order alone (tests/test_pipeline.c states the
 * tolerance). The reference kernels stay, selected by pc_annuli.reference_kernel; float frames
 * always take them. */

/* Samples at or above this are saturated (raw < sat as the reference compares, for integers). */
static inline int32_t sat_u16(double sat)
{
    return sat > 65536.0 ? 65536 : sat > 0.0 ? (int32_t)ceil(sat) : 0;
}

/* The reference's whole decision on the saturated sample at x in bin k (its q given): counted as
 * an outlier or as saturation. */
static void saturated_u16(const uint16_t *row, const uint16_t *drow, size_t stride, uint32_t width,
                          int has_up, int has_down, uint32_t x, uint32_t k, double q,
                          const bin_ctx *c, pc_annuli *a)
{
    if (c->win && c->win->level[k] + c->win->slope[k] * q + sqrt(c->win->half_width2[k]) +
                          (drow ? (double)drow[x] : 0.0) < c->sat) {
        a->outliers[k]++;
        return;
    }
    int neighbour_sat = (x > 0 && !((double)row[x - 1] < c->sat)) ||
                        (x + 1 < width && !((double)row[x + 1] < c->sat)) ||
                        (has_up && !((double)row[x - stride] < c->sat)) ||
                        (has_down && !((double)row[x + stride] < c->sat));
    if (neighbour_sat) a->saturated[k]++; else a->outliers[k]++;
}

/* The reference's four-neighbour test of v at x (an inner pixel of an inner row). */
static int stands_out_u16(const uint16_t *row, const uint16_t *drow, size_t stride, uint32_t x,
                          double v, const bin_ctx *c)
{
    double n0 = (double)row[x - 1], n1 = (double)row[x + 1];
    double n2 = (double)row[x - stride], n3 = (double)row[x + stride];
    if (drow) {
        n0 -= (double)drow[x - 1]; n1 -= (double)drow[x + 1];
        n2 -= (double)drow[x - stride]; n3 -= (double)drow[x + stride];
    }
    double lo = n0 < n1 ? n0 : n1, hi = n0 < n1 ? n1 : n0;
    lo = n2 < lo ? n2 : lo; hi = n2 > hi ? n2 : hi;
    lo = n3 < lo ? n3 : lo; hi = n3 > hi ? n3 : hi;
    return stands_out(v, lo, hi, c);
}

/* A bin's sums while the row is in it. */
typedef struct {
    int64_t n, s_v, s_vv;
    double s_q, s_qq, s_vq;
} bin_run;

static inline void flush_run(pc_annuli *a, uint32_t k, bin_run *r)
{
    if (r->n) {
        a->count[k] += (uint32_t)r->n;
        a->sum[k] += (double)r->s_v;
        a->sum_sq[k] += (double)r->s_vv;
        a->sum_r2[k] += r->s_q;
        a->sum_r4[k] += r->s_qq;
        a->sum_v_r2[k] += r->s_vq;
    }
    *r = (bin_run){0, 0, 0, 0, 0, 0};
}

/* Inlined once per (dark, windows) pair, so the loop tests neither. */
#if defined(__GNUC__)
#define PC_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define PC_ALWAYS_INLINE inline
#endif
static PC_ALWAYS_INLINE void bin_row_u16_run(const uint16_t *f, const uint16_t *d, size_t stride,
                                             uint32_t width, uint32_t height, uint32_t y,
                                             uint32_t x0, uint32_t x1, const bin_ctx *c,
                                             pc_annuli *a, const int with_dark,
                                             const int with_window)
{
    const uint16_t *row = f + (size_t)y * stride, *drow = with_dark ? d + (size_t)y * stride : NULL;
    const int has_up = y > 0, has_down = y + 1 < height;
    const int inner_row = has_up && has_down && c->k2 > 0;
    const double dy = (double)y + 0.5 - c->cy, dy2 = dy * dy;
    const int32_t sat = sat_u16(c->sat);
    /* the current bin k: [lo2, hi2) in r^2 and its window (none: level 0, width infinite) */
    uint32_t k = 0;
    double lo2 = 1, hi2 = 0, level = 0, slope = 0, hw2 = INFINITY;
    /* the previous usable sample; left_floor: at most the reference's k2 var_l at its level, so
     * that (v - v_left)^2 <= left_floor is "near" without computing var_l: var_l at v_left
     * itself after a bin change, else bin_floor, var_l at the lowest sample the bin's window
     * lets through (var_read alone without a window or for a gain below 0) */
    double v_left = NAN, left_floor = -1, bin_floor = -1;
    const int floor_ok = c->gain >= 0;
    bin_run run = {0, 0, 0, 0, 0, 0};
    double xh = (double)x0 + 0.5;      /* (double)x + 0.5, exactly */
    for (uint32_t x = x0; x < x1; x++, xh += 1.0) {
        const double dx = xh - c->cx, r2 = dx * dx + dy2;
        if (!(r2 >= lo2 && r2 < hi2)) {
            flush_run(a, k, &run);
            if (!(r2 < c->r2_max)) {
                lo2 = 1, hi2 = 0;
                if (dx < 0) continue;
                break;
            }
            while (k > 0 && r2 < c->edge2[k]) k--;
            while (k + 1 < c->bins && r2 >= c->edge2[k + 1]) k++;
            lo2 = c->edge2[k];
            hi2 = c->edge2[k + 1];
            double v_floor = 0;
            if (with_window) {
                level = c->win->level[k];
                slope = c->win->slope[k];
                hw2 = c->win->half_width2[k];
                const double l_min = level + (slope < 0 ? slope * (hi2 - lo2) : 0);
                v_floor = hw2 < INFINITY ? l_min - sqrt(hw2) * (1 + 1e-12) - 1e-9 * fabs(l_min) - 1e-6 : 0;
                if (!(v_floor > 0)) v_floor = 0;
            }
            bin_floor = floor_ok ? c->k2 * (c->var_read + c->gain * v_floor) * (1 - 1e-12) : -1;
            left_floor = c->k2 * (c->var_read + c->gain * (v_left > 0 ? v_left : 0));
        }
        const double q = r2 - lo2;
        const int32_t raw = row[x], v = raw - (with_dark ? (int32_t)drow[x] : 0);
        if (raw >= sat) {
            saturated_u16(row, drow, stride, width, has_up, has_down, x, k, q, c, a);
            continue;
        }
        const double vd = (double)v;
        if (with_window) {
            const double dv = vd - (level + slope * q);
            if (dv * dv > hw2) { a->outliers[k]++; continue; }
        }
        const double dl = vd - v_left;
        if (!(dl * dl <= left_floor) &&
            !(dl * dl <= c->k2 * (c->var_read + c->gain * (v_left > 0 ? v_left : 0))) &&
            inner_row && x > 0 && x + 1 < width && stands_out_u16(row, drow, stride, x, vd, c)) {
            a->outliers[k]++;
            continue;
        }
        v_left = vd;
        left_floor = bin_floor;
        run.n++;
        run.s_v += v;
        run.s_vv += (int64_t)v * v;
        run.s_q += q;
        run.s_qq += q * q;
        run.s_vq += vd * q;
    }
    flush_run(a, k, &run);
}

static void bin_row_u16_fast(const uint16_t *f, const uint16_t *d, size_t stride, uint32_t width,
                             uint32_t height, uint32_t y, uint32_t x0, uint32_t x1,
                             const bin_ctx *c, pc_annuli *a)
{
    if (d && c->win) bin_row_u16_run(f, d, stride, width, height, y, x0, x1, c, a, 1, 1);
    else if (d) bin_row_u16_run(f, d, stride, width, height, y, x0, x1, c, a, 1, 0);
    else if (c->win) bin_row_u16_run(f, d, stride, width, height, y, x0, x1, c, a, 0, 1);
    else bin_row_u16_run(f, d, stride, width, height, y, x0, x1, c, a, 0, 0);
}

static void bin_row_u16(const uint16_t *f, const uint16_t *d, size_t stride, uint32_t width,
                        uint32_t height, uint32_t y, uint32_t x0, uint32_t x1, const bin_ctx *c,
                        pc_annuli *a)
{
    if (c->reference)
        bin_row_u16_reference(f, d, stride, width, height, y, x0, x1, c, a);
    else
        bin_row_u16_fast(f, d, stride, width, height, y, x0, x1, c, a);
}

/* The reference's histogram cell of a finite unsaturated sample. */
static uint32_t cell_of_v(double v, const hist_ctx *h)
{
    const double t = (u_of_v(v, h) - h->u_lo) * h->inv_cell_u + 1.0;
    return t < 1.0 ? 0 : t < (double)(PC_HIST_CELLS - 1) ? (uint32_t)t : PC_HIST_CELLS - 1;
}

/* cell_v: the smallest integer sample of each cell by bisection on cell_of_v (which rises with
 * v), so the 16-bit histogram pass needs no sqrt per pixel. */
static void hist_prepare_u16(hist_ctx *h)
{
    h->cell_v[0] = INT32_MIN;
    h->cell_v[PC_HIST_CELLS] = INT32_MAX;
    for (uint32_t j = 1; j < PC_HIST_CELLS; j++) {
        int32_t lo = -65536, hi = 65536; /* the smallest v in (lo, hi] with cell >= j */
        if (cell_of_v((double)hi, h) < j) { h->cell_v[j] = hi + 1; continue; }
        if (cell_of_v((double)lo, h) >= j) { h->cell_v[j] = lo; continue; }
        while (hi - lo > 1) {
            const int32_t mid = lo + (hi - lo) / 2;
            if (cell_of_v((double)mid, h) >= j) hi = mid; else lo = mid;
        }
        h->cell_v[j] = hi;
    }
}

/* Half-bin j's inner edge in r^2: each bin split where r^2 + r^2 >= edge2[k] + edge2[k + 1], as
 * in the reference. */
static inline double half_edge2(const bin_ctx *c, uint32_t j)
{
    return (j & 1u) ? (c->edge2[j >> 1] + c->edge2[(j >> 1) + 1]) * 0.5 : c->edge2[j >> 1];
}

/* The histogram pass: the row in runs of one half-bin (j: bin j / 2, its outer half j & 1), the
 * cell from cell_v, a cell's count added once per run of samples in it. */
static PC_ALWAYS_INLINE void hist_row_u16_run(const uint16_t *f, const uint16_t *d, size_t stride,
                                              uint32_t y, uint32_t x0, uint32_t x1,
                                              const bin_ctx *c, const hist_ctx *h,
                                              pc_annulus_hist *o, const int with_dark)
{
    const uint16_t *row = f + (size_t)y * stride, *drow = with_dark ? d + (size_t)y * stride : NULL;
    const double dy = (double)y + 0.5 - c->cy, dy2 = dy * dy;
    const int32_t sat = sat_u16(c->sat);
    const uint32_t halves = 2 * c->bins;
    uint32_t j = 0, cell = 0, run_cell = 0, run = 0;
    uint32_t cell_lo = 0, cell_span = 0; /* run_cell's samples: v - cell_lo < cell_span (mod 2^32) */
    uint32_t *cells = o->cells[0][0];
    double lo2 = 1, hi2 = 0;
    double xh = (double)x0 + 0.5;
    for (uint32_t x = x0; x < x1; x++, xh += 1.0) {
        const double dx = xh - c->cx, r2 = dx * dx + dy2;
        if (!(r2 >= lo2 && r2 < hi2)) {
            cells[run_cell] += run;
            run = 0;
            if (!(r2 < c->r2_max)) {
                lo2 = 1, hi2 = 0;
                if (dx < 0) continue;
                break;
            }
            while (j > 0 && r2 < half_edge2(c, j)) j--;
            while (j + 1 < halves && r2 >= half_edge2(c, j + 1)) j++;
            lo2 = half_edge2(c, j);
            hi2 = half_edge2(c, j + 1);
            cells = o->cells[j >> 1][j & 1u];
        }
        const int32_t raw = row[x], v = raw - (with_dark ? (int32_t)drow[x] : 0);
        if (raw >= sat || (uint32_t)v - cell_lo >= cell_span) {
            cells[run_cell] += run;
            run = 0;
            if (raw >= sat) {
                run_cell = PC_HIST_CELLS - 1;
                cell_span = 0; /* the next sample looks again */
            } else {
                while (v < h->cell_v[cell]) cell--;
                while (v >= h->cell_v[cell + 1]) cell++;
                run_cell = cell;
                cell_lo = (uint32_t)h->cell_v[cell];
                cell_span = (uint32_t)h->cell_v[cell + 1] - cell_lo;
            }
        }
        run++;
    }
    cells[run_cell] += run;
}

static void hist_row_u16_fast(const uint16_t *f, const uint16_t *d, size_t stride, uint32_t y,
                              uint32_t x0, uint32_t x1, const bin_ctx *c, const hist_ctx *h,
                              pc_annulus_hist *o)
{
    if (d) hist_row_u16_run(f, d, stride, y, x0, x1, c, h, o, 1);
    else hist_row_u16_run(f, d, stride, y, x0, x1, c, h, o, 0);
}

static void hist_row_u16(const uint16_t *f, const uint16_t *d, size_t stride, uint32_t y,
                         uint32_t x0, uint32_t x1, const bin_ctx *c, const hist_ctx *h,
                         pc_annulus_hist *o)
{
    if (c->reference)
        hist_row_u16_reference(f, d, stride, y, x0, x1, c, h, o);
    else
        hist_row_u16_fast(f, d, stride, y, x0, x1, c, h, o);
}

/* The p-quantile of one half's histogram in u; 0 in *inside when it falls outside the range. */
static double quantile_u(const uint32_t *cells, double n, double p, const hist_ctx *h, int *inside)
{
    const double target = p * n;
    double cum = 0;
    for (uint32_t i = 0; i < PC_HIST_CELLS; i++) {
        const double next = cum + (double)cells[i];
        if (next > target) {
            if (i == 0 || i == PC_HIST_CELLS - 1) break;
            return h->u_lo + ((double)(i - 1) + (target - cum) / (double)cells[i]) * h->cell_u;
        }
        cum = next;
    }
    *inside = 0;
    return 0;
}

/* Fewest samples in a half-annulus for its quartiles to mean something. */
#define HIST_MIN_SAMPLES 16

/* Each bin's window from its two halves' medians and quartiles. */
static void windows_from_hist(pc_annulus_hist *o, const bin_ctx *c, const hist_ctx *h,
                              double outlier_sigma)
{
    o->windows = 0;
    for (uint32_t k = 0; k < c->bins; k++) {
        o->level[k] = 0;
        o->slope[k] = 0;
        o->half_width2[k] = INFINITY;
        double med[2], iqr[2];
        int inside = 1;
        for (int half = 0; half < 2 && inside; half++) {
            const uint32_t *cells = o->cells[k][half];
            double n = 0;
            for (uint32_t i = 0; i < PC_HIST_CELLS; i++) n += (double)cells[i];
            if (n < HIST_MIN_SAMPLES) { inside = 0; break; }
            const double q1 = v_of_u(quantile_u(cells, n, 0.25, h, &inside), h);
            med[half] = v_of_u(quantile_u(cells, n, 0.5, h, &inside), h);
            iqr[half] = v_of_u(quantile_u(cells, n, 0.75, h, &inside), h) - q1;
        }
        if (!inside) continue;
        /* each half's median sits at its middle in r^2: a quarter and three quarters across */
        const double span = c->edge2[k + 1] - c->edge2[k];
        const double slope = (med[1] - med[0]) / (0.5 * span);
        const double top = med[0] > med[1] ? med[0] : med[1];
        const double noise = sqrt(h->s0sq + h->g * (top > 0 ? top : 0));
        double spread = (iqr[0] > iqr[1] ? iqr[0] : iqr[1]) / 1.349; /* a Gaussian's IQR in sigma */
        if (spread < noise) spread = noise;
        const double w = outlier_sigma * spread + h->cell_u * noise; /* plus a cell of the histogram */
        o->level[k] = med[0] - slope * 0.25 * span;
        o->slope[k] = slope;
        o->half_width2[k] = w * w;
        o->windows++;
    }
}

void pc_annuli_reset(pc_annuli *out, double r_max_px, uint32_t bins)
{
    memset(out, 0, sizeof *out);
    if (bins < 1) bins = 1;
    if (bins > PC_MAX_BINS) bins = PC_MAX_BINS;
    if (!(r_max_px > 0.0) || !isfinite(r_max_px)) r_max_px = 1.0;
    out->bins = bins;
    out->dr_px = r_max_px / (double)bins;
}

/* Rows the histogram pass reads: every one (1) or every other (2). */
#ifndef HIST_ROW_STEP
#define HIST_ROW_STEP 2
#endif

/* The rows' spans inside r_max; hist NULL: the binning pass (with c->win's windows), else the
 * histogram pass into hist. */
/* The columns [x0, x1) of row y that the circle r2_max can reach (one sqrt a row); 0: none. */
static int row_span(const bin_ctx *c, uint32_t y, uint32_t w, uint32_t *x0, uint32_t *x1)
{
    double dy = (double)y + 0.5 - c->cy;
    double span2 = c->r2_max - dy * dy;
    if (span2 <= 0.0) return 0;
    double span = sqrt(span2);
    double lo = floor(c->cx - span - 0.5), hi = ceil(c->cx + span + 0.5);
    if (lo < 0.0) lo = 0.0;
    if (hi > (double)w) hi = (double)w;
    if (hi <= lo) return 0;
    *x0 = (uint32_t)lo;
    *x1 = (uint32_t)hi;
    return 1;
}

static void for_rows(const pc_frame *frame, const pc_frame *dark, const bin_ctx *c,
                     const hist_ctx *h, pc_annulus_hist *hist, pc_annuli *out)
{
    const uint32_t w = frame->width, hgt = frame->height;
    const uint32_t step = hist ? HIST_ROW_STEP : 1;
    for (uint32_t y = 0; y < hgt; y += step) {
        uint32_t x0, x1;
        if (!row_span(c, y, w, &x0, &x1)) continue;
        const int u16 = frame->format == PC_PIXFMT_U16;
        const void *fd = frame->data, *dd = dark ? dark->data : NULL;
        if (hist && u16)
            hist_row_u16(fd, dd, frame->stride, y, x0, x1, c, h, hist);
        else if (hist)
            hist_row_f32(fd, dd, frame->stride, y, x0, x1, c, h, hist);
        else if (u16)
            bin_row_u16(fd, dd, frame->stride, w, hgt, y, x0, x1, c, out);
        else
            bin_row_f32(fd, dd, frame->stride, w, hgt, y, x0, x1, c, out);
    }
}

static void make_ctx(const pc_frame *frame, double cx_px, double cy_px, double outlier_sigma,
                     double gain_dn_per_e, double read_noise_dn, const pc_annuli *out,
                     double *edge2, bin_ctx *c)
{
    const uint32_t bins = out->bins;
    const double r_max_px = out->dr_px * (double)bins;
    for (uint32_t k = 0; k <= bins; k++) {
        double e = out->dr_px * (double)k;
        edge2[k] = e * e;
    }
    *c = (bin_ctx){
        .cx = cx_px, .cy = cy_px, .r2_max = r_max_px * r_max_px,
        .k2 = 2.0 * outlier_sigma * outlier_sigma,
        .var_read = 2.0 * read_noise_dn * read_noise_dn + 1.0 / 6.0, /* two reads + quantisation */
        .gain = gain_dn_per_e, .sat = frame->saturation_dn, .bins = bins, .edge2 = edge2,
        .reference = out->reference_kernel,
    };
}

void pc_bin_annuli_add(const pc_frame *frame, const pc_frame *dark, double cx_px, double cy_px,
                       double outlier_sigma, double gain_dn_per_e, double read_noise_dn,
                       pc_annuli *out)
{
    double edge2[PC_MAX_BINS + 1];
    bin_ctx c;
    make_ctx(frame, cx_px, cy_px, outlier_sigma, gain_dn_per_e, read_noise_dn, out, edge2, &c);
    out->frames++;
    for_rows(frame, dark, &c, NULL, NULL, out);
}

/* Widest histogram cell, in noise units, for which the windows are worth having (a frame with
 * no saturation level, such as a float render, gets none). */
#define HIST_MAX_CELL_U 32.0

/* The histogram's noise units for a frame's bin_ctx, and the 16-bit pass's tables. */
static void make_hist_ctx(const bin_ctx *c, double gain_dn_per_e, hist_ctx *h)
{
    *h = (hist_ctx){.s0sq = c->var_read, .s0 = sqrt(c->var_read),
                    .g = gain_dn_per_e > 0 ? gain_dn_per_e : 1.0};
    h->u_lo = -8.0;
    h->inv_s0 = 1.0 / h->s0;
    h->two_over_g = 2.0 / h->g;
    const double u_hi = isfinite(c->sat) && c->sat > 0 ? u_of_v(c->sat, h) : INFINITY;
    h->cell_u = (u_hi - h->u_lo) / (double)(PC_HIST_CELLS - 2);
    h->inv_cell_u = 1.0 / h->cell_u;
    hist_prepare_u16(h);
}

void pc_bin_annuli_robust_add(const pc_frame *frame, const pc_frame *dark, double cx_px,
                              double cy_px, double outlier_sigma, double gain_dn_per_e,
                              double read_noise_dn, pc_annulus_hist *hist, pc_annuli *out)
{
    double edge2[PC_MAX_BINS + 1];
    bin_ctx c;
    make_ctx(frame, cx_px, cy_px, outlier_sigma, gain_dn_per_e, read_noise_dn, out, edge2, &c);
    hist_ctx h;
    make_hist_ctx(&c, gain_dn_per_e, &h);
    hist->windows = 0;
    if (outlier_sigma > 0 && h.cell_u <= HIST_MAX_CELL_U) {
        memset(hist->cells, 0, (size_t)c.bins * sizeof hist->cells[0]);
        for_rows(frame, dark, &c, &h, hist, out);
        windows_from_hist(hist, &c, &h, outlier_sigma);
        c.win = hist;
    }
    out->frames++;
    for_rows(frame, dark, &c, NULL, NULL, out);
}

void pc_bin_annuli(const pc_frame *frame, const pc_frame *dark, double cx_px, double cy_px,
                   double r_max_px, uint32_t bins, double outlier_sigma, double gain_dn_per_e,
                   double read_noise_dn, pc_annuli *out)
{
    pc_annuli_reset(out, r_max_px, bins);
    pc_bin_annuli_add(frame, dark, cx_px, cy_px, outlier_sigma, gain_dn_per_e, read_noise_dn, out);
}

/* ---- colour (Bayer) frames: each channel into its own annuli, in the same pass ----
 * A pixel is compared only with its own colour: the same-colour neighbours two pixels away
 * (left, right, up, down; for green too, whose diagonal neighbours are green as well), and a
 * saturated pixel counts as saturation when one of them is saturated too. The geometry (centre,
 * bins) is one; each channel has its own robust window. */
typedef struct {
    bin_ctx base;                              /* geometry, noise; base.win unused */
    const pc_annulus_hist *win[PC_MAX_CHANNELS]; /* NULL: neighbour test alone */
    uint8_t cell_ch[4];
} cfa_ctx;

#define DEFINE_CFA_BIN_ROW(NAME, T)                                                                \
    static void NAME(const T *f, const T *d, size_t stride, uint32_t width, uint32_t height,       \
                     uint32_t y, uint32_t x0, uint32_t x1, const cfa_ctx *cc, pc_annuli *const *a)  \
    {                                                                                              \
        const bin_ctx *c = &cc->base;                                                              \
        const T *row = f + (size_t)y * stride, *drow = d ? d + (size_t)y * stride : NULL;          \
        const size_t up = 2 * stride;                                                              \
        const int inner_row = y >= 2 && y + 2 < height && c->k2 > 0;                               \
        const double dy = (double)y + 0.5 - c->cy, dy2 = dy * dy;                                  \
        const uint32_t row_cell = 2u * (y & 1u);                                                   \
        uint32_t k = 0;                                                                            \
        double v_left[2] = {NAN, NAN}; /* per column parity: the previous same-colour sample */    \
        for (uint32_t x = x0; x < x1; x++) {                                                       \
            const double dx = (double)x + 0.5 - c->cx, r2 = dx * dx + dy2;                         \
            if (r2 >= c->r2_max) continue;                                                         \
            while (k > 0 && r2 < c->edge2[k]) k--;                                                 \
            while (k + 1 < c->bins && r2 >= c->edge2[k + 1]) k++;                                  \
            const uint32_t ch = cc->cell_ch[row_cell + (x & 1u)];                                  \
            pc_annuli *o = a[ch];                                                                  \
            const pc_annulus_hist *win = cc->win[ch];                                              \
            const double raw = (double)row[x];                                                     \
            const double q = r2 - c->edge2[k];                                                     \
            if (!(raw < c->sat)) {                                                                 \
                if (win && win->level[k] + win->slope[k] * q + sqrt(win->half_width2[k]) +         \
                                   (drow ? (double)drow[x] : 0.0) < c->sat) {                      \
                    o->outliers[k]++;                                                              \
                    continue;                                                                      \
                }                                                                                  \
                int neighbour_sat = (x > 1 && !((double)row[x - 2] < c->sat)) ||                   \
                                    (x + 2 < width && !((double)row[x + 2] < c->sat)) ||           \
                                    (y > 1 && !((double)row[x - up] < c->sat)) ||                  \
                                    (y + 2 < height && !((double)row[x + up] < c->sat));           \
                if (neighbour_sat) o->saturated[k]++; else o->outliers[k]++;                       \
                continue;                                                                          \
            }                                                                                      \
            const double v = drow ? raw - (double)drow[x] : raw;                                   \
            if (win) {                                                                             \
                const double dv = v - (win->level[k] + win->slope[k] * q);                         \
                if (dv * dv > win->half_width2[k]) { o->outliers[k]++; continue; }                 \
            }                                                                                      \
            const double vl = v_left[x & 1u];                                                      \
            const double dl = v - vl, var_l = c->var_read + c->gain * (vl > 0 ? vl : 0);           \
            const int near_left = dl * dl <= c->k2 * var_l;                                        \
            if (inner_row && x > 1 && x + 2 < width && !near_left) {                               \
                double n0 = (double)row[x - 2], n1 = (double)row[x + 2];                           \
                double n2 = (double)row[x - up], n3 = (double)row[x + up];                         \
                if (drow) {                                                                        \
                    n0 -= (double)drow[x - 2]; n1 -= (double)drow[x + 2];                          \
                    n2 -= (double)drow[x - up]; n3 -= (double)drow[x + up];                        \
                }                                                                                  \
                double lo = n0 < n1 ? n0 : n1, hi = n0 < n1 ? n1 : n0;                             \
                lo = n2 < lo ? n2 : lo; hi = n2 > hi ? n2 : hi;                                    \
                lo = n3 < lo ? n3 : lo; hi = n3 > hi ? n3 : hi;                                    \
                if (stands_out(v, lo, hi, c)) { o->outliers[k]++; continue; }                      \
            }                                                                                      \
            if (!isfinite(v)) { o->outliers[k]++; continue; }                                      \
            v_left[x & 1u] = v;                                                                    \
            accumulate(o, k, v, q);                                                                \
        }                                                                                          \
    }

DEFINE_CFA_BIN_ROW(cfa_bin_row_u16, uint16_t)
DEFINE_CFA_BIN_ROW(cfa_bin_row_f32, float)

#define DEFINE_CFA_HIST_ROW(NAME, T)                                                               \
    static void NAME(const T *f, const T *d, size_t stride, uint32_t y, uint32_t x0, uint32_t x1,  \
                     const cfa_ctx *cc, const hist_ctx *h, pc_annulus_hist *const *o)              \
    {                                                                                              \
        const bin_ctx *c = &cc->base;                                                              \
        const T *row = f + (size_t)y * stride, *drow = d ? d + (size_t)y * stride : NULL;          \
        const double dy = (double)y + 0.5 - c->cy, dy2 = dy * dy;                                  \
        const uint32_t row_cell = 2u * (y & 1u);                                                   \
        uint32_t k = 0;                                                                            \
        for (uint32_t x = x0; x < x1; x++) {                                                       \
            const double dx = (double)x + 0.5 - c->cx, r2 = dx * dx + dy2;                         \
            if (r2 >= c->r2_max) continue;                                                         \
            while (k > 0 && r2 < c->edge2[k]) k--;                                                 \
            while (k + 1 < c->bins && r2 >= c->edge2[k + 1]) k++;                                  \
            const double raw = (double)row[x];                                                     \
            uint32_t cell = PC_HIST_CELLS - 1;                                                     \
            if (raw < c->sat) {                                                                    \
                const double v = drow ? raw - (double)drow[x] : raw;                               \
                if (!isfinite(v)) continue;                                                        \
                const double t = (u_of_v(v, h) - h->u_lo) * h->inv_cell_u + 1.0;                   \
                cell = t < 1.0 ? 0 : t < (double)(PC_HIST_CELLS - 1) ? (uint32_t)t : cell;         \
            } else if (isnan(raw)) {                                                               \
                continue;                                                                          \
            }                                                                                      \
            o[cc->cell_ch[row_cell + (x & 1u)]]                                                    \
                ->cells[k][r2 + r2 >= c->edge2[k] + c->edge2[k + 1]][cell]++;                      \
        }                                                                                          \
    }

DEFINE_CFA_HIST_ROW(cfa_hist_row_u16, uint16_t)
DEFINE_CFA_HIST_ROW(cfa_hist_row_f32, float)

/* The histogram pass reads row pairs 0-1, 4-5, ...: half the rows, both colours of each column. */
static void cfa_for_rows(const pc_frame *frame, const pc_frame *dark, const cfa_ctx *cc,
                         const hist_ctx *h, pc_annulus_hist *const *hist, pc_annuli *const *out)
{
    const bin_ctx *c = &cc->base;
    const uint32_t w = frame->width, hgt = frame->height;
    for (uint32_t y = 0; y < hgt; y++) {
        if (hist && (y & 2u)) continue;
        uint32_t x0, x1;
        if (!row_span(c, y, w, &x0, &x1)) continue;
        const int u16 = frame->format == PC_PIXFMT_U16;
        const void *fd = frame->data, *dd = dark ? dark->data : NULL;
        if (hist && u16)
            cfa_hist_row_u16(fd, dd, frame->stride, y, x0, x1, cc, h, hist);
        else if (hist)
            cfa_hist_row_f32(fd, dd, frame->stride, y, x0, x1, cc, h, hist);
        else if (u16)
            cfa_bin_row_u16(fd, dd, frame->stride, w, hgt, y, x0, x1, cc, out);
        else
            cfa_bin_row_f32(fd, dd, frame->stride, w, hgt, y, x0, x1, cc, out);
    }
}

/* A colour frame's contexts: the mono one (edges, noise, saturation) and each cell's channel. */
static void make_cfa_ctx(const pc_frame *frame, int cfa, double cx_px, double cy_px,
                         double outlier_sigma, double gain_dn_per_e, double read_noise_dn,
                         pc_annuli *out0, double *edge2, cfa_ctx *cc, hist_ctx *h)
{
    memset(cc, 0, sizeof *cc);
    make_ctx(frame, cx_px, cy_px, outlier_sigma, gain_dn_per_e, read_noise_dn, out0, edge2,
             &cc->base);
    for (uint32_t i = 0; i < 4; i++) cc->cell_ch[i] = (uint8_t)pc_cfa_cell_channel(cfa, i);
    make_hist_ctx(&cc->base, gain_dn_per_e, h);
}

void pc_bin_annuli_cfa_add(const pc_frame *frame, const pc_frame *dark, int cfa, double cx_px,
                           double cy_px, double outlier_sigma, double gain_dn_per_e,
                           double read_noise_dn, int robust, pc_annulus_hist *const *hist,
                           pc_annuli *const *out)
{
    double edge2[PC_MAX_BINS + 1];
    cfa_ctx cc;
    hist_ctx h;
    make_cfa_ctx(frame, cfa, cx_px, cy_px, outlier_sigma, gain_dn_per_e, read_noise_dn, out[0],
                 edge2, &cc, &h);
    for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++) hist[ch]->windows = 0;
    if (robust && outlier_sigma > 0 && h.cell_u <= HIST_MAX_CELL_U) {
        for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++)
            memset(hist[ch]->cells, 0, (size_t)cc.base.bins * sizeof hist[ch]->cells[0]);
        cfa_for_rows(frame, dark, &cc, &h, hist, out);
        for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++) {
            windows_from_hist(hist[ch], &cc.base, &h, outlier_sigma);
            cc.win[ch] = hist[ch];
        }
    }
    for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++) out[ch]->frames++;
    cfa_for_rows(frame, dark, &cc, NULL, NULL, out);
}

/* ---- the rows in bands, on an executor the caller injects (pc_parallel) ----
 * Band 0 sums into the caller's accumulators, band i > 0 into par->band[i - 1], each band's
 * zeroed by its own thread; the main thread then adds bands 1, 2, ... in that order. Counts and
 * histograms are integers (identical to one thread); the sums differ from one thread's by the
 * order of summation alone. */

/* Whether a pass reads row y: the binning every row; the mono histogram every HIST_ROW_STEP-th,
 * the colour one row pairs 0-1, 4-5, ... (as for_rows and cfa_for_rows). */
static int pass_reads_row(uint32_t y, int hist, int colour)
{
    if (!hist) return 1;
    return colour ? !(y & 2u) : y % HIST_ROW_STEP == 0;
}

typedef struct {
    const pc_frame *frame, *dark;
    const bin_ctx *c;              /* mono; NULL for colour */
    const cfa_ctx *cc;             /* colour; NULL for mono */
    const hist_ctx *h;             /* NULL: the binning pass */
    uint32_t bins;
    uint32_t y_lo[PC_MAX_THREADS + 1];  /* band i: rows y_lo[i] .. y_lo[i + 1] - 1 */
    pc_annulus_hist *hist0[PC_MAX_CHANNELS]; /* band 0's: the caller's */
    pc_annuli *out0[PC_MAX_CHANNELS];
    pc_parallel *par;
} band_job;

/* Rows split so that each band has about the same number of pixels inside the circle. */
static void split_rows(band_job *j, uint32_t parts)
{
    const bin_ctx *c = j->c ? j->c : &j->cc->base;
    const uint32_t w = j->frame->width, hgt = j->frame->height;
    const int hist = j->h != NULL, colour = j->cc != NULL;
    double total = 0;
    for (uint32_t y = 0; y < hgt; y++) {
        uint32_t x0, x1;
        if (pass_reads_row(y, hist, colour) && row_span(c, y, w, &x0, &x1)) total += (double)(x1 - x0);
    }
    uint32_t part = 1;
    double cum = 0;
    j->y_lo[0] = 0;
    for (uint32_t y = 0; y < hgt && part < parts; y++) {
        uint32_t x0, x1;
        if (pass_reads_row(y, hist, colour) && row_span(c, y, w, &x0, &x1)) cum += (double)(x1 - x0);
        while (part < parts && cum >= total * (double)part / (double)parts) j->y_lo[part++] = y + 1;
    }
    while (part < parts) j->y_lo[part++] = hgt;
    j->y_lo[parts] = hgt;
}

static void annuli_zero(pc_annuli *a, uint32_t bins)
{
    const size_t nd = (size_t)bins * sizeof(double), nu = (size_t)bins * sizeof(uint32_t);
    memset(a->sum, 0, nd); memset(a->sum_sq, 0, nd); memset(a->sum_r2, 0, nd);
    memset(a->sum_r4, 0, nd); memset(a->sum_v_r2, 0, nd);
    memset(a->count, 0, nu); memset(a->saturated, 0, nu); memset(a->outliers, 0, nu);
}

static void annuli_merge(pc_annuli *out, const pc_annuli *b, uint32_t bins)
{
    for (uint32_t k = 0; k < bins; k++) {
        out->sum[k] += b->sum[k];
        out->sum_sq[k] += b->sum_sq[k];
        out->sum_r2[k] += b->sum_r2[k];
        out->sum_r4[k] += b->sum_r4[k];
        out->sum_v_r2[k] += b->sum_v_r2[k];
        out->count[k] += b->count[k];
        out->saturated[k] += b->saturated[k];
        out->outliers[k] += b->outliers[k];
    }
}

static void hist_merge(pc_annulus_hist *out, const pc_annulus_hist *b, uint32_t bins)
{
    for (uint32_t k = 0; k < bins; k++)
        for (uint32_t half = 0; half < 2; half++)
            for (uint32_t i = 0; i < PC_HIST_CELLS; i++) out->cells[k][half][i] += b->cells[k][half][i];
}

/* One band of for_rows (mono) or cfa_for_rows (colour): rows [y0, y1). */
static void for_rows_band(const band_job *j, uint32_t y0, uint32_t y1, pc_annulus_hist *const *hist,
                          pc_annuli *const *out)
{
    const pc_frame *frame = j->frame;
    const uint32_t w = frame->width, hgt = frame->height;
    const int u16 = frame->format == PC_PIXFMT_U16, colour = j->cc != NULL;
    const bin_ctx *c = colour ? &j->cc->base : j->c;
    const void *fd = frame->data, *dd = j->dark ? j->dark->data : NULL;
    const hist_ctx *h = j->h;
    for (uint32_t y = y0; y < y1; y++) {
        if (!pass_reads_row(y, h != NULL, colour)) continue;
        uint32_t x0, x1;
        if (!row_span(c, y, w, &x0, &x1)) continue;
        if (colour) {
            if (h && u16) cfa_hist_row_u16(fd, dd, frame->stride, y, x0, x1, j->cc, h, hist);
            else if (h) cfa_hist_row_f32(fd, dd, frame->stride, y, x0, x1, j->cc, h, hist);
            else if (u16) cfa_bin_row_u16(fd, dd, frame->stride, w, hgt, y, x0, x1, j->cc, out);
            else cfa_bin_row_f32(fd, dd, frame->stride, w, hgt, y, x0, x1, j->cc, out);
        } else {
            if (h && u16) hist_row_u16(fd, dd, frame->stride, y, x0, x1, c, h, hist[0]);
            else if (h) hist_row_f32(fd, dd, frame->stride, y, x0, x1, c, h, hist[0]);
            else if (u16) bin_row_u16(fd, dd, frame->stride, w, hgt, y, x0, x1, c, out[0]);
            else bin_row_f32(fd, dd, frame->stride, w, hgt, y, x0, x1, c, out[0]);
        }
    }
}

static void band_task(void *arg, uint32_t part, uint32_t parts)
{
    const band_job *j = arg;
    (void)parts;
    const uint32_t nch = j->cc ? PC_MAX_CHANNELS : 1;
    pc_annulus_hist *hist[PC_MAX_CHANNELS] = {NULL, NULL, NULL};
    pc_annuli *out[PC_MAX_CHANNELS] = {NULL, NULL, NULL};
    for (uint32_t ch = 0; ch < nch; ch++) {
        if (part == 0) {
            hist[ch] = j->hist0[ch];
            out[ch] = j->out0[ch];
            continue;
        }
        pc_band_acc *acc = &j->par->band[part - 1];
        if (j->h) {
            hist[ch] = &acc->hist[ch];
            memset(hist[ch]->cells, 0, (size_t)j->bins * sizeof hist[ch]->cells[0]);
        } else {
            out[ch] = &acc->annuli[ch];
            annuli_zero(out[ch], j->bins);
        }
    }
    for_rows_band(j, j->y_lo[part], j->y_lo[part + 1], hist, out);
}

/* One pass (j->h set: the histogram pass) over the bands, merged in band order. */
static void run_bands(band_job *j, uint32_t parts)
{
    split_rows(j, parts);
    j->par->run(j->par->ctx, band_task, j, parts);
    const uint32_t nch = j->cc ? PC_MAX_CHANNELS : 1;
    for (uint32_t part = 1; part < parts; part++)
        for (uint32_t ch = 0; ch < nch; ch++) {
            if (j->h) hist_merge(j->hist0[ch], &j->par->band[part - 1].hist[ch], j->bins);
            else annuli_merge(j->out0[ch], &j->par->band[part - 1].annuli[ch], j->bins);
        }
}

void pc_bin_annuli_add_parallel(const pc_frame *frame, const pc_frame *dark, double cx_px,
                                double cy_px, double outlier_sigma, double gain_dn_per_e,
                                double read_noise_dn, int robust, pc_annulus_hist *hist,
                                pc_annuli *out, pc_parallel *par)
{
    const uint32_t parts = pc_parallel_parts(par);
    if (parts < 2) {
        if (robust)
            pc_bin_annuli_robust_add(frame, dark, cx_px, cy_px, outlier_sigma, gain_dn_per_e,
                                     read_noise_dn, hist, out);
        else
            pc_bin_annuli_add(frame, dark, cx_px, cy_px, outlier_sigma, gain_dn_per_e,
                              read_noise_dn, out);
        return;
    }
    double edge2[PC_MAX_BINS + 1];
    bin_ctx c;
    make_ctx(frame, cx_px, cy_px, outlier_sigma, gain_dn_per_e, read_noise_dn, out, edge2, &c);
    hist_ctx h;
    make_hist_ctx(&c, gain_dn_per_e, &h);
    band_job j = {.frame = frame, .dark = dark, .c = &c, .bins = c.bins, .par = par};
    j.hist0[0] = hist;
    j.out0[0] = out;
    if (robust) {
        hist->windows = 0;
        if (outlier_sigma > 0 && h.cell_u <= HIST_MAX_CELL_U) {
            memset(hist->cells, 0, (size_t)c.bins * sizeof hist->cells[0]);
            j.h = &h;
            run_bands(&j, parts);
            j.h = NULL;
            windows_from_hist(hist, &c, &h, outlier_sigma);
            c.win = hist;
        }
    }
    out->frames++;
    run_bands(&j, parts);
}

void pc_bin_annuli_cfa_add_parallel(const pc_frame *frame, const pc_frame *dark, int cfa,
                                    double cx_px, double cy_px, double outlier_sigma,
                                    double gain_dn_per_e, double read_noise_dn, int robust,
                                    pc_annulus_hist *const *hist, pc_annuli *const *out,
                                    pc_parallel *par)
{
    const uint32_t parts = pc_parallel_parts(par);
    if (parts < 2) {
        pc_bin_annuli_cfa_add(frame, dark, cfa, cx_px, cy_px, outlier_sigma, gain_dn_per_e,
                              read_noise_dn, robust, hist, out);
        return;
    }
    double edge2[PC_MAX_BINS + 1];
    cfa_ctx cc;
    hist_ctx h;
    make_cfa_ctx(frame, cfa, cx_px, cy_px, outlier_sigma, gain_dn_per_e, read_noise_dn, out[0],
                 edge2, &cc, &h);
    band_job j = {.frame = frame, .dark = dark, .cc = &cc, .bins = cc.base.bins, .par = par};
    for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++) {
        j.hist0[ch] = hist[ch];
        j.out0[ch] = out[ch];
        hist[ch]->windows = 0;
    }
    if (robust && outlier_sigma > 0 && h.cell_u <= HIST_MAX_CELL_U) {
        for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++)
            memset(hist[ch]->cells, 0, (size_t)cc.base.bins * sizeof hist[ch]->cells[0]);
        j.h = &h;
        run_bands(&j, parts);
        j.h = NULL;
        for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++) {
            windows_from_hist(hist[ch], &cc.base, &h, outlier_sigma);
            cc.win[ch] = hist[ch];
        }
    }
    for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++) out[ch]->frames++;
    run_bands(&j, parts);
}
