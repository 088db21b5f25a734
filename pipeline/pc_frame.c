/* Frame checks and the dark stage's statistics. */
#include <math.h>
#include <string.h>
#include "pc_internal.h"

static int frame_ok(const pc_frame *f)
{
    return f && f->data && f->width >= 1 && f->height >= 1 && f->width <= PC_MAX_FRAME_SIDE &&
           f->height <= PC_MAX_FRAME_SIDE && f->stride >= f->width &&
           (f->format == PC_PIXFMT_U16 || f->format == PC_PIXFMT_F32) && !isnan(f->saturation_dn);
}

pc_status pc_frames_check(const pc_frame *frame, const pc_frame *dark)
{
    if (!frame_ok(frame))
        return PC_ERR_FRAME;
    if (dark && (!frame_ok(dark) || dark->width != frame->width ||
                 dark->height != frame->height || dark->format != frame->format))
        return PC_ERR_FRAME;
    return PC_OK;
}

/* Mean and spread of the dark, the spread clipped at 5 sigma so hot pixels do not inflate it. */
void pc_dark_stats(const pc_frame *dark, double *mean_dn, double *spread_dn)
{
    double n = 0, s = 0, ss = 0;
    for (uint32_t y = 0; y < dark->height; y++)
        for (uint32_t x = 0; x < dark->width; x++) {
            double v = pc_sample(dark, x, y);
            if (!isfinite(v))
                continue;
            s += v;
            ss += v * v;
            n += 1;
        }
    double mean = n > 0 ? s / n : 0.0;
    double var = n > 1 ? (ss - s * mean) / (n - 1) : 0.0;
    double lim = 5.0 * sqrt(var > 0 ? var : 0) + 0.5;
    n = s = ss = 0;
    for (uint32_t y = 0; y < dark->height; y++)
        for (uint32_t x = 0; x < dark->width; x++) {
            double v = pc_sample(dark, x, y);
            if (!isfinite(v) || fabs(v - mean) > lim)
                continue;
            s += v;
            ss += v * v;
            n += 1;
        }
    double m2 = n > 0 ? s / n : mean;
    double v2 = n > 1 ? (ss - s * m2) / (n - 1) : 0.0;
    *mean_dn = m2;
    *spread_dn = v2 > 0 ? sqrt(v2) : 0.0;
}

void pc_dark_stats_u16(const pc_frame *dark, pc_workspace *ws, double *mean_dn, double *spread_dn)
{
    if (dark->format != PC_PIXFMT_U16) {
        pc_dark_stats(dark, mean_dn, spread_dn);
        return;
    }
    uint32_t *hist = ws->dark_hist; /* at most PC_MAX_FRAME_SIDE^2 < 2^32 samples (pc_config.h) */
    memset(hist, 0, sizeof ws->dark_hist);
    for (uint32_t y = 0; y < dark->height; y++) {
        const uint16_t *row = (const uint16_t *)dark->data + (size_t)y * dark->stride;
        for (uint32_t x = 0; x < dark->width; x++) hist[row[x]]++;
    }
    /* sums of v and v^2 exact in 64 bits: at most 2^28 samples of at most 2^16 */
    uint64_t n = 0, s = 0, ss = 0;
    for (uint32_t v = 0; v < 65536; v++) {
        n += hist[v];
        s += (uint64_t)hist[v] * v;
        ss += (uint64_t)hist[v] * v * v;
    }
    double dn = (double)n, ds = (double)s;
    double mean = n > 0 ? ds / dn : 0.0;
    double var = n > 1 ? ((double)ss - ds * mean) / (dn - 1) : 0.0;
    double lim = 5.0 * sqrt(var > 0 ? var : 0) + 0.5;
    n = s = ss = 0;
    for (uint32_t v = 0; v < 65536; v++) {
        if (hist[v] == 0 || fabs((double)v - mean) > lim) continue;
        n += hist[v];
        s += (uint64_t)hist[v] * v;
        ss += (uint64_t)hist[v] * v * v;
    }
    dn = (double)n;
    ds = (double)s;
    double m2 = n > 0 ? ds / dn : mean;
    double v2 = n > 1 ? ((double)ss - ds * m2) / (dn - 1) : 0.0;
    *mean_dn = m2;
    *spread_dn = v2 > 0 ? sqrt(v2) : 0.0;
}
