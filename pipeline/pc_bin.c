/* Annular binning, the hot path: one pass over the frame, no division and no sqrt per pixel
 * (one sqrt per row bounds the circle). Bins are tracked incrementally against squared edges.
 * Rejected: saturated pixels (counted as saturation when a 4-neighbour is saturated too, as an
 * outlier when alone, which is how a hot pixel shows), and hot or dead pixels that stand out
 * of all four neighbours by more than outlier_sigma times the noise (docs/PHYSICS.md "Dynamic range"). */
#include <math.h>
#include <string.h>
#include "pc_internal.h"

typedef struct {
    double cx, cy, r2_max, k2;       /* k2: outlier_sigma^2 * 2 (two noisy samples compared) */
    double var_read, gain, sat;
    uint32_t bins;
    const double *edge2;             /* bins + 1 squared edges */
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
            if (!(raw < c->sat)) {                                                                 \
                int neighbour_sat = (x > 0 && !((double)row[x - 1] < c->sat)) ||                   \
                                    (x + 1 < width && !((double)row[x + 1] < c->sat)) ||           \
                                    (y > 0 && !((double)row[x - stride] < c->sat)) ||              \
                                    (y + 1 < height && !((double)row[x + stride] < c->sat));       \
                if (neighbour_sat) a->saturated[k]++; else a->outliers[k]++;                       \
                continue;                                                                          \
            }                                                                                      \
            const double v = drow ? raw - (double)drow[x] : raw;                                   \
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
            accumulate(a, k, v, r2 - c->edge2[k]);                                                 \
        }                                                                                          \
    }

DEFINE_BIN_ROW(bin_row_u16, uint16_t)
DEFINE_BIN_ROW(bin_row_f32, float)

void pc_annuli_reset(pc_annuli *out, double r_max_px, uint32_t bins)
{
    memset(out, 0, sizeof *out);
    if (bins < 1) bins = 1;
    if (bins > PC_MAX_BINS) bins = PC_MAX_BINS;
    if (!(r_max_px > 0.0) || !isfinite(r_max_px)) r_max_px = 1.0;
    out->bins = bins;
    out->dr_px = r_max_px / (double)bins;
}

void pc_bin_annuli_add(const pc_frame *frame, const pc_frame *dark, double cx_px, double cy_px,
                       double outlier_sigma, double gain_dn_per_e, double read_noise_dn,
                       pc_annuli *out)
{
    double edge2[PC_MAX_BINS + 1];
    const uint32_t bins = out->bins;
    const double r_max_px = out->dr_px * (double)bins;
    for (uint32_t k = 0; k <= bins; k++) {
        double e = out->dr_px * (double)k;
        edge2[k] = e * e;
    }
    bin_ctx c = {
        .cx = cx_px, .cy = cy_px, .r2_max = r_max_px * r_max_px,
        .k2 = 2.0 * outlier_sigma * outlier_sigma,
        .var_read = 2.0 * read_noise_dn * read_noise_dn + 1.0 / 6.0, /* two reads + quantisation */
        .gain = gain_dn_per_e, .sat = frame->saturation_dn, .bins = bins, .edge2 = edge2,
    };
    const uint32_t w = frame->width, h = frame->height;
    out->frames++;
    for (uint32_t y = 0; y < h; y++) {
        double dy = (double)y + 0.5 - cy_px;
        double span2 = c.r2_max - dy * dy;
        if (span2 <= 0.0) continue;
        double span = sqrt(span2);
        double lo = floor(cx_px - span - 0.5), hi = ceil(cx_px + span + 0.5);
        if (lo < 0.0) lo = 0.0;
        if (hi > (double)w) hi = (double)w;
        if (hi <= lo) continue;
        uint32_t x0 = (uint32_t)lo, x1 = (uint32_t)hi;
        if (frame->format == PC_PIXFMT_U16)
            bin_row_u16((const uint16_t *)frame->data, dark ? (const uint16_t *)dark->data : NULL,
                        frame->stride, w, h, y, x0, x1, &c, out);
        else
            bin_row_f32((const float *)frame->data, dark ? (const float *)dark->data : NULL,
                        frame->stride, w, h, y, x0, x1, &c, out);
    }
}

void pc_bin_annuli(const pc_frame *frame, const pc_frame *dark, double cx_px, double cy_px,
                   double r_max_px, uint32_t bins, double outlier_sigma, double gain_dn_per_e,
                   double read_noise_dn, pc_annuli *out)
{
    pc_annuli_reset(out, r_max_px, bins);
    pc_bin_annuli_add(frame, dark, cx_px, cy_px, outlier_sigma, gain_dn_per_e, read_noise_dn, out);
}
