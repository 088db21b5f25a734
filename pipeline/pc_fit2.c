/* Two-term Henyey-Greenstein fit by Levenberg-Marquardt on (scale, w, g1, g2), started from
 * several points; uncertainties from the inverse normal matrix, inflated by sqrt(chi2_red). */
#include <math.h>
#include <string.h>
#include "pc_internal.h"

enum { NP = 4 }; /* scale, w, g1, g2 */

static void hg_and_dg(double g, double c, double *h, double *dh)
{
    double d = 1.0 + g * g - 2.0 * g * c;
    if (d < 1e-300) d = 1e-300;
    double d15 = d * sqrt(d);
    *h = (1.0 - g * g) / d15;
    *dh = -2.0 * g / d15 - 1.5 * (1.0 - g * g) * (2.0 * g - 2.0 * c) / (d15 * d);
}

static double wgt(double p, double e)
{
    double fl = 1e-6 * fabs(p) + 1e-300;
    if (!(e > fl)) e = fl;
    return 1.0 / (e * e);
}

typedef struct {
    const double *th, *p, *e;
    const uint8_t *v;
    uint32_t n;
} data2;

/* chi^2, and the normal matrix JtWJ and JtWr at q */
static double normal_eq(const data2 *d, const double *q, double a[NP][NP], double *b)
{
    double chi2 = 0;
    if (a) memset(a, 0, sizeof(double) * NP * NP);
    if (b) memset(b, 0, sizeof(double) * NP);
    for (uint32_t i = 0; i < d->n; i++) {
        if (!d->v[i]) continue;
        double c = cos(d->th[i] * (M_PI / 180.0)), h1, d1, h2, d2;
        hg_and_dg(q[2], c, &h1, &d1);
        hg_and_dg(q[3], c, &h2, &d2);
        double mix = q[1] * h1 + (1 - q[1]) * h2;
        double r = d->p[i] - q[0] * mix, w = wgt(d->p[i], d->e[i]);
        chi2 += w * r * r;
        if (!a) continue;
        double j[NP] = {mix, q[0] * (h1 - h2), q[0] * q[1] * d1, q[0] * (1 - q[1]) * d2};
        for (int m = 0; m < NP; m++) {
            b[m] += w * j[m] * r;
            for (int k = 0; k < NP; k++) a[m][k] += w * j[m] * j[k];
        }
    }
    return chi2;
}

/* Solves a x = b (NP x NP) by Gaussian elimination with pivoting; inverse into inv if asked. */
static int solve(double a_in[NP][NP], const double *b_in, double *x, double inv[NP][NP])
{
    double a[NP][2 * NP];
    for (int i = 0; i < NP; i++)
        for (int k = 0; k < 2 * NP; k++) a[i][k] = k < NP ? a_in[i][k] : (k - NP == i);
    double bb[NP];
    memcpy(bb, b_in, sizeof bb);
    for (int col = 0; col < NP; col++) {
        int piv = col;
        for (int r = col + 1; r < NP; r++) if (fabs(a[r][col]) > fabs(a[piv][col])) piv = r;
        if (!(fabs(a[piv][col]) > 1e-300)) return -1;
        if (piv != col) {
            for (int k = 0; k < 2 * NP; k++) { double t = a[col][k]; a[col][k] = a[piv][k]; a[piv][k] = t; }
            double t = bb[col]; bb[col] = bb[piv]; bb[piv] = t;
        }
        for (int r = 0; r < NP; r++) {
            if (r == col) continue;
            double f = a[r][col] / a[col][col];
            for (int k = 0; k < 2 * NP; k++) a[r][k] -= f * a[col][k];
            bb[r] -= f * bb[col];
        }
    }
    for (int i = 0; i < NP; i++) {
        x[i] = bb[i] / a[i][i];
        if (inv) for (int k = 0; k < NP; k++) inv[i][k] = a[i][k + NP] / a[i][i];
    }
    return 0;
}

static void clamp(double *q)
{
    if (q[1] < 0) q[1] = 0;
    if (q[1] > 1) q[1] = 1;
    if (q[2] > 0.9995) q[2] = 0.9995;
    if (q[2] < -0.95) q[2] = -0.95;
    if (q[3] > 0.9995) q[3] = 0.9995;
    if (q[3] < -0.95) q[3] = -0.95;
}

static double lm(const data2 *d, double *q)
{
    double lambda = 1e-3, a[NP][NP], b[NP];
    double chi2 = normal_eq(d, q, a, b);
    for (int it = 0; it < 200; it++) {
        double aa[NP][NP], step[NP], trial[NP];
        memcpy(aa, a, sizeof aa);
        for (int m = 0; m < NP; m++) aa[m][m] *= 1.0 + lambda;
        if (solve(aa, b, step, NULL) != 0) break;
        for (int m = 0; m < NP; m++) trial[m] = q[m] + step[m];
        clamp(trial);
        double c2 = normal_eq(d, trial, NULL, NULL);
        if (isfinite(c2) && c2 < chi2) {
            double gain = chi2 - c2;
            memcpy(q, trial, sizeof trial);
            chi2 = normal_eq(d, q, a, b);
            lambda *= 0.3;
            if (gain < 1e-10 * chi2 + 1e-300) break;
        } else {
            lambda *= 10;
            if (lambda > 1e12) break;
        }
    }
    return chi2;
}

void pc_fit_tthg(const double *theta_deg, const double *p, const double *p_err,
                 const uint8_t *valid, uint32_t n, pc_tthg_fit *out)
{
    memset(out, 0, sizeof *out);
    out->chi2_red = INFINITY;
    out->g1_err = out->g2_err = out->w_err = INFINITY;
    data2 d = {theta_deg, p, p_err, valid, n};
    uint32_t used = 0;
    for (uint32_t i = 0; i < n; i++)
        if (valid[i]) {
            if (!isfinite(p[i]) || !isfinite(theta_deg[i])) return;
            used++;
        }
    out->n_bins = used;
    if (used < 6) return;
    pc_hg_fit hg;
    pc_fit_hg(theta_deg, p, p_err, valid, n, &hg);
    if (!hg.ok) return;
    const double starts[][3] = {{0.9, 0.0, -0.3}, {0.97, 0.0, 0.3}, {0.7, 0.0, -0.5},
                                {0.5, 0.0, 0.0}, {0.99, 0.0, 0.6}};
    double best[NP] = {0}, best_chi2 = INFINITY;
    for (unsigned s = 0; s < sizeof starts / sizeof starts[0]; s++) {
        double q[NP] = {hg.scale, starts[s][0], hg.g + (s == 0 ? 0.0 : 0.02), starts[s][2]};
        if (s == 0) q[1] = 0.9;
        if (q[2] > 0.999) q[2] = 0.999;
        clamp(q);
        double c2 = lm(&d, q);
        if (c2 < best_chi2) { best_chi2 = c2; memcpy(best, q, sizeof q); }
    }
    if (!isfinite(best_chi2)) return;
    /* the forward lobe is g1 by convention */
    if (best[3] > best[2]) {
        double t = best[2]; best[2] = best[3]; best[3] = t;
        best[1] = 1 - best[1];
    }
    double a[NP][NP], b[NP], inv[NP][NP], x[NP];
    normal_eq(&d, best, a, b);
    double dof = used > NP ? (double)(used - NP) : 1.0;
    out->chi2_red = best_chi2 / dof;
    double inflate = out->chi2_red > 1 ? out->chi2_red : 1.0;
    if (solve(a, b, x, inv) == 0) {
        out->w_err = sqrt(fabs(inv[1][1]) * inflate);
        out->g1_err = sqrt(fabs(inv[2][2]) * inflate);
        out->g2_err = sqrt(fabs(inv[3][3]) * inflate);
    }
    out->scale = best[0];
    out->w = best[1];
    out->g1 = best[2];
    out->g2 = best[3];
    out->ok = best[0] > 0 && isfinite(out->chi2_red);
    double hg_chi2 = hg.chi2_red * (used > 2 ? (double)(used - 2) : 1.0);
    out->improves_on_hg = out->ok && hg_chi2 - best_chi2 > 11.8;
    /* a parameter at its bound, or a weight its error does not bound, is not measured */
    const double lo = -0.95 + 1e-6, hi = 0.9995 - 1e-6;
    out->determined = out->ok && out->g1 < hi && out->g1 > lo && out->g2 < hi && out->g2 > lo &&
                      out->w > 1e-6 && out->w < 1 - 1e-6 && out->w_err <= 1.0 &&
                      out->g1_err < 1.0 && out->g2_err < 1.0;
}
