/* Henyey-Greenstein fit: least squares of p = A * HG(g) over the valid bins, with the scale A
 * solved in closed form for each g and g found by a grid then golden-section search. Weighted
 * (bins taken as independent) or generalised (residuals whitened by the bins' covariance). */
#include <math.h>
#include <string.h>
#include "pc_internal.h"

typedef struct {
    const double *theta_deg, *p, *p_err;
    const uint8_t *valid;
    uint32_t n;
    const pc_whitener *wh; /* NULL: weighted least squares */
} fit_data;

void pc_whiten(const pc_whitener *wh, double *v)
{
    for (uint32_t i = 0; i < wh->m; i++) {
        const double *row = wh->chol + (size_t)i * wh->band;
        double t = v[i];
        uint32_t reach = i + 1 < wh->band ? i + 1 : wh->band;
        for (uint32_t b = 1; b < reach; b++) t -= row[b] * v[i - b];
        v[i] = t / row[0];
    }
}

void pc_whiten_back(const pc_whitener *wh, double *v)
{
    for (uint32_t i = wh->m; i-- > 0;) {
        double t = v[i];
        for (uint32_t b = 1; b < wh->band && i + b < wh->m; b++) t -= wh->chol[(size_t)(i + b) * wh->band + b] * v[i + b];
        v[i] = t / wh->chol[(size_t)i * wh->band];
    }
}

/* generalised chi^2 at g: |L^-1 (p - a h)|^2 with the best a */
static double chi2_whitened(const fit_data *d, double g, double *scale, double *shh_out)
{
    const pc_whitener *wh = d->wh;
    for (uint32_t i = 0; i < wh->m; i++)
        wh->ht[i] = pc_hg(g, cos(d->theta_deg[wh->index[i]] * (M_PI / 180.0)));
    pc_whiten(wh, wh->ht);
    double sph = 0, shh = 0;
    for (uint32_t i = 0; i < wh->m; i++) {
        sph += wh->ht[i] * wh->pt[i];
        shh += wh->ht[i] * wh->ht[i];
    }
    double a = shh > 0 ? sph / shh : 0.0, chi2 = 0;
    for (uint32_t i = 0; i < wh->m; i++) {
        double r = wh->pt[i] - a * wh->ht[i];
        chi2 += r * r;
    }
    if (scale) *scale = a;
    if (shh_out) *shh_out = shh;
    return chi2;
}

double pc_fit_weight(double p, double e)
{
    double floor_e = 1e-6 * fabs(p) + 1e-300;
    if (!(e > floor_e)) e = floor_e;
    return 1.0 / (e * e);
}

/* chi^2 at g with the best scale; writes the scale. */
static double chi2_at(const fit_data *d, double g, double *scale)
{
    if (d->wh) return chi2_whitened(d, g, scale, NULL);
    double sph = 0, shh = 0;
    for (uint32_t i = 0; i < d->n; i++) {
        if (!d->valid[i]) continue;
        double h = pc_hg(g, cos(d->theta_deg[i] * (M_PI / 180.0)));
        double w = pc_fit_weight(d->p[i], d->p_err[i]);
        sph += w * d->p[i] * h;
        shh += w * h * h;
    }
    double a = shh > 0 ? sph / shh : 0.0;
    double chi2 = 0;
    for (uint32_t i = 0; i < d->n; i++) {
        if (!d->valid[i]) continue;
        double h = pc_hg(g, cos(d->theta_deg[i] * (M_PI / 180.0)));
        double r = d->p[i] - a * h;
        chi2 += pc_fit_weight(d->p[i], d->p_err[i]) * r * r;
    }
    if (scale) *scale = a;
    return chi2;
}

#define G_LO (-0.95)
#define G_HI 0.9995

static void fit_hg(const fit_data *dp, pc_hg_fit *out)
{
    const fit_data d = *dp;
    const double *theta_deg = d.theta_deg, *p = d.p, *p_err = d.p_err;
    const uint8_t *valid = d.valid;
    const uint32_t n = d.n;
    memset(out, 0, sizeof *out);
    out->g = 0.0;
    out->g_err = INFINITY;
    out->scale = 0.0;
    out->chi2_red = INFINITY;
    uint32_t used = 0;
    for (uint32_t i = 0; i < n; i++)
        if (valid[i]) {
            if (!isfinite(p[i]) || !isfinite(theta_deg[i])) return; /* caller's bug guard */
            used++;
        }
    out->n_bins = used;
    if (used < 3) return;

    /* grid: uniform in g up to 0.9, then uniform in log(1 - g) up to G_HI */
    double grid[128];
    int ng = 0;
    for (int i = 0; i <= 37; i++) grid[ng++] = G_LO + 0.05 * i;
    for (int i = 1; ng < 128; i++) {
        double g = 1.0 - pow(10.0, -(1.0 + 0.05 * i));
        if (g > G_HI) break;
        grid[ng++] = g;
    }
    int ib = 0;
    double best = INFINITY;
    for (int i = 0; i < ng; i++) {
        double c = chi2_at(&d, grid[i], NULL);
        if (c < best) { best = c; ib = i; }
    }
    if (!isfinite(best)) return;
    double best_g = grid[ib];
    double g_prev = grid[ib > 0 ? ib - 1 : 0], g_next = ib + 1 < ng ? grid[ib + 1] : G_HI;
    /* golden-section search in [g_prev, g_next] */
    const double phi = 0.6180339887498949;
    double a = g_prev, b = g_next;
    double x1 = b - phi * (b - a), x2 = a + phi * (b - a);
    double f1 = chi2_at(&d, x1, NULL), f2 = chi2_at(&d, x2, NULL);
    for (int it = 0; it < 80 && b - a > 1e-9; it++) {
        if (f1 < f2) { b = x2; x2 = x1; f2 = f1; x1 = b - phi * (b - a); f1 = chi2_at(&d, x1, NULL); }
        else { a = x1; x1 = x2; f1 = f2; x2 = a + phi * (b - a); f2 = chi2_at(&d, x2, NULL); }
    }
    double g = 0.5 * (a + b), scale;
    double c0 = chi2_at(&d, g, &scale);
    if (best < c0) { g = best_g; c0 = chi2_at(&d, g, &scale); }
    /* curvature of chi^2: sigma_g = sqrt(2 / chi2''), inflated by sqrt(chi2_red) when > 1 */
    double hstep = 1e-3 * (1.0 - fabs(g)) + 1e-7;
    double gp = fmin(g + hstep, 0.99999), gm = fmax(g - hstep, -0.99999);
    double cp = chi2_at(&d, gp, NULL), cm = chi2_at(&d, gm, NULL);
    double h1 = gp - g, h2 = g - gm;
    double curv = 2.0 * (h2 * cp + h1 * cm - (h1 + h2) * c0) / (h1 * h2 * (h1 + h2));
    double dof = used > 2 ? (double)(used - 2) : 1.0;
    out->chi2_red = c0 / dof;
    double ge = curv > 0 ? sqrt(2.0 / curv) : INFINITY;
    if (out->chi2_red > 1.0) ge *= sqrt(out->chi2_red);
    out->g = g;
    out->g_err = ge;
    out->scale = scale;
    out->generalised = d.wh != NULL;
    if (d.wh) {
        double shh;
        chi2_whitened(&d, g, NULL, &shh);
        out->scale_err = shh > 0 ? sqrt((out->chi2_red > 1 ? out->chi2_red : 1.0) / shh) : INFINITY;
    } else {
        double shh = 0;
        for (uint32_t i = 0; i < n; i++) {
            if (!valid[i]) continue;
            double h = pc_hg(g, cos(theta_deg[i] * (M_PI / 180.0)));
            shh += pc_fit_weight(p[i], p_err[i]) * h * h;
        }
        out->scale_err = shh > 0 ? sqrt((out->chi2_red > 1 ? out->chi2_red : 1.0) / shh) : INFINITY;
    }
    out->ok = isfinite(g) && scale > 0 && isfinite(scale) && isfinite(out->chi2_red);
    out->at_bound = g <= G_LO + 1e-6 || g >= G_HI - 1e-6;
}

void pc_fit_hg(const double *theta_deg, const double *p, const double *p_err,
               const uint8_t *valid, uint32_t n, pc_hg_fit *out)
{
    fit_data d = {theta_deg, p, p_err, valid, n, NULL};
    fit_hg(&d, out);
}

void pc_fit_hg_whitened(const double *theta_deg, const double *p, const double *p_err,
                        const uint8_t *valid, uint32_t n, const pc_whitener *wh, pc_hg_fit *out)
{
    for (uint32_t i = 0; i < wh->m; i++) wh->pt[i] = p[wh->index[i]];
    pc_whiten(wh, wh->pt);
    fit_data d = {theta_deg, p, p_err, valid, n, wh};
    fit_hg(&d, out);
}
