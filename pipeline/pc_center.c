/* Beam centre: the direct spot found on an eroded image (isolated hot pixels cannot win), its
 * bright region's centroid as a first guess, then refined on the halo's symmetry just outside
 * the saturated region, where the radial gradient is steepest (docs/PHYSICS.md "Geometry"). */
#include <math.h>
#include <string.h>
#include "pc_internal.h"

/* The frame as the centre search sees it: dark subtracted and, for a Bayer frame, each of the
 * 2x2 cell's pixels times its channel's scale (the channels brought to one level). */
typedef struct {
    const pc_frame *f, *d;
    int colour;
    double cell_scale[4];
    uint32_t cell_ch[4];     /* the cell position's channel (colour) */
} csrc;

static inline double csample(const csrc *c, uint32_t x, uint32_t y)
{
    const double v = pc_sample_sub(c->f, c->d, x, y);
    return c->colour ? v * c->cell_scale[(x & 1u) + 2u * (y & 1u)] : v;
}

/* Smallest of a sample and its four neighbours, dark subtracted (interior pixels only). */
static double eroded(const csrc *c, uint32_t x, uint32_t y)
{
    double m = csample(c, x, y);
    double n;
    n = csample(c, x - 1, y); if (n < m) m = n;
    n = csample(c, x + 1, y); if (n < m) m = n;
    n = csample(c, x, y - 1); if (n < m) m = n;
    n = csample(c, x, y + 1); if (n < m) m = n;
    return m;
}

/* Whether the cross of radius 2 about (x, y) is at or above level (interior pixels 2 from the
 * edge): a 3x3 cluster of stuck pixels does not pass it. Stops at the first sample below. */
static int eroded2_above(const csrc *c, uint32_t x, uint32_t y, double level)
{
    static const int dx[9] = {0, -1, 1, 0, 0, -2, 2, 0, 0}, dy[9] = {0, 0, 0, -1, 1, 0, 0, -2, 2};
    for (int i = 0; i < 9; i++)
        if (!(csample(c, (uint32_t)((int)x + dx[i]), (uint32_t)((int)y + dy[i])) >= level))
            return 0;
    return 1;
}

static int is_sat(const pc_frame *f, uint32_t x, uint32_t y)
{
    return !(pc_sample(f, x, y) < f->saturation_dn);
}

typedef struct {
    double cx, cy, err;
    double res_rms;  /* residual spread of the last step; 0 before the first */
    int moved;
} refine_state;

/* One Gauss-Newton step on the ring [r_in, r_out): the residual's dipole about the azimuthal
 * mean profile is -Psi'(r) (u . delta); solve the 2x2 normal equations for delta. */
static int refine_step(const csrc *src, double r_in, double r_out, pc_workspace *ws,
                       refine_state *st)
{
    const pc_frame *f = src->f;
    const double dr = 0.5;
    uint32_t nb = (uint32_t)ceil((r_out - r_in) / dr);
    /* a colour frame: a mean profile per channel (nch of them side by side), so that the
     * channels' different halos leave no pattern in the residual */
    const uint32_t nch = src->colour ? PC_MAX_CHANNELS : 1;
    if (nb < 4 || nb * nch > PC_MAX_BINS) return -1;
    double *sum = ws->scratch_a, *cnt = ws->scratch_b, *grad = ws->scratch_c;
    memset(sum, 0, sizeof(double) * nb * nch);
    memset(cnt, 0, sizeof(double) * nb * nch);
    double x0 = floor(st->cx - r_out), x1 = ceil(st->cx + r_out);
    double y0 = floor(st->cy - r_out), y1 = ceil(st->cy + r_out);
    if (x0 < 1) x0 = 1;
    if (y0 < 1) y0 = 1;
    if (x1 > (double)f->width - 1) x1 = (double)f->width - 1;
    if (y1 > (double)f->height - 1) y1 = (double)f->height - 1;
    if (x1 <= x0 || y1 <= y0) return -1;
    uint32_t ix0 = (uint32_t)x0, ix1 = (uint32_t)x1, iy0 = (uint32_t)y0, iy1 = (uint32_t)y1;
    for (int pass = 0; pass < 2; pass++) {
        double a11 = 0, a12 = 0, a22 = 0, b1 = 0, b2 = 0, rss = 0, n = 0;
        for (uint32_t y = iy0; y < iy1; y++)
            for (uint32_t x = ix0; x < ix1; x++) {
                double dx = (double)x + 0.5 - st->cx, dy = (double)y + 0.5 - st->cy;
                double r = sqrt(dx * dx + dy * dy);
                if (r < r_in || r >= r_out || is_sat(f, x, y)) continue;
                double v = csample(src, x, y);
                if (!isfinite(v)) continue;
                uint32_t k = (uint32_t)((r - r_in) / dr);
                if (k >= nb) continue;
                if (src->colour) k += nb * src->cell_ch[(x & 1u) + 2u * (y & 1u)];
                if (pass == 0) {
                    sum[k] += v;
                    cnt[k] += 1;
                    continue;
                }
                double res = v - sum[k];
                if (st->res_rms > 0 && fabs(res) > 6.0 * st->res_rms) continue; /* hot or dead */
                double jx = -grad[k] * dx / r, jy = -grad[k] * dy / r;
                a11 += jx * jx; a12 += jx * jy; a22 += jy * jy;
                b1 += jx * res; b2 += jy * res;
                rss += res * res; n += 1;
            }
        if (pass == 0) {
            for (uint32_t k = 0; k < nb * nch; k++) sum[k] = cnt[k] > 0 ? sum[k] / cnt[k] : NAN;
            for (uint32_t c0 = 0; c0 < nb * nch; c0 += nb)
                for (uint32_t k = 0; k < nb; k++) {
                    uint32_t a = k > 0 ? k - 1 : k, b = k + 1 < nb ? k + 1 : k;
                    grad[c0 + k] = (isfinite(sum[c0 + a]) && isfinite(sum[c0 + b]) && b > a)
                                       ? (sum[c0 + b] - sum[c0 + a]) / ((double)(b - a) * dr) : 0.0;
                }
            for (uint32_t k = 0; k < nb * nch; k++) if (!isfinite(sum[k])) { sum[k] = 0; cnt[k] = 0; }
            continue;
        }
        double det = a11 * a22 - a12 * a12;
        if (n < 20 || !(det > 0) || !isfinite(det)) return -1;
        double ddx = (a22 * b1 - a12 * b2) / det, ddy = (a11 * b2 - a12 * b1) / det;
        double s2 = rss / (n - 2);
        st->res_rms = sqrt(s2);
        st->err = sqrt(s2 * (a11 + a22) / det);
        if (!isfinite(ddx) || !isfinite(ddy)) return -1;
        /* a step larger than the ring is not a linear correction: clamp it */
        double step = sqrt(ddx * ddx + ddy * ddy), lim = 0.25 * r_in + 0.5;
        if (step > lim) { ddx *= lim / step; ddy *= lim / step; }
        st->cx += ddx;
        st->cy += ddy;
        st->moved = step > 0.002;
    }
    return 0;
}

/* The bright region's centroid, size and spread over a disc (radius INFINITY: the frame). */
typedef struct { double cx, cy, n, nsat, spread2; } region;

static void bright_region(const csrc *src, double level, int radius2, double cx, double cy,
                          double radius, region *out)
{
    const pc_frame *f = src->f;
    const uint32_t edge = radius2 ? 2 : 1, w = f->width, h = f->height;
    double sx = 0, sy = 0, sxx = 0, syy = 0, n = 0, nsat = 0;
    double y_lo = isfinite(radius) ? floor(cy - radius) : 0, y_hi = isfinite(radius) ? ceil(cy + radius) : (double)h;
    double x_lo = isfinite(radius) ? floor(cx - radius) : 0, x_hi = isfinite(radius) ? ceil(cx + radius) : (double)w;
    if (y_lo < (double)edge) y_lo = (double)edge;
    if (x_lo < (double)edge) x_lo = (double)edge;
    if (y_hi > (double)(h - edge)) y_hi = (double)(h - edge);
    if (x_hi > (double)(w - edge)) x_hi = (double)(w - edge);
    for (double yy = y_lo; yy < y_hi; yy += 1.0)
        for (double xx = x_lo; xx < x_hi; xx += 1.0) {
            const uint32_t x = (uint32_t)xx, y = (uint32_t)yy;
            double px = xx + 0.5, py = yy + 0.5;
            if (isfinite(radius) && (px - cx) * (px - cx) + (py - cy) * (py - cy) > radius * radius)
                continue;
            if (radius2 ? !eroded2_above(src, x, y, level) : !(eroded(src, x, y) >= level)) continue;
            sx += px; sy += py; sxx += px * px; syy += py * py; n += 1;
            if (is_sat(f, x, y)) nsat += 1;
        }
    out->n = n;
    out->nsat = nsat;
    out->cx = n > 0 ? sx / n : cx;
    out->cy = n > 0 ? sy / n : cy;
    out->spread2 = n > 0 ? (sxx / n - out->cx * out->cx) + (syy / n - out->cy * out->cy) : INFINITY;
}

/* a disc of n pixels has spread^2 = n / (2 pi); a scattered set is much wider */
static int compact(const region *r, uint32_t w, uint32_t h)
{
    return r->n >= 1 && !(r->spread2 > 4.0 * r->n / (2.0 * M_PI) + 4.0) &&
           !(r->n > 0.5 * (double)w * (double)h);
}

/* Block of the projections below, px. */
#define DENSE_BLOCK_PX 16

/* Bright samples scattered over the frame (stuck pixels in clusters, dense defects) spoil the
 * centroid: find the spot as the densest block of the radius-2 eroded image's projections on x
 * and y, its centroid there, then the bright region around it. 0: nothing found. */
static int locate_dense(const csrc *src, double level, pc_workspace *ws, region *out)
{
    const pc_frame *f = src->f;
    const uint32_t w = f->width, h = f->height;
    const uint32_t nbx = (w + DENSE_BLOCK_PX - 1) / DENSE_BLOCK_PX, nby = (h + DENSE_BLOCK_PX - 1) / DENSE_BLOCK_PX;
    if (w < 5 || h < 5 || nbx > PC_MAX_BINS || nby > PC_MAX_BINS) return 0;
    double *col = ws->scratch_a, *row = ws->scratch_b;
    memset(col, 0, nbx * sizeof col[0]);
    memset(row, 0, nby * sizeof row[0]);
    for (uint32_t y = 2; y + 2 < h; y++)
        for (uint32_t x = 2; x + 2 < w; x++)
            if (eroded2_above(src, x, y, level)) {
                col[x / DENSE_BLOCK_PX] += 1;
                row[y / DENSE_BLOCK_PX] += 1;
            }
    uint32_t bx = 0, by = 0;
    for (uint32_t i = 1; i < nbx; i++) if (col[i] > col[bx]) bx = i;
    for (uint32_t i = 1; i < nby; i++) if (row[i] > row[by]) by = i;
    if (!(col[bx] > 0) || !(row[by] > 0)) return 0;
    region core;
    double cx = ((double)bx + 0.5) * DENSE_BLOCK_PX, cy = ((double)by + 0.5) * DENSE_BLOCK_PX;
    double radius = 3.0 * DENSE_BLOCK_PX;
    for (int it = 0; it < 3; it++) {
        bright_region(src, level, 1, cx, cy, radius, &core);
        if (!(core.n > 0)) return 0;
        cx = core.cx;
        cy = core.cy;
        radius = 2.0 * (sqrt(core.n / M_PI) + 2.0) + 8.0; /* the erosion took 2 px off its radius */
    }
    bright_region(src, level, 0, cx, cy, radius, out);
    return out->n > 0;
}

static pc_status find_center(const csrc *src, const pc_settings *s, pc_workspace *ws,
                             pc_center *out)
{
    const pc_frame *frame = src->f;
    memset(out, 0, sizeof *out);
    const uint32_t w = frame->width, h = frame->height;
    out->x_px = 0.5 * (double)w;
    out->y_px = 0.5 * (double)h;
    out->err_px = INFINITY;
    if (w < 5 || h < 5) return PC_ERR_NO_BEAM;

    /* pass 1: brightest eroded sample, and the noise floor (median-free: the mean and spread) */
    double emax = -INFINITY, esum = 0, esq = 0, en = 0;
    for (uint32_t y = 1; y + 1 < h; y++)
        for (uint32_t x = 1; x + 1 < w; x++) {
            double e = eroded(src, x, y);
            if (!isfinite(e)) continue;
            if (e > emax) emax = e;
            esum += e; esq += e * e; en += 1;
        }
    if (en < 1 || !isfinite(emax)) return PC_ERR_NO_BEAM;
    double emean = esum / en, espread = sqrt(fmax(esq / en - emean * emean, 0.0));
    double level = 0.5 * (emax + emean);
    if (!(emax - emean > 8.0 * espread + 2.0) && !(emax - emean > 50.0)) return PC_ERR_NO_BEAM;

    /* pass 2: centroid and size of the bright region */
    region rg;
    bright_region(src, level, 0, 0.5 * (double)w, 0.5 * (double)h, INFINITY, &rg);
    if (!compact(&rg, w, h) && !(locate_dense(src, level, ws, &rg) && compact(&rg, w, h)))
        return PC_ERR_NO_BEAM;
    const double n = rg.n, nsat = rg.nsat, cx = rg.cx, cy = rg.cy;
    out->found = 1;
    /* a saturated spot is the saturated region (halo below saturation stays usable) */
    out->spot_radius_px = sqrt((nsat > 0 ? nsat : n) / M_PI);
    out->spot_peak_dn = emax;
    out->spot_saturated_px = (uint32_t)nsat;
    out->x_px = cx;
    out->y_px = cy;
    out->err_px = 0.5;

    /* the spot's total inside twice its radius (meaningful when it is not saturated) */
    double rt = 2.0 * out->spot_radius_px + 2.0, tot = 0;
    for (uint32_t y = 0; y < h; y++) {
        double dy = (double)y + 0.5 - cy;
        if (fabs(dy) > rt) continue;
        for (uint32_t x = 0; x < w; x++) {
            double dx = (double)x + 0.5 - cx;
            if (dx * dx + dy * dy <= rt * rt) tot += csample(src, x, y);
        }
    }
    out->spot_total_dn = tot;

    if (!s->refine_center) return PC_OK;
    refine_state st = {cx, cy, 0.5, 0.0, 1};
    double r_in = out->spot_radius_px + 2.0;
    double r_out = 2.0 * r_in + 10.0;
    for (int it = 0; it < 12 && st.moved; it++) {
        refine_state prev = st;
        if (refine_step(src, r_in, r_out, ws, &st) != 0) { st = prev; break; }
    }
    if (isfinite(st.cx) && isfinite(st.cy) && fabs(st.cx - cx) < r_in && fabs(st.cy - cy) < r_in) {
        out->x_px = st.cx;
        out->y_px = st.cy;
        out->err_px = st.err;
    }
    return PC_OK;
}

pc_status pc_find_center(const pc_frame *frame, const pc_frame *dark, const pc_settings *s,
                         pc_workspace *ws, pc_center *out)
{
    const csrc src = {frame, dark, 0, {1, 1, 1, 1}, {0, 0, 0, 0}};
    return find_center(&src, s, ws, out);
}

pc_status pc_find_center_cfa(const pc_frame *frame, const pc_frame *dark, const pc_settings *s,
                             const double channel_scale[PC_MAX_CHANNELS], pc_workspace *ws,
                             pc_center *out)
{
    csrc src = {frame, dark, s->cfa != PC_CFA_MONO, {1, 1, 1, 1}, {0, 0, 0, 0}};
    if (src.colour)
        for (uint32_t i = 0; i < 4; i++) {
            src.cell_ch[i] = pc_cfa_cell_channel(s->cfa, i);
            src.cell_scale[i] = channel_scale[src.cell_ch[i]];
        }
    return find_center(&src, s, ws, out);
}
