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
    int lit;                 /* 1: a light of one channel: each pixel reads that channel's pixel */
    int lit_dx[4], lit_dy[4]; /* ... at this offset from the cell position (lit_pixel) */
    double lit_mx, lit_my;   /* the mean offset: where the pixels reading a sample lie, less it */
} csrc;

/* The pixel (x, y) is read from: itself, or with lit its cell's pixel of the lit channel (kept
 * inside the frame: two pixels back, the same channel). */
static inline void lit_pixel(const csrc *c, uint32_t *x, uint32_t *y)
{
    const uint32_t i = (*x & 1u) + 2u * (*y & 1u);
    int64_t xx = (int64_t)*x + c->lit_dx[i], yy = (int64_t)*y + c->lit_dy[i];
    if (xx < 0) xx += 2;
    if (xx >= (int64_t)c->f->width) xx -= 2;
    if (yy < 0) yy += 2;
    if (yy >= (int64_t)c->f->height) yy -= 2;
    *x = (uint32_t)xx;
    *y = (uint32_t)yy;
}

static inline double csample(const csrc *c, uint32_t x, uint32_t y)
{
    if (c->lit) lit_pixel(c, &x, &y);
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

static int is_sat(const csrc *c, uint32_t x, uint32_t y)
{
    if (c->lit) lit_pixel(c, &x, &y);
    return !(pc_sample(c->f, x, y) < c->f->saturation_dn);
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
    if (nb < 4 || nb * nch > PC_MAX_BINS || (src->lit && 2 * nb > PC_MAX_BINS)) return -1;
    double *sum = ws->scratch_a, *cnt = ws->scratch_b, *grad = ws->scratch_c;
    /* lit: a bin holds few samples of the sparse lattice, at radii that need not average to the
     * bin's middle; the profile is taken linear about their mean radius (cnt's second half) */
    double *rbar = src->lit ? cnt + nb : NULL;
    if (rbar) memset(rbar, 0, sizeof(double) * nb);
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
                uint32_t sx = x, sy = y; /* where the sample lies (lit: its lit pixel) */
                if (src->lit) lit_pixel(src, &sx, &sy);
                double dx = (double)sx + 0.5 - st->cx, dy = (double)sy + 0.5 - st->cy;
                double r = sqrt(dx * dx + dy * dy);
                if (r < r_in || r >= r_out || is_sat(src, x, y)) continue;
                double v = csample(src, x, y);
                if (!isfinite(v)) continue;
                uint32_t k = (uint32_t)((r - r_in) / dr);
                if (k >= nb) continue;
                if (src->colour) k += nb * src->cell_ch[(x & 1u) + 2u * (y & 1u)];
                if (pass == 0) {
                    sum[k] += v;
                    cnt[k] += 1;
                    if (rbar) rbar[k] += r;
                    continue;
                }
                double res = v - sum[k];
                if (rbar) res -= grad[k] * (r - rbar[k]);
                if (st->res_rms > 0 && fabs(res) > 6.0 * st->res_rms) continue; /* hot or dead */
                double jx = -grad[k] * dx / r, jy = -grad[k] * dy / r;
                a11 += jx * jx; a12 += jx * jy; a22 += jy * jy;
                b1 += jx * res; b2 += jy * res;
                rss += res * res; n += 1;
            }
        if (pass == 0) {
            for (uint32_t k = 0; rbar && k < nb; k++) rbar[k] = cnt[k] > 0 ? rbar[k] / cnt[k] : 0.0;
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

typedef struct { double sx, sy, sxx, syy, n, nsat; } region_sums;

/* bright_region's sums over the rows [row0, row1) alone. */
static void bright_region_rows(const csrc *src, double level, int radius2, double cx, double cy,
                               double radius, uint32_t row0, uint32_t row1, region_sums *rs)
{
    const pc_frame *f = src->f;
    const uint32_t edge = radius2 ? 2 : 1, w = f->width, h = f->height;
    double sx = 0, sy = 0, sxx = 0, syy = 0, n = 0, nsat = 0;
    double y_lo = isfinite(radius) ? floor(cy - radius) : 0, y_hi = isfinite(radius) ? ceil(cy + radius) : (double)h;
    if (y_lo < (double)row0) y_lo = (double)row0;
    if (y_hi > (double)row1) y_hi = (double)row1;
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
            if (is_sat(src, x, y)) nsat += 1;
        }
    *rs = (region_sums){sx, sy, sxx, syy, n, nsat};
}

static void region_from(const region_sums *rs, double cx, double cy, region *out)
{
    const double sx = rs->sx, sy = rs->sy, sxx = rs->sxx, syy = rs->syy, n = rs->n, nsat = rs->nsat;
    out->n = n;
    out->nsat = nsat;
    out->cx = n > 0 ? sx / n : cx;
    out->cy = n > 0 ? sy / n : cy;
    out->spread2 = n > 0 ? (sxx / n - out->cx * out->cx) + (syy / n - out->cy * out->cy) : INFINITY;
}

static void bright_region(const csrc *src, double level, int radius2, double cx, double cy,
                          double radius, region *out)
{
    region_sums rs;
    bright_region_rows(src, level, radius2, cx, cy, radius, 0, src->f->height, &rs);
    region_from(&rs, cx, cy, out);
}

/* a disc of n pixels has spread^2 = n / (2 pi); a scattered set is much wider */
static int compact(const region *r, uint32_t w, uint32_t h)
{
    return r->n >= 1 && !(r->spread2 > 4.0 * r->n / (2.0 * M_PI) + 4.0) &&
           !(r->n > 0.5 * (double)w * (double)h);
}

/* Block of the projections below, px. */
#define DENSE_BLOCK_PX 16

/* The dense search's projections of the radius-2 eroded image above level, scalar path. */
static void dense_projections(const csrc *src, double level, double *col, double *row)
{
    const uint32_t w = src->f->width, h = src->f->height;
    for (uint32_t y = 2; y + 2 < h; y++)
        for (uint32_t x = 2; x + 2 < w; x++)
            if (eroded2_above(src, x, y, level)) {
                col[x / DENSE_BLOCK_PX] += 1;
                row[y / DENSE_BLOCK_PX] += 1;
            }
}

/* What the search over the whole frame found: the brightest eroded sample, the level between
 * it and the eroded image's mean, and the bright region (or the dense search's). */
typedef struct {
    double emax, level;
    region rg;
} spot_search;

/* Rows of the fast path's bands: a band's largest eroded sample lets the passes after the
 * first skip it (nothing in it reaches the level). */
#define BAND_ROWS 16
_Static_assert((PC_MAX_FRAME_SIDE + BAND_ROWS - 1) / BAND_ROWS <= PC_MAX_BINS,
               "band maxima must fit in the workspace's scratch_c");

typedef void (*projection_fn)(const pc_frame *f, const pc_frame *d, double level, double *col,
                              double *row, const double *band_max, pc_parallel *par);

/* Bright samples scattered over the frame (stuck pixels in clusters, dense defects) spoil the
 * centroid: find the spot as the densest block of the radius-2 eroded image's projections on x
 * and y, its centroid there, then the bright region around it. 0: nothing found. */
static int locate_dense(const csrc *src, double level, pc_workspace *ws, projection_fn fast,
                        const double *band_max, region *out)
{
    const pc_frame *f = src->f;
    const uint32_t w = f->width, h = f->height;
    const uint32_t nbx = (w + DENSE_BLOCK_PX - 1) / DENSE_BLOCK_PX, nby = (h + DENSE_BLOCK_PX - 1) / DENSE_BLOCK_PX;
    if (w < 5 || h < 5 || nbx > PC_MAX_BINS || nby > PC_MAX_BINS) return 0;
    double *col = ws->scratch_a, *row = ws->scratch_b;
    memset(col, 0, nbx * sizeof col[0]);
    memset(row, 0, nby * sizeof row[0]);
    if (fast) fast(f, src->d, level, col, row, band_max, ws->parallel);
    else dense_projections(src, level, col, row);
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

/* The level from the eroded image's extremes and spread; PC_ERR_NO_BEAM when nothing stands out. */
static pc_status level_from(double emax, double esum, double esq, double en, double *level)
{
    if (en < 1 || !isfinite(emax)) return PC_ERR_NO_BEAM;
    double emean = esum / en, espread = sqrt(fmax(esq / en - emean * emean, 0.0));
    *level = 0.5 * (emax + emean);
    if (!(emax - emean > 8.0 * espread + 2.0) && !(emax - emean > 50.0)) return PC_ERR_NO_BEAM;
    return PC_OK;
}

/* The reference search: every sample through pc_sample_sub, any format. */
typedef struct { double emax, esum, esq, en; } eroded_sums;

/* Pass 1 of search_scalar over the interior rows of [y0, y1). */
static void eroded_rows(const csrc *src, uint32_t y0, uint32_t y1, eroded_sums *es)
{
    const uint32_t w = src->f->width, h = src->f->height;
    double emax = -INFINITY, esum = 0, esq = 0, en = 0;
    if (y0 < 1) y0 = 1;
    if (y1 > h - 1) y1 = h - 1;
    for (uint32_t y = y0; y < y1; y++)
        for (uint32_t x = 1; x + 1 < w; x++) {
            double e = eroded(src, x, y);
            if (!isfinite(e)) continue;
            if (e > emax) emax = e;
            esum += e; esq += e * e; en += 1;
        }
    *es = (eroded_sums){emax, esum, esq, en};
}

static pc_status search_scalar(const csrc *src, pc_workspace *ws, spot_search *out)
{
    const uint32_t w = src->f->width, h = src->f->height;
    /* pass 1: brightest eroded sample, and the noise floor (median-free: the mean and spread) */
    eroded_sums es;
    eroded_rows(src, 0, h, &es);
    const double emax = es.emax, esum = es.esum, esq = es.esq, en = es.en;
    pc_status st = level_from(emax, esum, esq, en, &out->level);
    if (st != PC_OK) return st;
    out->emax = emax;
    /* pass 2: centroid and size of the bright region */
    bright_region(src, out->level, 0, 0.5 * (double)w, 0.5 * (double)h, INFINITY, &out->rg);
    if (!compact(&out->rg, w, h) &&
        !(locate_dense(src, out->level, ws, NULL, NULL, &out->rg) && compact(&out->rg, w, h)))
        return PC_ERR_NO_BEAM;
    return PC_OK;
}

/* ---- the fast path: 16-bit samples read directly, bands below the level skipped ---- */

static inline int32_t min32(int32_t a, int32_t b) { return b < a ? b : a; }

/* Row y of a 16-bit frame. */
static inline const uint16_t *row_u16(const pc_frame *f, uint32_t y)
{
    return (const uint16_t *)f->data + (size_t)y * f->stride;
}

/* Sample x of row r minus the dark's (dr NULL: none), as pc_sample_sub gives it. */
static inline int32_t sub_u16(const uint16_t *r, const uint16_t *dr, uint32_t x)
{
    return dr ? (int32_t)r[x] - (int32_t)dr[x] : (int32_t)r[x];
}

typedef struct { int32_t max; int64_t sum; uint64_t sq; } erode_row_stats;

/* One row of pass 1 without a dark: the loop the compiler keeps free of the dark's test. */
static void erode_row_plain(const uint16_t *u, const uint16_t *c, const uint16_t *n, uint32_t w,
                            erode_row_stats *rs)
{
    int32_t mx = INT32_MIN;
    int64_t sum = 0;
    uint64_t sq = 0;
    for (uint32_t x = 1; x + 1 < w; x++) {
        int32_t m = c[x];
        m = min32(m, c[x - 1]);
        m = min32(m, c[x + 1]);
        m = min32(m, u[x]);
        m = min32(m, n[x]);
        mx = m > mx ? m : mx;
        sum += m;
        const uint16_t a = (uint16_t)(m < 0 ? -m : m); /* |m| <= 65535: a 16-bit square */
        sq += (uint32_t)a * a;
    }
    rs->max = mx; rs->sum = sum; rs->sq = sq;
}

/* One row of pass 1, dark subtracted. */
static void erode_row_dark(const uint16_t *u, const uint16_t *c, const uint16_t *n,
                           const uint16_t *du, const uint16_t *dc, const uint16_t *dn, uint32_t w,
                           erode_row_stats *rs)
{
    int32_t mx = INT32_MIN;
    int64_t sum = 0;
    uint64_t sq = 0;
    for (uint32_t x = 1; x + 1 < w; x++) {
        int32_t m = (int32_t)c[x] - dc[x];
        m = min32(m, (int32_t)c[x - 1] - dc[x - 1]);
        m = min32(m, (int32_t)c[x + 1] - dc[x + 1]);
        m = min32(m, (int32_t)u[x] - du[x]);
        m = min32(m, (int32_t)n[x] - dn[x]);
        mx = m > mx ? m : mx;
        sum += m;
        const uint16_t a = (uint16_t)(m < 0 ? -m : m); /* |m| <= 65535: a 16-bit square */
        sq += (uint32_t)a * a;
    }
    rs->max = mx; rs->sum = sum; rs->sq = sq;
}

/* The smallest integer t with t >= v, clamped to [lo, hi]: for integer samples, "sample >= v"
 * is "sample >= t". NaN gives lo, as !(sample < NaN) holds for every sample (is_sat). */
static int32_t int_threshold(double v, int32_t lo, int32_t hi)
{
    double t = ceil(v);
    return !(t > (double)lo) ? lo : t >= (double)hi ? hi : (int32_t)t;
}

typedef struct { int64_t n, nsat, sx, sxx; } bright_row_sums;

/* One row of bright_region_u16: the eroded samples at or above thr counted, their x and x^2
 * summed (integers: a loop the compiler can vectorise). */
static void bright_row(const uint16_t *u, const uint16_t *c, const uint16_t *nx, const uint16_t *du,
                       const uint16_t *dc, const uint16_t *dn, uint32_t w, int32_t thr, int32_t sat,
                       bright_row_sums *rs)
{
    int64_t n = 0, nsat = 0, sx = 0, sxx = 0;
    if (du) {
        for (uint32_t x = 1; x + 1 < w; x++) {
            int32_t m = (int32_t)c[x] - dc[x];
            m = min32(m, (int32_t)c[x - 1] - dc[x - 1]);
            m = min32(m, (int32_t)c[x + 1] - dc[x + 1]);
            m = min32(m, (int32_t)u[x] - du[x]);
            m = min32(m, (int32_t)nx[x] - dn[x]);
            int64_t in = m >= thr;
            n += in;
            nsat += in & (c[x] >= sat);
            sx += in * (int64_t)x;
            sxx += in * (int64_t)x * x;
        }
    } else {
        for (uint32_t x = 1; x + 1 < w; x++) {
            int32_t m = c[x];
            m = min32(m, c[x - 1]);
            m = min32(m, c[x + 1]);
            m = min32(m, u[x]);
            m = min32(m, nx[x]);
            int64_t in = m >= thr;
            n += in;
            nsat += in & (c[x] >= sat);
            sx += in * (int64_t)x;
            sxx += in * (int64_t)x * x;
        }
    }
    rs->n = n; rs->nsat = nsat; rs->sx = sx; rs->sxx = sxx;
}

/* The bright region over the whole frame (bright_region with radius INFINITY and the radius-1
 * erosion), visiting only the bands that reach level. Sums of pixel centres x + 0.5 in
 * integers: the reference's double sums of half-integers are exact below 2^53, so the two agree
 * exactly for any region smaller than about 3e7 pixels. */
typedef struct { int64_t n, nsat, sx, sxx, sy, syy; } bright_sums;

/* bright_region_u16's integer sums over the interior rows of [y0, y1) (y0 a band's first row). */
static void bright_rows_u16(const pc_frame *f, const pc_frame *d, double level,
                            const double *band_max, uint32_t y0, uint32_t y1, bright_sums *bs)
{
    const uint32_t w = f->width, h = f->height;
    const int32_t thr = int_threshold(level, -65536, 65536);
    const int32_t sat = int_threshold(f->saturation_dn, 0, 65536);
    int64_t n = 0, nsat = 0, sx = 0, sxx = 0, sy = 0, syy = 0;
    if (y0 < 1) y0 = 1;
    if (y1 > h - 1) y1 = h - 1;
    for (uint32_t y = y0; y < y1; y++) {
        if (!(band_max[y / BAND_ROWS] >= level)) { y = (y / BAND_ROWS + 1) * BAND_ROWS - 1; continue; }
        bright_row_sums rs;
        bright_row(row_u16(f, y - 1), row_u16(f, y), row_u16(f, y + 1),
                   d ? row_u16(d, y - 1) : NULL, d ? row_u16(d, y) : NULL,
                   d ? row_u16(d, y + 1) : NULL, w, thr, sat, &rs);
        n += rs.n; nsat += rs.nsat; sx += rs.sx; sxx += rs.sxx;
        sy += rs.n * (int64_t)y;
        syy += rs.n * (int64_t)y * y;
    }
    *bs = (bright_sums){n, nsat, sx, sxx, sy, syy};
}

/* The bright region from its integer sums (bright_region_u16). */
static void region_from_sums(const bright_sums *bs, uint32_t w, uint32_t h, region *out)
{
    const int64_t n = bs->n, nsat = bs->nsat, sx = bs->sx, sxx = bs->sxx, sy = bs->sy, syy = bs->syy;
    /* sum (x + 0.5) = sx + n/2, sum (x + 0.5)^2 = sxx + sx + n/4 */
    const double dn = (double)n;
    const double sxd = (double)sx + 0.5 * dn, syd = (double)sy + 0.5 * dn;
    const double sxxd = (double)(sxx + sx) + 0.25 * dn, syyd = (double)(syy + sy) + 0.25 * dn;
    out->n = dn;
    out->nsat = (double)nsat;
    out->cx = n > 0 ? sxd / dn : 0.5 * (double)w;
    out->cy = n > 0 ? syd / dn : 0.5 * (double)h;
    out->spread2 = n > 0 ? (sxxd / dn - out->cx * out->cx) + (syyd / dn - out->cy * out->cy) : INFINITY;
}

static void bright_region_u16(const pc_frame *f, const pc_frame *d, double level,
                              const double *band_max, region *out)
{
    bright_sums bs;
    bright_rows_u16(f, d, level, band_max, 0, f->height, &bs);
    region_from_sums(&bs, f->width, f->height, out);
}

/* dense_projections for 16-bit samples: a radius-2 cross above level contains a radius-1 one,
 * so bands below the level hold none. */
static void dense_rows_u16(const pc_frame *f, const pc_frame *d, double level, double *col,
                           double *row, const double *band_max, uint32_t y0, uint32_t y1)
{
    const uint32_t w = f->width, h = f->height;
    const uint16_t *r[5], *dr[5] = {NULL, NULL, NULL, NULL, NULL};
    if (y0 < 2) y0 = 2;
    if (y1 > h - 2) y1 = h - 2;
    for (uint32_t y = y0; y < y1; y++) {
        if (!(band_max[y / BAND_ROWS] >= level)) { y = (y / BAND_ROWS + 1) * BAND_ROWS - 1; continue; }
        for (int i = 0; i < 5; i++) {
            r[i] = row_u16(f, y - 2 + (uint32_t)i);
            if (d) dr[i] = row_u16(d, y - 2 + (uint32_t)i);
        }
        for (uint32_t x = 2; x + 2 < w; x++) {
            int32_t m = sub_u16(r[2], dr[2], x);
            m = min32(m, sub_u16(r[2], dr[2], x - 1));
            m = min32(m, sub_u16(r[2], dr[2], x + 1));
            m = min32(m, sub_u16(r[2], dr[2], x - 2));
            m = min32(m, sub_u16(r[2], dr[2], x + 2));
            m = min32(m, sub_u16(r[1], dr[1], x));
            m = min32(m, sub_u16(r[3], dr[3], x));
            m = min32(m, sub_u16(r[0], dr[0], x));
            m = min32(m, sub_u16(r[4], dr[4], x));
            if ((double)m >= level) {
                col[x / DENSE_BLOCK_PX] += 1;
                row[y / DENSE_BLOCK_PX] += 1;
            }
        }
    }
}

/* Pass 1 of search_u16 over the interior rows of [y0, y1): each band's largest eroded sample
 * into band_max, the extremes and sums into es (integers). */
static void erode_rows(const pc_frame *frame, const pc_frame *dark, double *band_max, uint32_t y0,
                       uint32_t y1, erode_row_stats *es)
{
    const uint32_t w = frame->width, h = frame->height;
    int32_t emax = INT32_MIN;
    int64_t esum = 0;
    uint64_t esq = 0;
    if (y0 < 1) y0 = 1;
    if (y1 > h - 1) y1 = h - 1;
    for (uint32_t y = y0; y < y1; y++) {
        erode_row_stats rs;
        if (dark)
            erode_row_dark(row_u16(frame, y - 1), row_u16(frame, y), row_u16(frame, y + 1),
                           row_u16(dark, y - 1), row_u16(dark, y), row_u16(dark, y + 1), w, &rs);
        else
            erode_row_plain(row_u16(frame, y - 1), row_u16(frame, y), row_u16(frame, y + 1), w, &rs);
        if (rs.max > emax) emax = rs.max;
        if ((double)rs.max > band_max[y / BAND_ROWS]) band_max[y / BAND_ROWS] = (double)rs.max;
        esum += rs.sum;
        esq += rs.sq;
    }
    es->max = emax; es->sum = esum; es->sq = esq;
}

/* ---- the fast path's full-frame passes on the caller's executor (pc_parallel) ----
 * Bands of whole BAND_ROWS row bands (band_max and the row projection: each band its own
 * entries), weighted by the rows each pass visits; every sum is an integer (the projections
 * integers held in doubles), so any number of bands gives the one-thread result exactly. */
typedef enum {
    STAGE_ERODE, STAGE_BRIGHT, STAGE_DENSE, STAGE_SCALAR_ERODE, STAGE_SCALAR_BRIGHT
} center_stage;

typedef struct {
    _Alignas(64) erode_row_stats es; /* each thread's own cache line */
    bright_sums bs;
    eroded_sums ss;                  /* the scalar path's */
    region_sums rs;
} center_part;

typedef struct {
    const pc_frame *f, *d;
    const csrc *src;         /* the scalar stages' frame */
    center_stage stage;
    double level;
    double *band_max;
    double *col0, *row;      /* STAGE_DENSE: band 0's column projection, the row projection */
    uint32_t ncol;
    pc_parallel *par;
    uint32_t y_lo[PC_MAX_THREADS + 1];
    center_part part[PC_MAX_THREADS];
} center_job;

static void center_split(center_job *j, uint32_t parts)
{
    const uint32_t h = j->f->height, bands = (h + BAND_ROWS - 1) / BAND_ROWS;
    double total = 0, cum = 0;
    const int uniform = j->stage != STAGE_BRIGHT && j->stage != STAGE_DENSE;
    for (uint32_t b = 0; b < bands; b++)
        total += uniform || j->band_max[b] >= j->level ? 1.0 : 0.0;
    uint32_t part = 1;
    j->y_lo[0] = 0;
    for (uint32_t b = 0; b < bands && part < parts; b++) {
        cum += uniform || j->band_max[b] >= j->level ? 1.0 : 0.0;
        while (part < parts && cum >= total * (double)part / (double)parts)
            j->y_lo[part++] = (b + 1) * BAND_ROWS < h ? (b + 1) * BAND_ROWS : h;
    }
    while (part < parts) j->y_lo[part++] = h;
    j->y_lo[parts] = h;
}

static void center_task(void *arg, uint32_t part, uint32_t parts)
{
    center_job *j = arg;
    (void)parts;
    const uint32_t y0 = j->y_lo[part], y1 = j->y_lo[part + 1];
    center_part *p = &j->part[part];
    if (j->stage == STAGE_ERODE) {
        erode_rows(j->f, j->d, j->band_max, y0, y1, &p->es);
    } else if (j->stage == STAGE_BRIGHT) {
        bright_rows_u16(j->f, j->d, j->level, j->band_max, y0, y1, &p->bs);
    } else if (j->stage == STAGE_SCALAR_ERODE) {
        eroded_rows(j->src, y0, y1, &p->ss);
    } else if (j->stage == STAGE_SCALAR_BRIGHT) {
        bright_region_rows(j->src, j->level, 0, 0.5 * (double)j->f->width,
                           0.5 * (double)j->f->height, INFINITY, y0, y1, &p->rs);
    } else {
        double *col = part ? j->par->band[part - 1].col : j->col0;
        if (part) memset(col, 0, j->ncol * sizeof col[0]);
        dense_rows_u16(j->f, j->d, j->level, col, j->row, j->band_max, y0, y1);
    }
}

/* One stage over the bands; parts from pc_parallel_parts (2 or more). */
static void center_run(center_job *j, uint32_t parts)
{
    center_split(j, parts);
    j->par->run(j->par->ctx, center_task, j, parts);
}

static void dense_projections_u16(const pc_frame *f, const pc_frame *d, double level, double *col,
                                  double *row, const double *band_max, pc_parallel *par)
{
    const uint32_t parts = pc_parallel_parts(par);
    if (parts < 2) {
        dense_rows_u16(f, d, level, col, row, band_max, 0, f->height);
        return;
    }
    center_job j = {.f = f, .d = d, .stage = STAGE_DENSE, .level = level,
                    .band_max = (double *)(uintptr_t)band_max, .col0 = col, .row = row,
                    .ncol = (f->width + DENSE_BLOCK_PX - 1) / DENSE_BLOCK_PX, .par = par};
    center_run(&j, parts);
    for (uint32_t part = 1; part < parts; part++)
        for (uint32_t i = 0; i < j.ncol; i++) col[i] += par->band[part - 1].col[i];
}

/* search_u16's pass 1 over par's bands: the sums as erode_rows over the frame gives them. */
static void erode_rows_parallel(const pc_frame *frame, const pc_frame *dark, double *band_max,
                                pc_parallel *par, erode_row_stats *es)
{
    const uint32_t parts = pc_parallel_parts(par);
    if (parts < 2) {
        erode_rows(frame, dark, band_max, 0, frame->height, es);
        return;
    }
    center_job j = {.f = frame, .d = dark, .stage = STAGE_ERODE, .band_max = band_max, .par = par};
    center_run(&j, parts);
    *es = j.part[0].es;
    for (uint32_t part = 1; part < parts; part++) {
        const erode_row_stats *e = &j.part[part].es;
        if (e->max > es->max) es->max = e->max;
        es->sum += e->sum;
        es->sq += e->sq;
    }
}

static void bright_region_u16_parallel(const pc_frame *f, const pc_frame *d, double level,
                                       const double *band_max, pc_parallel *par, region *out)
{
    const uint32_t parts = pc_parallel_parts(par);
    if (parts < 2) {
        bright_region_u16(f, d, level, band_max, out);
        return;
    }
    center_job j = {.f = f, .d = d, .stage = STAGE_BRIGHT, .level = level,
                    .band_max = (double *)(uintptr_t)band_max, .par = par};
    center_run(&j, parts);
    bright_sums bs = j.part[0].bs;
    for (uint32_t part = 1; part < parts; part++) {
        const bright_sums *b = &j.part[part].bs;
        bs.n += b->n; bs.nsat += b->nsat; bs.sx += b->sx; bs.sxx += b->sxx;
        bs.sy += b->sy; bs.syy += b->syy;
    }
    region_from_sums(&bs, f->width, f->height, out);
}

/* search_scalar (a colour or a float frame) with its two full-frame passes over par's bands. The
 * bright region's sums are of half-integers and their squares, exact in any order: identical to
 * one thread's. Pass 1's sums of the eroded samples are doubles merged in band order: the level
 * may differ from one thread's in its last bits (about 1e-16 relative), the region the same
 * unless a sample lies within that of the level. The dense search (stuck clusters) stays on one
 * thread. */
static pc_status search_scalar_parallel(const csrc *src, pc_workspace *ws, spot_search *out)
{
    const uint32_t parts = pc_parallel_parts(ws->parallel);
    if (parts < 2) return search_scalar(src, ws, out);
    const uint32_t w = src->f->width, h = src->f->height;
    center_job j = {.f = src->f, .d = src->d, .src = src, .stage = STAGE_SCALAR_ERODE,
                    .par = ws->parallel};
    center_run(&j, parts);
    eroded_sums es = j.part[0].ss;
    for (uint32_t part = 1; part < parts; part++) {
        const eroded_sums *e = &j.part[part].ss;
        if (e->emax > es.emax) es.emax = e->emax;
        es.esum += e->esum; es.esq += e->esq; es.en += e->en;
    }
    pc_status st = level_from(es.emax, es.esum, es.esq, es.en, &out->level);
    if (st != PC_OK) return st;
    out->emax = es.emax;
    j.stage = STAGE_SCALAR_BRIGHT;
    j.level = out->level;
    center_run(&j, parts);
    region_sums rs = j.part[0].rs;
    for (uint32_t part = 1; part < parts; part++) {
        const region_sums *r = &j.part[part].rs;
        rs.sx += r->sx; rs.sy += r->sy; rs.sxx += r->sxx; rs.syy += r->syy;
        rs.n += r->n; rs.nsat += r->nsat;
    }
    region_from(&rs, 0.5 * (double)w, 0.5 * (double)h, &out->rg);
    if (!compact(&out->rg, w, h) &&
        !(locate_dense(src, out->level, ws, NULL, NULL, &out->rg) && compact(&out->rg, w, h)))
        return PC_ERR_NO_BEAM;
    return PC_OK;
}

/* search_scalar for 16-bit frames: pass 1 on the samples themselves, keeping each band's
 * largest eroded sample, then the later passes only where a band reaches the level. */
static pc_status search_u16(const pc_frame *frame, const pc_frame *dark, pc_workspace *ws,
                            spot_search *out)
{
    const csrc mono = {frame, dark, 0, {1, 1, 1, 1}, {0, 0, 0, 0}, 0, {0}, {0}, 0, 0};
    const uint32_t w = frame->width, h = frame->height;
    double *band_max = ws->scratch_c;
    const uint32_t bands = (h + BAND_ROWS - 1) / BAND_ROWS;
    for (uint32_t b = 0; b < bands; b++) band_max[b] = -INFINITY;
    erode_row_stats es;
    erode_rows_parallel(frame, dark, band_max, ws->parallel, &es);
    const int32_t emax = es.max;
    const int64_t esum = es.sum;
    const uint64_t esq = es.sq;
    double en = (double)(w - 2) * (double)(h - 2);
    pc_status st = level_from(emax == INT32_MIN ? -INFINITY : (double)emax, (double)esum,
                              (double)esq, en, &out->level);
    if (st != PC_OK) return st;
    out->emax = (double)emax;
    bright_region_u16_parallel(frame, dark, out->level, band_max, ws->parallel, &out->rg);
    if (!compact(&out->rg, w, h) &&
        !(locate_dense(&mono, out->level, ws, dense_projections_u16, band_max, &out->rg) &&
          compact(&out->rg, w, h)))
        return PC_ERR_NO_BEAM;
    return PC_OK;
}

/* From the search's spot: its size and total, then the refinement on the halo. */
static pc_status center_from_spot(const csrc *src, const pc_settings *s, pc_workspace *ws,
                                  const spot_search *sp, pc_center *out)
{
    const uint32_t w = src->f->width, h = src->f->height;
    /* lit: the region's pixels stand for samples lit_mx, lit_my from them */
    const double n = sp->rg.n, nsat = sp->rg.nsat, cx = sp->rg.cx + src->lit_mx,
                 cy = sp->rg.cy + src->lit_my;
    out->found = 1;
    /* a saturated spot is the saturated region (halo below saturation stays usable) */
    out->spot_radius_px = sqrt((nsat > 0 ? nsat : n) / M_PI);
    out->spot_peak_dn = sp->emax;
    out->spot_saturated_px = (uint32_t)nsat;
    out->x_px = cx;
    out->y_px = cy;
    out->err_px = 0.5;

    /* the spot's total inside twice its radius (meaningful when it is not saturated) */
    double rt = 2.0 * out->spot_radius_px + 2.0, tot = 0;
    /* columns beyond cx +- rt cannot pass the disc's test: not visited */
    const double xa = floor(cx - rt - 1.0), xb = ceil(cx + rt + 1.0);
    const uint32_t x_lo = xa > 0 ? (xa < (double)w ? (uint32_t)xa : w) : 0;
    const uint32_t x_hi = xb > 0 ? (xb < (double)w ? (uint32_t)xb : w) : 0;
    for (uint32_t y = 0; y < h; y++) {
        double dy = (double)y + 0.5 - cy;
        if (fabs(dy) > rt) continue;
        for (uint32_t x = x_lo; x < x_hi; x++) {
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

/* fast: 16-bit mono frames take search_u16 (a colour frame's scaled or lit-channel samples need
 * the generic path) */
static pc_status find_center(const csrc *src, const pc_settings *s, pc_workspace *ws, int fast,
                             pc_center *out)
{
    const pc_frame *frame = src->f;
    memset(out, 0, sizeof *out);
    const uint32_t w = frame->width, h = frame->height;
    out->x_px = 0.5 * (double)w;
    out->y_px = 0.5 * (double)h;
    out->err_px = INFINITY;
    if (w < 5 || h < 5) return PC_ERR_NO_BEAM;
    spot_search sp;
    pc_status st = fast && !src->colour && !src->lit && frame->format == PC_PIXFMT_U16
                       ? search_u16(frame, src->d, ws, &sp)
                       : fast ? search_scalar_parallel(src, ws, &sp) : search_scalar(src, ws, &sp);
    if (st != PC_OK) return st;
    return center_from_spot(src, s, ws, &sp, out);
}

pc_status pc_find_center(const pc_frame *frame, const pc_frame *dark, const pc_settings *s,
                         pc_workspace *ws, pc_center *out)
{
    const csrc src = {frame, dark, 0, {1, 1, 1, 1}, {0, 0, 0, 0}, 0, {0}, {0}, 0, 0};
    return find_center(&src, s, ws, 1, out);
}

pc_status pc_find_center_reference(const pc_frame *frame, const pc_frame *dark,
                                   const pc_settings *s, pc_workspace *ws, pc_center *out)
{
    const csrc src = {frame, dark, 0, {1, 1, 1, 1}, {0, 0, 0, 0}, 0, {0}, {0}, 0, 0};
    return find_center(&src, s, ws, 0, out);
}

/* A light of channel ch alone: every pixel reads its cell's pixel of ch (a green the other pixel
 * of its row), so the search sees that channel's samples, each standing for its cell. A sample
 * shows up where the pixels reading it lie, on average mean(-offset) from it: the bright
 * region's centroid is moved back by that (half a pixel per axis for r and b, none for g), and
 * the refinement takes each sample at its own pixel. Each sample is read by 4 / (its cell's
 * pixels of ch) pixels, which the refinement counts as independent: its error times the square
 * root of that. */
static pc_status find_center_lit(csrc *src, const pc_settings *s, uint32_t ch, pc_workspace *ws,
                                 pc_center *out)
{
    src->colour = 0;
    src->lit = 1;
    double mx = 0, my = 0, own = 0;
    for (uint32_t i = 0; i < 4; i++) {
        static const uint32_t tries[3] = {1u, 2u, 3u}; /* the row's other pixel, the column's, the diagonal */
        int dx = 0, dy = 0;
        if (pc_cfa_cell_channel(s->cfa, i) == ch) {
            own += 1;
        } else {
            for (uint32_t t = 0; t < 3; t++) {
                const uint32_t j = i ^ tries[t];
                if (pc_cfa_cell_channel(s->cfa, j) != ch) continue;
                dx = (int)(j & 1u) - (int)(i & 1u);
                dy = (int)(j >> 1) - (int)(i >> 1);
                break;
            }
        }
        src->lit_dx[i] = dx;
        src->lit_dy[i] = dy;
        mx += 0.25 * dx;
        my += 0.25 * dy;
    }
    src->lit_mx = mx;
    src->lit_my = my;
    pc_status st = find_center(src, s, ws, 0, out);
    if (st != PC_OK) return st;
    if (own > 0) out->err_px *= sqrt(4.0 / own);
    return PC_OK;
}

pc_status pc_find_center_cfa(const pc_frame *frame, const pc_frame *dark, const pc_settings *s,
                             const double channel_scale[PC_MAX_CHANNELS], pc_workspace *ws,
                             pc_center *out)
{
    csrc src = {frame, dark, s->cfa != PC_CFA_MONO, {1, 1, 1, 1}, {0, 0, 0, 0}, 0, {0}, {0}, 0, 0};
    uint32_t lit_ch = PC_MAX_CHANNELS;
    for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++)
        if (s->lit_channels == 1u << ch) lit_ch = ch;
    if (src.colour && lit_ch < PC_MAX_CHANNELS)
        return find_center_lit(&src, s, lit_ch, ws, out);
    if (src.colour)
        for (uint32_t i = 0; i < 4; i++) {
            src.cell_ch[i] = pc_cfa_cell_channel(s->cfa, i);
            src.cell_scale[i] = channel_scale[src.cell_ch[i]];
        }
    return find_center(&src, s, ws, 1, out);
}
