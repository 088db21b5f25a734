/* Bayer frames: the channels' levels, the direct spot per channel, and the test that tells a
 * mosaic measured as mono (docs/PHYSICS.md "Colour sensors"). */
#include <math.h>
#include <string.h>
#include "pc_internal.h"

void pc_channel_means(const pc_frame *f, const pc_frame *d, int cfa, double mean_dn[PC_MAX_CHANNELS])
{
    double sum[PC_MAX_CHANNELS] = {0}, n[PC_MAX_CHANNELS] = {0};
    for (uint32_t y = 0; y < f->height; y++)
        for (uint32_t x = 0; x < f->width; x++) {
            if (!(pc_sample(f, x, y) < f->saturation_dn)) continue;
            const double v = pc_sample_sub(f, d, x, y);
            if (!isfinite(v)) continue;
            const uint32_t ch = pc_cfa_channel(cfa, x, y);
            sum[ch] += v;
            n[ch] += 1;
        }
    for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++) mean_dn[ch] = n[ch] > 0 ? sum[ch] / n[ch] : 0;
}

void pc_spot_total_cfa(const pc_frame *f, const pc_frame *d, int cfa, double cx, double cy,
                       double radius_px, double read_noise_dn, double gain_dn_per_e,
                       pc_spot_sum out[PC_MAX_CHANNELS])
{
    double var[PC_MAX_CHANNELS] = {0}, r2 = radius_px * radius_px;
    memset(out, 0, PC_MAX_CHANNELS * sizeof out[0]);
    double y0 = floor(cy - radius_px), y1 = ceil(cy + radius_px);
    double x0 = floor(cx - radius_px), x1 = ceil(cx + radius_px);
    if (y0 < 0) y0 = 0;
    if (x0 < 0) x0 = 0;
    if (y1 > (double)f->height) y1 = (double)f->height;
    if (x1 > (double)f->width) x1 = (double)f->width;
    if (!(y1 > y0) || !(x1 > x0)) return;
    for (uint32_t y = (uint32_t)y0; y < (uint32_t)y1; y++)
        for (uint32_t x = (uint32_t)x0; x < (uint32_t)x1; x++) {
            double dx = (double)x + 0.5 - cx, dy = (double)y + 0.5 - cy;
            if (dx * dx + dy * dy > r2) continue;
            pc_spot_sum *o = &out[pc_cfa_channel(cfa, x, y)];
            if (!(pc_sample(f, x, y) < f->saturation_dn)) o->saturated++;
            double v = pc_sample_sub(f, d, x, y);
            if (!isfinite(v)) continue;
            o->total_dn += v;
            var[pc_cfa_channel(cfa, x, y)] += 2.0 * read_noise_dn * read_noise_dn +
                                             gain_dn_per_e * (v > 0 ? v : 0);
            o->pixels++;
        }
    for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++) out[ch].err_dn = sqrt(var[ch]);
}

int pc_looks_like_mosaic(const pc_frame *f, const pc_frame *d, double cx, double cy, double r_in,
                         double r_out)
{
    /* wins[i][j]: cells where position i is above position j (i < j), of n cells */
    double wins[4][4] = {{0}}, n = 0;
    const double ri2 = r_in * r_in, ro2 = r_out * r_out;
    for (uint32_t y = 0; y + 1 < f->height; y += 4) { /* every other row of cells: plenty */
        for (uint32_t x = 0; x + 1 < f->width; x += 2) {
            const double dx = (double)x + 1.0 - cx, dy = (double)y + 1.0 - cy, r2 = dx * dx + dy * dy;
            if (r2 < ri2 || r2 >= ro2) continue;
            double v[4];
            int ok = 1;
            for (uint32_t i = 0; i < 4 && ok; i++) {
                const uint32_t xi = x + (i & 1u), yi = y + (i >> 1);
                ok = pc_sample(f, xi, yi) < f->saturation_dn;
                v[i] = pc_sample_sub(f, d, xi, yi);
                ok = ok && isfinite(v[i]);
            }
            if (!ok) continue;
            for (uint32_t i = 0; i < 4; i++)
                for (uint32_t j = i + 1; j < 4; j++) wins[i][j] += v[i] > v[j] ? 1.0 : v[i] < v[j] ? 0.0 : 0.5;
            n += 1;
        }
    }
    if (n < 100) return 0;
    for (uint32_t i = 0; i < 4; i++)
        for (uint32_t j = i + 1; j < 4; j++) {
            const double share = wins[i][j] / n, z = (wins[i][j] - 0.5 * n) / sqrt(0.25 * n);
            if (fabs(z) > 10.0 && (share > PC_MOSAIC_SHARE || share < 1.0 - PC_MOSAIC_SHARE)) return 1;
        }
    return 0;
}
