/* From the annuli to p: mean profile Psi with its uncertainty, Phi = 2 pi r Psi, the radial
 * derivative by local weighted quadratic regression (Savitzky-Golay-like) whose window widens
 * until the derivative's relative error meets a target or, with deriv_bias_sigma set, until its
 * bias measured against a wider window exceeds its noise (docs/PHYSICS.md "Profile and
 * derivative"), the exact-geometry inversion with the
 * slant correction (docs/PHYSICS.md "Exact geometry"), flags, and the HG fit that fixes the scale. */
#include <math.h>
#include <string.h>
#include "pc_internal.h"

#define BIN_UNUSABLE (PC_FLAG_IN_SPOT | PC_FLAG_BEYOND_FRAME | PC_FLAG_FEW_PIXELS | PC_FLAG_SATURATED)

/* Psi at the bin centre from a fit linear in r^2 within the bin; spread about that trend. */
static void bin_profile(const pc_annuli *a, uint32_t k, double r_c, double *psi, double *psi_err)
{
    double n = (double)a->count[k];
    double e0 = a->dr_px * (double)k;
    double mv = a->sum[k] / n, mq = a->sum_r2[k] / n;
    double sqq = a->sum_r4[k] - a->sum_r2[k] * mq;
    double svq = a->sum_v_r2[k] - a->sum[k] * mq;
    double svv = a->sum_sq[k] - a->sum[k] * mv;
    double b = sqq > 1e-9 * (a->sum_r4[k] + 1e-300) ? svq / sqq : 0.0;
    double q_c = r_c * r_c - e0 * e0;
    double res = svv - b * svq;
    double var = n > 2 ? (res > 0 ? res : 0) / (n - 2) : 0;
    double lever = sqq > 0 ? (q_c - mq) * (q_c - mq) / sqq : 0;
    *psi = mv + b * (q_c - mq);
    /* floor: one DN's quantisation, 1/12 DN^2 per sample */
    *psi_err = sqrt(var * (1.0 / n + lever) + 1.0 / (12.0 * n));
}

/* Weighted quadratic fit of y over [lo, hi] about x0: value c0, slope c1, and the inverse of the
 * normal matrix (symmetric: v00 v01 v02 / v11 v12), which makes c0, c1 linear maps of y. */
typedef struct { double c0, c1, c2, v00, v11, v01, v02, v12; } quad_fit;

static int local_quadratic(const double *x, const double *y, const double *ey, uint32_t lo,
                           uint32_t hi, double x0, quad_fit *q)
{
    double s[5] = {0}, t[3] = {0};
    for (uint32_t j = lo; j <= hi; j++) {
        double u = x[j] - x0, w = 1.0 / (ey[j] * ey[j]), p = w;
        for (int m = 0; m < 5; m++) {
            s[m] += p;
            if (m < 3) t[m] += p * y[j];
            p *= u;
        }
    }
    /* normal matrix [[s0 s1 s2][s1 s2 s3][s2 s3 s4]] is symmetric; inverse by cofactors */
    double c00 = s[2] * s[4] - s[3] * s[3], c01 = -(s[1] * s[4] - s[3] * s[2]);
    double c02 = s[1] * s[3] - s[2] * s[2], c11 = s[0] * s[4] - s[2] * s[2];
    double c12 = -(s[0] * s[3] - s[1] * s[2]);
    double det = s[0] * c00 + s[1] * c01 + s[2] * c02;
    if (!(fabs(det) > 0) || !isfinite(det)) return -1;
    q->c0 = (c00 * t[0] + c01 * t[1] + c02 * t[2]) / det;
    q->c1 = (c01 * t[0] + c11 * t[1] + c12 * t[2]) / det;
    q->c2 = (c02 * t[0] + c12 * t[1] + (s[0] * s[2] - s[1] * s[1]) * t[2]) / det;
    q->v00 = c00 / det;
    q->v11 = c11 / det;
    q->v01 = c01 / det;
    q->v02 = c02 / det;
    q->v12 = c12 / det;
    return isfinite(q->c1) && isfinite(q->c0) && q->v11 >= 0 && q->v00 >= 0 ? 0 : -1;
}

/* -dPhi/dr at bin k over [lo, hi]. Phi is close to a power law r^a, which a quadratic fits
 * badly over a wide window; so the fit is made on u = Phi m, m = exp(-a x - c x^2 / 2),
 * x = ln(r / r_k), with the log-slope a and log-curvature c of Phi through the window's two
 * ends and its middle. u is linear in Phi (no log of noisy values), nearly flat, and since
 * m(r_k) = 1, m'(r_k) = -a / r_k: dPhi/dr = u' + u a / r at r_k. Without c, the bending of
 * Phi's log-slope near the spot (a from -0.17 to -0.49 over 30 px on make run's bench) left
 * the derivative 1 to 4 % low in the first ten bins outside the spot. */
/* The derivative as a linear map: d = -sum_j w_j m_j (P0 + P1 u + P2 u^2) Phi_j, u = r_j - r_k,
 * w_j = 1 / (Phi_err_j m_j)^2. */
typedef struct { double a, c, poly[3], chi2; } window_map;

static double window_m(double r_j, double r_k, double a, double c)
{
    double x = log(r_j / r_k);
    return exp(-a * x - 0.5 * c * x * x);
}

/* mean of ln Phi and ln r over n bins from j0 on, and the variance of the first; 0 if a Phi is
 * not positive */
static int log_group(const double *r, const double *phi, const double *phi_err, uint32_t j0,
                     uint32_t n, double *lx, double *ly, double *ly_var)
{
    double sx = 0, sy = 0, sv = 0;
    for (uint32_t j = j0; j < j0 + n; j++) {
        if (!(phi[j] > 0)) return 0;
        sx += log(r[j]);
        sy += log(phi[j]);
        sv += (phi_err[j] / phi[j]) * (phi_err[j] / phi[j]);
    }
    *lx = sx / (double)n;
    *ly = sy / (double)n;
    *ly_var = sv / ((double)n * (double)n);
    return 1;
}

static int window_derivative(const double *r, const double *phi, const double *phi_err,
                             double *uy, double *ue, uint32_t lo, uint32_t hi, uint32_t k,
                             double *d, double *d_err, window_map *map)
{
    uint32_t width = hi - lo + 1, ends = width / 4;
    if (ends < 1) ends = 1;
    double x0, y0, v0, x1, y1, v1, x2, y2, v2, a = 0, c = 0;
    uint32_t mid0 = lo + (width - ends) / 2;
    if (log_group(r, phi, phi_err, lo, ends, &x0, &y0, &v0) &&
        log_group(r, phi, phi_err, hi + 1 - ends, ends, &x2, &y2, &v2) && x2 > x0) {
        a = (y2 - y0) / (x2 - x0);
        if (width >= 3 * ends && log_group(r, phi, phi_err, mid0, ends, &x1, &y1, &v1) && x1 > x0 &&
            x2 > x1) {
            double d10 = x1 - x0, d21 = x2 - x1, f = 2.0 / (x2 - x0);
            double s01 = (y1 - y0) / d10, s12 = (y2 - y1) / d21;
            c = f * (s12 - s01);
            double c_var = f * f * (v2 / (d21 * d21) + v1 * (1 / d21 + 1 / d10) * (1 / d21 + 1 / d10) +
                                    v0 / (d10 * d10));
            /* where noise makes most of it, c is shrunk toward 0 (a plain power law) */
            c *= c * c / (c * c + c_var + 1e-300);
            /* the parabola's slope at r_k */
            a = s01 + c * (log(r[k]) - 0.5 * (x0 + x1));
        }
    }
    if (!isfinite(a) || fabs(a) > 20) a = 0;
    if (!isfinite(c) || fabs(c) > 20) c = 0;
    for (uint32_t j = lo; j <= hi; j++) {
        double m = window_m(r[j], r[k], a, c);
        uy[j] = phi[j] * m;
        ue[j] = phi_err[j] * m;
    }
    quad_fit q;
    if (local_quadratic(r, uy, ue, lo, hi, r[k], &q) != 0) return -1;
    double b = a / r[k], chi2 = 0;
    for (uint32_t j = lo; j <= hi; j++) { /* the window's misfit: residuals against their noise */
        double u = r[j] - r[k], e = (uy[j] - q.c0 - u * (q.c1 + u * q.c2)) / ue[j];
        chi2 += e * e;
    }
    map->chi2 = chi2;
    *d = -(q.c1 + q.c0 * b);
    map->a = a;
    map->c = c;
    map->poly[0] = q.v01 + b * q.v00;
    map->poly[1] = q.v11 + b * q.v01;
    map->poly[2] = q.v12 + b * q.v02;
    double var = q.v11 + b * b * q.v00 + 2.0 * b * q.v01;
    *d_err = sqrt(var > 0 ? var : 0);
    return isfinite(*d) && isfinite(*d_err) ? 0 : -1;
}

/* The window of 2h+1 usable bins around k, as centred as the flags allow. Near the spot
 * (unusable bins inside) Phi bends sharply and a quadratic shifted outward extrapolates badly,
 * so that shift is at most one bin; at the frame's edge Phi is smooth and any shift inward is
 * allowed. */
static int pick_window(const uint16_t *flags, uint32_t n, uint32_t k, uint32_t h, uint32_t *lo,
                       uint32_t *hi)
{
    uint32_t width = 2 * h + 1;
    if (width > n) return -1;
    for (uint32_t shift = 0; shift <= h; shift++) {
        for (int side = 0; side < 2; side++) {
            if (shift == 0 && side) continue;
            if (!side && shift > 1) continue;
            long start = (long)k - (long)h + (side ? -(long)shift : (long)shift);
            if (start < 0 || start + (long)width > (long)n) continue;
            uint32_t s0 = (uint32_t)start, ok = 1;
            for (uint32_t j = s0; j < s0 + width; j++)
                if (flags[j] & BIN_UNUSABLE) { ok = 0; break; }
            if (ok) { *lo = s0; *hi = s0 + width - 1; return 0; }
        }
    }
    return -1;
}

/* The chi-square a window's residuals stay below unless its quadratic does not follow the data:
 * the 0.1 % upper quantile for dof degrees of freedom (Wilson-Hilferty, within 2 % for dof >= 2). */
static double chi2_quantile(uint32_t dof, double z)
{
    if (dof < 1) return INFINITY;
    double v = (double)dof, c = 2.0 / (9.0 * v);
    double t = 1.0 - c + z * sqrt(c);
    return v * t * t * t;
}

static double chi2_limit(uint32_t dof) { return chi2_quantile(dof, 3.09); /* the 0.1 % quantile */ }

typedef struct { uint32_t lo, hi; double d, d_err; window_map map; } derivative_window;

/* Widths a bin's window may take: deriv_half_width, then one bin more up to 24, then 1/8 more. */
#define MAX_WIDTHS 64
/* The h^2 law holds while the wider window H is narrow against the structure; once H spans a
 * lobe its bias saturates and (d_h - d_H) / ((H/h)^2 - 1) falls short of b_h. The bias enters
 * p_err times this factor, set on the Mie scene (tests/test_mie.c: 91 % of the bins within
 * 2 sigma with 1.5 before the window's weights took Phi's log-curvature, 89.6 % after, 91.7 %
 * with 1.75; with 1 an earlier variant of this rule left 86 %, 2 gave 96 %); on the HG 0.9
 * bench the pulls' std is then 0.82 (0.95 with the noise target alone). */
#define BIAS_SHORTFALL 2.0
/* An edge window stops where its quadratic misses the data by more than this normal quantile
 * of chi^2 (Wilson-Hilferty): it is tested at every width, tens of times. */
#define EDGE_MISFIT_Z 4.26
static uint32_t next_width(uint32_t h) { return h < 24 ? h + 1 : h + h / 8; }

typedef struct {
    derivative_window w[MAX_WIDTHS];
    double h[MAX_WIDTHS];
    uint32_t count, next, h_cap;
    int done;
} width_ladder;

/* The next width's derivative onto the ladder; 0 once there is none (window or fit impossible). */
static int ladder_grow(width_ladder *l, pc_result *o, const double *phi, const double *phi_err,
                       uint32_t n, uint32_t k)
{
    if (l->done || l->count >= MAX_WIDTHS || l->next > l->h_cap) return l->done = 1, 0;
    derivative_window *w = &l->w[l->count];
    if (pick_window(o->flags, n, k, l->next, &w->lo, &w->hi) != 0 ||
        window_derivative(o->r_px, phi, phi_err, o->p, o->p_err, w->lo, w->hi, k, &w->d, &w->d_err,
                          &w->map) != 0)
        return l->done = 1, 0;
    l->h[l->count++] = (double)l->next;
    l->next = next_width(l->next);
    return 1;
}

/* Var(d_x - d_y) of two windows of bin k, from their linear maps of the independent Phi_j
 * (window_derivative's d = -sum_j P(r_j - r_k) Phi_j / (Phi_err_j^2 m_j)). Each window has its
 * own log-slope and log-curvature, so the two are not nested fits and Var(d_x) - Var(d_y)
 * understates it. */
static double difference_variance(const double *r, const double *phi_err, uint32_t k,
                                  const derivative_window *x, const derivative_window *y)
{
    uint32_t lo = x->lo < y->lo ? x->lo : y->lo, hi = x->hi > y->hi ? x->hi : y->hi;
    double v = 0;
    for (uint32_t j = lo; j <= hi; j++) {
        double u = r[j] - r[k], cx = 0, cy = 0;
        if (j >= x->lo && j <= x->hi)
            cx = (x->map.poly[0] + u * (x->map.poly[1] + u * x->map.poly[2])) /
                 (phi_err[j] * window_m(r[j], r[k], x->map.a, x->map.c));
        if (j >= y->lo && j <= y->hi)
            cy = (y->map.poly[0] + u * (y->map.poly[1] + u * y->map.poly[2])) /
                 (phi_err[j] * window_m(r[j], r[k], y->map.a, y->map.c));
        v += (cx - cy) * (cx - cy);
    }
    return v;
}

static int centred(const derivative_window *w, uint32_t k)
{
    long off = (long)w->lo + (long)w->hi - 2 * (long)k;
    return off >= -2 && off <= 2;
}

/* The window of bin k (docs/PHYSICS.md "Profile and derivative"). A window of half-width h
 * smooths p: its derivative's bias grows as h^2 (the quadratic misses Phi's third derivative,
 * the curvature of p), its noise falls as h^-3/2. So the bias of width h shows against a width
 * H >= 2h: d_h - d_H = b_h (1 - (H/h)^2) + noise, which estimates b_h with the noise of that
 * difference, (sigma_h^2 - sigma_H^2) / ((H/h)^2 - 1)^2 for nested least-squares fits; its
 * square less that noise estimates b_h^2. The window widens from deriv_half_width until the
 * relative error meets deriv_rel_err, unless first the estimated |b_h| exceeds deriv_bias_sigma
 * sigma_h by more than twice its own noise (a margin that keeps noise alone from stopping a
 * window early, where its error would be large); then it stays at the width before. The bin's
 * error holds sigma_h and the estimated bias in quadrature (times BIAS_SHORTFALL).
 * o->p, o->p_err are scratch here. */
static int choose_window(pc_result *o, const double *phi, const double *phi_err, uint32_t n,
                         uint32_t k, uint32_t h_max, const pc_settings *s, derivative_window *out)
{
    const double ratio = s->deriv_bias_sigma;
    static const double partner = 2.0, partner_min = 1.5; /* H / h wanted; the least usable */
    width_ladder l;
    l.count = 0;
    l.next = s->deriv_half_width;
    l.h_cap = ratio > 0 ? 2 * h_max : h_max;
    l.done = 0;
    int chosen = -1;
    double chosen_b2 = 0;
    int tested = 0, last_seen = 0;
    for (uint32_t i = 0;; i++) {
        while (l.count <= i && ladder_grow(&l, o, phi, phi_err, n, k)) {}
        if (i >= l.count || l.h[i] > (double)h_max) break;
        const derivative_window *w = &l.w[i];
        double var = w->d_err * w->d_err, b2 = 0;
        if (ratio > 0) {
            while (l.h[l.count - 1] < partner * l.h[i] && ladder_grow(&l, o, phi, phi_err, n, k)) {}
            /* the partner: the narrowest width >= 2h, else the widest from 1.5h, centred on
             * k (one shifted off centre at the frame's edge extrapolates: its bias is not the
             * h^2 of a centred window) */
            uint32_t j = l.count - 1;
            while (j > i + 1 && l.h[j - 1] >= partner * l.h[i]) j--;
            while (j > i && !centred(&l.w[j], k)) j--;
            int stop = 0;
            if (l.h[j] >= partner_min * l.h[i]) {
                double f = (l.h[j] / l.h[i]) * (l.h[j] / l.h[i]) - 1.0, b = (w->d - l.w[j].d) / f;
                double noise = difference_variance(o->r_px, phi_err, k, w, &l.w[j]) / (f * f);
                b2 = b * b > noise ? b * b - noise : 0;
                /* stop where the bias is above the limit by more than 2.5 times its own noise */
                stop = fabs(b) > ratio * sqrt(var) + 2.5 * sqrt(noise);
                /* structure plainly there (4 sigma of the test's own noise: each bin runs
                 * tens of tests, and a false one here stops an edge window early) */
                last_seen = fabs(b) > 4.0 * sqrt(noise);
                tested = 1;
            } else if (tested) {
                /* no centred wider window (the frame's edge): nothing to test against. Where
                 * the last test saw structure, or this window's quadratic misses its data
                 * beyond the noise, the window stays at the last width; else the noise target
                 * decides */
                stop = last_seen || w->map.chi2 > chi2_quantile(w->hi - w->lo + 1 - 3, EDGE_MISFIT_Z);
            }
            if (chosen >= 0 && stop) break;
        }
        chosen = (int)i;
        chosen_b2 = b2;
        if (s->deriv_rel_err <= 0 || w->d_err <= s->deriv_rel_err * fabs(w->d)) break;
    }
    if (chosen < 0) return -1;
    *out = l.w[chosen];
    out->d_err = sqrt(out->d_err * out->d_err + BIAS_SHORTFALL * BIAS_SHORTFALL * chosen_b2);
    return 0;
}

/* Int_{th0}^{pi/2} p cos tan(th/2) exp(-st r tan(th/2)) dth: measured p (trapezoid over valid
 * bins from k on), the HG model beyond the last valid bin (c(r) in docs/PHYSICS.md "Exact geometry"). */
static double slant_integral(const pc_result *o, uint32_t k, double st_r_mm, const pc_hg_fit *fit,
                             const pc_tthg_fit *fit2)
{
    double total = 0, prev_t = 0, prev_f = 0;
    int have = 0;
    for (uint32_t j = k; j < o->bins; j++) {
        if (!o->valid[j]) continue;
        double t = o->theta_deg[j] * (M_PI / 180.0), th = tan(0.5 * t);
        double f = o->p[j] * cos(t) * th * exp(-st_r_mm * th);
        if (have) total += 0.5 * (f + prev_f) * (t - prev_t);
        prev_t = t;
        prev_f = f;
        have = 1;
    }
    double t0 = have ? prev_t : o->theta_deg[k] * (M_PI / 180.0);
    /* the tail's model: the two-term fit where it is measured and needed (one HG fitted to two
     * lobes falls short of the broader lobe's tail: the two-term w came out 1.3 to 1.6 sigma
     * low over seeds with it), else the HG fit */
    int two = fit2->ok && fit2->determined && fit2->improves_on_hg;
    if (!two && !fit->ok) return total;
    const int nodes = 64;
    double span = 0.5 * M_PI - t0, step = span / nodes;
    for (int i = 0; i < nodes; i++) { /* midpoint rule: the model is smooth here */
        double t = t0 + (i + 0.5) * step, th = tan(0.5 * t), mu = cos(t);
        double model = two ? fit2->scale * (fit2->w * pc_hg(fit2->g1, mu) + (1.0 - fit2->w) * pc_hg(fit2->g2, mu))
                           : fit->scale * pc_hg(fit->g, mu);
        total += model * mu * th * exp(-st_r_mm * th) * step;
    }
    return total;
}

/* Scattering angle at screen radius r_px, as pc_invert maps bin centres. */
static double theta_deg_at(const pc_settings *s, double r_px)
{
    double x = r_px * s->pixel_mm / s->depth_mm;
    return (s->exact_geometry ? atan(x) : x) * (180.0 / M_PI);
}

static void set_validity(pc_result *o, const pc_settings *s)
{
    o->n_valid = 0;
    for (uint32_t k = 0; k < o->bins; k++) {
        uint16_t f = (uint16_t)(o->flags[k] & ~(PC_FLAG_LOW_SNR | PC_FLAG_NOT_POSITIVE));
        if (!(f & (BIN_UNUSABLE | PC_FLAG_EDGE_OF_FIT))) {
            if (!(o->p[k] > 0) || !isfinite(o->p[k])) f |= PC_FLAG_NOT_POSITIVE;
            else if (!(o->p_err[k] >= 0) || o->p[k] < s->snr_min * o->p_err[k]) f |= PC_FLAG_LOW_SNR;
        }
        o->flags[k] = f;
        o->valid[k] = f == 0;
        if (f) { o->p[k] = isfinite(o->p[k]) ? o->p[k] : 0; o->p_err[k] = isfinite(o->p_err[k]) ? o->p_err[k] : 0; }
        o->n_valid += o->valid[k];
    }
}

/* bin_profile's straight line in r^2 through a bin, read at the centre, over a profile that
 * curves: near the spot Psi falls about as r^-2.4 and the line overestimates it there, by 1.4 %
 * in the first bin outside make run's spot, which the derivative turned into +11 % in p. For a
 * local power law Psi ~ q^b, q = r^2, with the pixels uniform in q over the bin (uniform in area),
 * the line's value at q_c over q_c^b is exact; b comes from this bin and the ones after it. */
static double q_moment(double q_in, double q_out, double e)
{
    if (fabs(e) < 1e-9) return log(q_out / q_in);
    return (pow(q_out, e) - pow(q_in, e)) / e;
}

static double curvature_ratio(double q_in, double q_out, double q_c, double b)
{
    double w = q_out - q_in;
    double m1 = q_moment(q_in, q_out, b + 1.0) / w;                 /* E[q^b] */
    double m2 = q_moment(q_in, q_out, b + 2.0) / w;                 /* E[q^(b+1)] */
    double mq = 0.5 * (q_in + q_out), vq = w * w / 12.0;
    double line = m1 + (m2 - m1 * mq) / vq * (q_c - mq);
    double r = line / pow(q_c, b);
    return isfinite(r) && r > 0.5 && r < 2.0 ? r : 1.0;
}

static void correct_curvature(pc_profile *out)
{
    const uint32_t n = out->bins;
    const double dr = out->dr_px;
    for (uint32_t k = 1; k < n; k++) {
        uint32_t j = k + 2 < n ? k + 2 : (k + 1 < n ? k + 1 : k - 1);
        if ((out->flags[k] | out->flags[j]) & PC_FLAG_FEW_PIXELS) continue;
        double pk = out->psi[k], pj = out->psi[j];
        if (!(pk > 0) || !(pj > 0)) continue;
        double rk = dr * ((double)k + 0.5), rj = dr * ((double)j + 0.5);
        double b = log(pj / pk) / (2.0 * log(rj / rk));
        if (!isfinite(b)) continue;
        if (b < -6.0) b = -6.0;
        if (b > 4.0) b = 4.0;
        double r_in = dr * (double)k, r_out = dr * (double)(k + 1);
        double ratio = curvature_ratio(r_in * r_in, r_out * r_out, rk * rk, b);
        out->psi[k] /= ratio;
        out->psi_err[k] /= ratio;
    }
}

void pc_profile_from_annuli(const pc_annuli *a, double exposure_us, pc_profile *out)
{
    const uint32_t n = a->bins;
    const double dr = a->dr_px, inv_t = exposure_us > 0 ? 1.0 / exposure_us : 0.0;
    const double frames = (a->frames > 0 ? (double)a->frames : 1.0) *
                          (a->pixel_share > 0 ? a->pixel_share : 1.0); /* a colour channel's share */
    out->bins = n;
    out->dr_px = dr;
    for (uint32_t k = 0; k < n; k++) {
        uint16_t f = 0;
        double r_in = dr * (double)k, r_out = dr * (double)(k + 1), r_c = dr * ((double)k + 0.5);
        double area = M_PI * (r_out * r_out - r_in * r_in);
        double psi = 0, err = 0;
        if (a->count[k] >= 3) bin_profile(a, k, r_c, &psi, &err);
        if (a->count[k] < 3 || (double)a->count[k] < 0.5 * area * frames || !isfinite(psi) ||
            !isfinite(err)) {
            f |= PC_FLAG_FEW_PIXELS;
            if (!isfinite(psi) || !isfinite(err)) psi = err = 0;
        }
        /* a real saturated region fills bins; stuck pixels in pairs are a few per ten thousand */
        double seen = (double)a->count[k] + (double)a->saturated[k] + (double)a->outliers[k];
        if ((double)a->saturated[k] > 2.0 + 0.002 * seen) f |= PC_FLAG_SATURATED;
        out->psi[k] = psi * inv_t;
        out->psi_err[k] = err * inv_t;
        out->count[k] = a->count[k];
        out->saturated[k] = a->saturated[k];
        out->exposure_us[k] = f ? 0 : (uint32_t)(exposure_us < 4e9 ? exposure_us : 4e9);
        out->flags[k] = f;
    }
    correct_curvature(out);
}

void pc_profile_merge(pc_profile *merged, const pc_profile *p)
{
    const uint32_t n = merged->bins < p->bins ? merged->bins : p->bins;
    for (uint32_t k = 0; k < n; k++) {
        int usable = !(p->flags[k] & (PC_FLAG_FEW_PIXELS | PC_FLAG_SATURATED));
        int have = !(merged->flags[k] & (PC_FLAG_FEW_PIXELS | PC_FLAG_SATURATED));
        if (!usable) continue;
        if (have) {
            int clean_new = p->saturated[k] == 0, clean_old = merged->saturated[k] == 0;
            if (clean_old && !clean_new) continue;
            if (clean_old == clean_new && merged->exposure_us[k] >= p->exposure_us[k]) continue;
        }
        merged->psi[k] = p->psi[k];
        merged->psi_err[k] = p->psi_err[k];
        merged->count[k] = p->count[k];
        merged->saturated[k] = p->saturated[k];
        merged->exposure_us[k] = p->exposure_us[k];
        merged->flags[k] = p->flags[k];
    }
}

void pc_profile_subtract(pc_profile *p, const pc_profile *ref, double scale, double scale_err)
{
    const uint32_t n = p->bins < ref->bins ? p->bins : ref->bins;
    for (uint32_t k = 0; k < n; k++) {
        double r = ref->psi[k], re = ref->psi_err[k];
        p->psi[k] -= scale * r;
        p->psi_err[k] = sqrt(p->psi_err[k] * p->psi_err[k] + scale * scale * re * re +
                             r * r * scale_err * scale_err);
        p->flags[k] |= ref->flags[k] & PC_FLAG_FEW_PIXELS;
    }
}

/* d HG(g, mu) / dg */
static double hg_dg(double g, double mu)
{
    double q = 1.0 + g * g - 2.0 * g * mu;
    return (-2.0 * g * q - 1.5 * (1.0 - g * g) * (2.0 * g - 2.0 * mu)) / (q * q * sqrt(q));
}

/* The HG fit's errors from the bins' real covariance. The fit weighs bins as independent, but
 * neighbours share Phi through their windows; so the sandwich: with J the model's derivatives
 * (g, scale), W the weights and M = J'WJ, cov = M^-1 (J'W C W J) M^-1, where C is the bins'
 * covariance. J'W C W J is taken back onto the independent Phi_j: each bin's sensitivity t_j =
 * sum_k (W J)_k dp_k/dPhi_j, then sum_j t_j t_j' Phi_err_j^2. The slant term's dependence on p
 * is left out (a smooth integral over many bins). Raw units, before the normalisation. */
static void fit_covariance(pc_result *o, const double *phi_err, const double *fac,
                           const pc_whitener *wh, pc_workspace *ws)
{
    pc_hg_fit *f = &o->fit;
    if (!f->ok) return;
    const uint32_t n = o->bins;
    double m_gg = 0, m_ga = 0, m_aa = 0;
    /* the generalised fit's weights: C^-1 J by two triangular solves, over the valid bins */
    if (wh) {
        for (uint32_t i = 0; i < wh->m; i++) {
            double mu = cos(o->theta_deg[wh->index[i]] * (M_PI / 180.0));
            wh->pt[i] = f->scale * hg_dg(f->g, mu);
            wh->ht[i] = pc_hg(f->g, mu);
        }
        pc_whiten(wh, wh->pt);
        pc_whiten_back(wh, wh->pt);
        pc_whiten(wh, wh->ht);
        pc_whiten_back(wh, wh->ht);
    }
    for (uint32_t j = 0; j < n; j++) ws->pull_g[j] = ws->pull_scale[j] = 0;
    for (uint32_t k = 0, i = 0; k < n; k++) {
        if (!o->valid[k]) continue;
        double mu = cos(o->theta_deg[k] * (M_PI / 180.0));
        double jg = f->scale * hg_dg(f->g, mu), ja = pc_hg(f->g, mu);
        double w = pc_fit_weight(o->p[k], o->p_err[k]);
        double wjg = w * jg, wja = w * ja;
        if (wh) {
            wjg = wh->pt[i];
            wja = wh->ht[i];
            i++;
        }
        m_gg += wjg * jg;
        m_ga += wjg * ja;
        m_aa += wja * ja;
        const double *pl = ws->win_poly[k], a = ws->win_a[k], cc = ws->win_c[k], rk = o->r_px[k];
        for (uint32_t j = ws->win_lo[k]; j <= ws->win_hi[k]; j++) {
            double u = o->r_px[j] - rk, mj = window_m(o->r_px[j], rk, a, cc);
            double e = phi_err[j] * mj;
            double dp = -fac[k] * mj * (pl[0] + pl[1] * u + pl[2] * u * u) / (e * e);
            ws->pull_g[j] += wjg * dp;
            ws->pull_scale[j] += wja * dp;
        }
    }
    double s_gg = 0, s_ga = 0, s_aa = 0;
    for (uint32_t j = 0; j < n; j++) {
        double v = phi_err[j] * phi_err[j];
        s_gg += ws->pull_g[j] * ws->pull_g[j] * v;
        s_ga += ws->pull_g[j] * ws->pull_scale[j] * v;
        s_aa += ws->pull_scale[j] * ws->pull_scale[j] * v;
    }
    double det = m_gg * m_aa - m_ga * m_ga;
    if (!(det > 0) || !isfinite(det)) return;
    /* M^-1 = [m_aa -m_ga; -m_ga m_gg] / det */
    double i_gg = m_aa / det, i_ga = -m_ga / det, i_aa = m_gg / det;
    double c_gg = i_gg * (i_gg * s_gg + i_ga * s_ga) + i_ga * (i_gg * s_ga + i_ga * s_aa);
    double c_aa = i_ga * (i_ga * s_gg + i_aa * s_ga) + i_aa * (i_ga * s_ga + i_aa * s_aa);
    double inflate = f->chi2_red > 1.0 ? f->chi2_red : 1.0;
    if (c_gg > 0 && isfinite(c_gg)) f->g_err = sqrt(c_gg * inflate);
    if (c_aa > 0 && isfinite(c_aa)) f->scale_err = sqrt(c_aa * inflate);
}

/* The windows as pc_correlation reads them; a bin without one gets lo > hi. */
static void keep_windows(pc_result *o, const double *phi_err, const pc_workspace *ws)
{
    for (uint32_t k = 0; k < o->bins; k++) {
        o->phi_err[k] = phi_err[k];
        if (o->flags[k] & (BIN_UNUSABLE | PC_FLAG_EDGE_OF_FIT)) {
            o->window_lo[k] = 1;
            o->window_hi[k] = 0;
            continue;
        }
        o->window_lo[k] = ws->win_lo[k];
        o->window_hi[k] = ws->win_hi[k];
        o->window_a[k] = ws->win_a[k];
        o->window_c[k] = ws->win_c[k];
        memcpy(o->window_poly[k], ws->win_poly[k], sizeof o->window_poly[k]);
    }
}

/* p_k = -fac_k sum_j P_k(r_j - r_k) Phi_j / (Phi_err_j^2 m_kj), m_kj = (r_j / r_k)^-a_k (the
 * map of window_derivative, m_kj = window_m), so with Phi_j independent, cov(p_k, p_l) is proportional to
 * sum_j P_k P_l / (Phi_err_j^2 m_kj m_lj); fac and the normalisation cancel in the correlation. */
static double window_coefficient(const pc_result *o, uint32_t k, uint32_t j)
{
    const double *pl = o->window_poly[k], u = o->r_px[j] - o->r_px[k];
    double m = window_m(o->r_px[j], o->r_px[k], o->window_a[k], o->window_c[k]);
    return (pl[0] + pl[1] * u + pl[2] * u * u) / (o->phi_err[j] * m);
}

static double window_variance(const pc_result *o, uint32_t k)
{
    double v = 0;
    for (uint32_t j = o->window_lo[k]; j <= o->window_hi[k]; j++) {
        double c = window_coefficient(o, k, j);
        v += c * c;
    }
    return v;
}

double pc_correlation(const pc_result *o, uint32_t k, uint32_t l)
{
    if (k >= o->bins || l >= o->bins || o->window_lo[k] > o->window_hi[k] ||
        o->window_lo[l] > o->window_hi[l])
        return NAN;
    if (k == l) return 1.0;
    uint32_t lo = o->window_lo[k] > o->window_lo[l] ? o->window_lo[k] : o->window_lo[l];
    uint32_t hi = o->window_hi[k] < o->window_hi[l] ? o->window_hi[k] : o->window_hi[l];
    if (lo > hi) return 0.0;
    double c = 0;
    for (uint32_t j = lo; j <= hi; j++) c += window_coefficient(o, k, j) * window_coefficient(o, l, j);
    double vv = window_variance(o, k) * window_variance(o, l);
    return vv > 0 && isfinite(vv) ? c / sqrt(vv) : NAN;
}

uint32_t pc_correlation_reach(const pc_result *o, uint32_t k)
{
    uint32_t last = k;
    if (k >= o->bins || o->window_lo[k] > o->window_hi[k]) return k;
    for (uint32_t l = k + 1; l < o->bins && l <= (uint32_t)o->window_hi[k] + 2u * PC_MAX_DERIV_HALF_WIDTH + 1u; l++)
        if (o->window_lo[l] <= o->window_hi[l] && o->window_lo[l] <= o->window_hi[k]) last = l;
    return last;
}

/* The generalised HG fit's weight matrix as a banded Cholesky factor: the valid bins' covariance
 * p_err_k p_err_l rho_kl (rho from the windows, pc_correlation) with the correlations shrunk by
 * PC_GLS_RIDGE (the matrix itself is numerically singular: wide windows overlapping by all but
 * a bin). -1 when a valid bin has no window, a correlation reaches beyond PC_GLS_BAND valid
 * bins, or the matrix is not positive. Needs keep_windows first. */
static int build_whitener(const pc_result *o, pc_workspace *ws, pc_whitener *wh)
{
    uint32_t m = 0;
    for (uint32_t k = 0; k < o->bins; k++) {
        if (!o->valid[k]) continue;
        if (o->window_lo[k] > o->window_hi[k] || !(o->p_err[k] > 0)) return -1;
        ws->gls_index[m] = (uint16_t)k;
        ws->gls_var[m] = window_variance(o, k);
        m++;
    }
    if (m < 3) return -1;
    const uint32_t band = PC_GLS_BAND;
    double *L = ws->gls_chol;
    for (uint32_t i = 0; i < m; i++) {
        const uint32_t ki = ws->gls_index[i];
        uint32_t j0 = i + 1 > band ? i + 1 - band : 0;
        /* a window further back than the band that still overlaps bin ki's: the band is short */
        if (j0 > 0 && o->window_hi[ws->gls_index[j0 - 1]] >= o->window_lo[ki]) return -1;
        for (uint32_t j = j0; j <= i; j++) {
            const uint32_t kj = ws->gls_index[j];
            double c;
            if (j == i) c = 1.0;
            else if (o->window_hi[kj] < o->window_lo[ki]) c = 0.0;
            else {
                uint32_t lo = o->window_lo[ki] > o->window_lo[kj] ? o->window_lo[ki] : o->window_lo[kj];
                uint32_t hi = o->window_hi[ki] < o->window_hi[kj] ? o->window_hi[ki] : o->window_hi[kj];
                c = 0;
                for (uint32_t q = lo; q <= hi; q++)
                    c += window_coefficient(o, ki, q) * window_coefficient(o, kj, q);
                c *= (1.0 - PC_GLS_RIDGE) / sqrt(ws->gls_var[i] * ws->gls_var[j]);
            }
            c *= o->p_err[ki] * o->p_err[kj];
            /* L[i][j] = (C_ij - sum_q L[i][q] L[j][q]) / L[j][j], q from the band's start to j - 1 */
            uint32_t q0 = j0 > (j + 1 > band ? j + 1 - band : 0) ? j0 : (j + 1 > band ? j + 1 - band : 0);
            for (uint32_t q = q0; q < j; q++) c -= L[(size_t)i * band + (i - q)] * L[(size_t)j * band + (j - q)];
            if (j == i) {
                if (!(c > 1e-12 * o->p_err[ki] * o->p_err[ki]) || !isfinite(c)) return -1;
                L[(size_t)i * band] = sqrt(c);
            } else {
                L[(size_t)i * band + (i - j)] = c / L[(size_t)j * band];
            }
        }
        for (uint32_t b = i - j0 + 1; b < band; b++) L[(size_t)i * band + b] = 0.0;
    }
    wh->chol = L;
    wh->index = ws->gls_index;
    wh->m = m;
    wh->band = band;
    wh->pt = ws->gls_pt;
    wh->ht = ws->gls_ht;
    return 0;
}

/* Inverse of a symmetric positive 4 x 4 matrix by Gauss-Jordan; -1 if singular. */
static int invert4(double a_in[4][4], double inv[4][4])
{
    double a[4][8];
    for (int i = 0; i < 4; i++)
        for (int k = 0; k < 8; k++) a[i][k] = k < 4 ? a_in[i][k] : (k - 4 == i);
    for (int c = 0; c < 4; c++) {
        int piv = c;
        for (int i = c + 1; i < 4; i++)
            if (fabs(a[i][c]) > fabs(a[piv][c])) piv = i;
        if (!(fabs(a[piv][c]) > 1e-300)) return -1;
        for (int k = 0; k < 8; k++) {
            double t = a[c][k];
            a[c][k] = a[piv][k];
            a[piv][k] = t;
        }
        double d = a[c][c];
        for (int k = 0; k < 8; k++) a[c][k] /= d;
        for (int i = 0; i < 4; i++) {
            if (i == c) continue;
            double f = a[i][c];
            for (int k = 0; k < 8; k++) a[i][k] -= f * a[c][k];
        }
    }
    for (int i = 0; i < 4; i++)
        for (int k = 0; k < 4; k++) inv[i][k] = a[i][k + 4];
    return 0;
}

/* The two-term fit's errors by the same sandwich as fit_covariance, over (scale, w, g1, g2), on
 * the normalised p (inv_scale: the HG normalisation, a constant here; the fit's own scale takes
 * up its error). Needs keep_windows first. */
static void tthg_covariance(pc_result *o, const double *fac, double inv_scale, pc_workspace *ws)
{
    pc_tthg_fit *f = &o->fit2;
    if (!f->ok) return;
    const uint32_t n = o->bins;
    double m[4][4] = {{0}}, s[4][4] = {{0}}, mi[4][4];
    for (int q = 0; q < 4; q++)
        for (uint32_t j = 0; j < n; j++) ws->pull_tthg[q][j] = 0;
    for (uint32_t k = 0; k < n; k++) {
        if (!o->valid[k] || o->window_lo[k] > o->window_hi[k]) continue;
        double mu = cos(o->theta_deg[k] * (M_PI / 180.0));
        double h1 = pc_hg(f->g1, mu), h2 = pc_hg(f->g2, mu);
        double jac[4] = {f->w * h1 + (1 - f->w) * h2, f->scale * (h1 - h2),
                         f->scale * f->w * hg_dg(f->g1, mu), f->scale * (1 - f->w) * hg_dg(f->g2, mu)};
        double w = pc_fit_weight(o->p[k], o->p_err[k]);
        for (int a = 0; a < 4; a++)
            for (int b = 0; b < 4; b++) m[a][b] += w * jac[a] * jac[b];
        for (uint32_t j = o->window_lo[k]; j <= o->window_hi[k]; j++) {
            double dp = -fac[k] * inv_scale * window_coefficient(o, k, j) / o->phi_err[j];
            for (int a = 0; a < 4; a++) ws->pull_tthg[a][j] += w * jac[a] * dp;
        }
    }
    for (uint32_t j = 0; j < n; j++) {
        double v = o->phi_err[j] * o->phi_err[j];
        for (int a = 0; a < 4; a++)
            for (int b = 0; b < 4; b++) s[a][b] += ws->pull_tthg[a][j] * ws->pull_tthg[b][j] * v;
    }
    if (invert4(m, mi) != 0) return;
    double inflate = f->chi2_red > 1.0 ? f->chi2_red : 1.0, var[4];
    for (int a = 0; a < 4; a++) {
        double c = 0;
        for (int i = 0; i < 4; i++)
            for (int l = 0; l < 4; l++) c += mi[a][i] * s[i][l] * mi[l][a];
        var[a] = c * inflate;
    }
    if (!(var[1] > 0 && var[2] > 0 && var[3] > 0) || !isfinite(var[1] + var[2] + var[3])) return;
    f->w_err = sqrt(var[1]);
    f->g1_err = sqrt(var[2]);
    f->g2_err = sqrt(var[3]);
    f->determined = f->determined && f->w_err <= 1.0 && f->g1_err < 1.0 && f->g2_err < 1.0;
}

pc_status pc_invert(const pc_profile *pr, const pc_settings *s, const pc_center *c,
                    double r_full_circle_px, pc_workspace *ws, pc_result *o)
{
    const uint32_t n = pr->bins;
    const double dr = pr->dr_px;
    double *phi = ws->scratch_a, *phi_err = ws->scratch_b, *fac = ws->scratch_c;
    if (n < 1 || n > PC_MAX_BINS || !(dr > 0)) return PC_ERR_ARGUMENT;
    o->bins = n;
    o->dr_px = dr;
    o->r_max_px = dr * (double)n;
    const double spot_edge = c->found ? c->spot_radius_px + s->spot_margin_px : 0.0;
    const int slant = s->exact_geometry && s->st_per_mm > 0;
    const double st_z = slant ? s->st_per_mm * s->depth_mm : 0.0;

    for (uint32_t k = 0; k < n; k++) {
        uint16_t f = pr->flags[k];
        double r_in = dr * (double)k, r_out = dr * (double)(k + 1), r_c = dr * ((double)k + 0.5);
        o->r_px[k] = r_c;
        double t = atan(r_c * s->pixel_mm / s->depth_mm);
        o->theta_deg[k] = (s->exact_geometry ? t : r_c * s->pixel_mm / s->depth_mm) * (180.0 / M_PI);
        double ct = cos(t);
        fac[k] = s->exact_geometry ? exp(st_z * (1.0 / ct - 1.0)) / (ct * ct * ct) : 1.0;
        if (r_in < spot_edge) f |= PC_FLAG_IN_SPOT;
        if (r_out > r_full_circle_px + 1e-9) f |= PC_FLAG_BEYOND_FRAME;
        o->psi_dn[k] = pr->psi[k];
        o->psi_err_dn[k] = pr->psi_err[k];
        phi[k] = 2.0 * M_PI * r_c * pr->psi[k];
        phi_err[k] = 2.0 * M_PI * r_c * pr->psi_err[k];
        if (!(phi_err[k] > 0)) phi_err[k] = 1e-300;
        o->flags[k] = f;
    }

    /* derivative: the window widens while its estimated bias stays below its noise and the
     * relative error is above the target (docs/PHYSICS.md "Profile and derivative");
     * deriv_bias_sigma 0 leaves the noise target alone */
    for (uint32_t k = 0; k < n; k++) {
        double h_lim = s->deriv_max_rel_width * ((double)k + 0.5);
        uint32_t h_max = h_lim < (double)PC_MAX_DERIV_HALF_WIDTH ? (uint32_t)h_lim : PC_MAX_DERIV_HALF_WIDTH;
        if (h_max < s->deriv_half_width) h_max = s->deriv_half_width;
        o->dphi[k] = 0;
        o->dphi_err[k] = 0;
        o->resolution_deg[k] = 0;
        if (o->flags[k] & BIN_UNUSABLE) continue;
        derivative_window w;
        if (choose_window(o, phi, phi_err, n, k, h_max, s, &w) != 0) {
            o->flags[k] |= PC_FLAG_EDGE_OF_FIT;
            continue;
        }
        ws->win_lo[k] = (uint16_t)w.lo;
        ws->win_hi[k] = (uint16_t)w.hi;
        ws->win_a[k] = w.map.a;
        ws->win_c[k] = w.map.c;
        memcpy(ws->win_poly[k], w.map.poly, sizeof w.map.poly);
        o->dphi[k] = w.d;
        o->dphi_err[k] = w.d_err;
        /* a quadratic that misses its window's data beyond the noise: the misfit goes into the
         * error (times sqrt(chi2 / dof)); where that alone leaves p below snr_min errors, the bin
         * is unresolved (structure finer than the window), not merely faint */
        uint32_t dof = w.hi - w.lo + 1 - 3;
        if (s->deriv_bias_sigma > 0 && w.map.chi2 > chi2_limit(dof)) {
            o->dphi_err[k] *= sqrt(w.map.chi2 / (double)dof);
            if (fabs(w.d) < s->snr_min * o->dphi_err[k]) o->flags[k] |= PC_FLAG_UNRESOLVED;
        }
        o->resolution_deg[k] = theta_deg_at(s, dr * (double)(w.hi + 1)) - theta_deg_at(s, dr * (double)w.lo);
    }

    /* inversion: p ~ -dPhi/dr exp(st Z (1/cos - 1)) / cos^3 (raw scale) */
    for (uint32_t k = 0; k < n; k++) {
        o->p[k] = o->dphi[k] * fac[k];
        o->p_err[k] = o->dphi_err[k] * fac[k];
    }
    set_validity(o, s);
    pc_fit_hg(o->theta_deg, o->p, o->p_err, o->valid, n, &o->fit);
    memset(&o->fit2, 0, sizeof o->fit2);
    if (slant && s->slant_iterations > 0) pc_fit_tthg(o->theta_deg, o->p, o->p_err, o->valid, n, &o->fit2);

    /* slant correction: p_k = fac_k (M_k - st Z I_k[p]), iterated from the current p */
    for (int it = 0; slant && it < s->slant_iterations; it++) {
        for (uint32_t k = 0; k < n; k++) {
            if (o->flags[k] & (BIN_UNUSABLE | PC_FLAG_EDGE_OF_FIT)) continue;
            double r_mm = o->r_px[k] * s->pixel_mm;
            double ik = slant_integral(o, k, s->st_per_mm * r_mm, &o->fit, &o->fit2);
            phi[k] = fac[k] * (o->dphi[k] - st_z * ik); /* phi reused as the new p */
        }
        for (uint32_t k = 0; k < n; k++)
            if (!(o->flags[k] & (BIN_UNUSABLE | PC_FLAG_EDGE_OF_FIT))) o->p[k] = phi[k];
        set_validity(o, s);
        pc_fit_hg(o->theta_deg, o->p, o->p_err, o->valid, n, &o->fit);
        pc_fit_tthg(o->theta_deg, o->p, o->p_err, o->valid, n, &o->fit2);
    }

    /* g by generalised least squares where asked and possible, else weighted; either way g_err
     * from the bins' real covariance (the sandwich: the GLS weights are a shrunk covariance) */
    int generalised = 0;
    if (s->fit_gls && o->fit.ok) {
        pc_whitener wh;
        keep_windows(o, phi_err, ws);
        if (build_whitener(o, ws, &wh) == 0) {
            pc_hg_fit gls;
            pc_fit_hg_whitened(o->theta_deg, o->p, o->p_err, o->valid, n, &wh, &gls);
            if (gls.ok) {
                o->fit = gls;
                fit_covariance(o, phi_err, fac, &wh, ws);
                generalised = 1;
            }
        }
    }
    if (!generalised) fit_covariance(o, phi_err, fac, NULL, ws);
    /* normalisation: the fitted HG integrates to 4 pi, so p is in the same convention */
    if (o->fit.ok) {
        double inv = 1.0 / o->fit.scale;
        for (uint32_t k = 0; k < n; k++) {
            o->p[k] *= inv;
            o->p_err[k] *= inv;
        }
    }
    set_validity(o, s);
    pc_fit_tthg(o->theta_deg, o->p, o->p_err, o->valid, n, &o->fit2);
    keep_windows(o, phi_err, ws);
    tthg_covariance(o, fac, o->fit.ok ? 1.0 / o->fit.scale : 1.0, ws);
    /* each valid bin stands for 1 / (its window's width in bins) of an independent one */
    o->independent_bins = 0;
    for (uint32_t k = 0; k < n; k++)
        if (o->valid[k] && o->resolution_deg[k] > 0) {
            double t_in = theta_deg_at(s, dr * (double)k), t_out = theta_deg_at(s, dr * (double)(k + 1));
            o->independent_bins += (t_out - t_in) / o->resolution_deg[k];
        }
    return PC_OK;
}
