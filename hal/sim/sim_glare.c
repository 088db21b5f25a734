/* Glare of the screen (docs/PHYSICS.md "A reference frame of clear water": linear in the direct
 * power). The diffuser spreads a share glare_fraction of the direct spot's light by a radial
 * point-spread function, normalised over the plane (r in px):
 *   K(r) = (1 - w) e^{-r^2 / 2c^2} / (2 pi c^2) + w (n - 1) / (pi a^2) (1 + r^2/a^2)^{-n},
 * a Gaussian core of sd c = glare_core_px and a power-law tail of scale a = glare_tail_px and
 * power n = glare_tail_power (> 1; it falls as r^{-2n}), the tail holding w = glare_tail_weight.
 * Its mass inside R is (1 - w)(1 - e^{-R^2/2c^2}) + w (1 - (1 + R^2/a^2)^{1-n}). The spot is a
 * uniform disc of radius b, so the glare is K averaged over that disc, a radial profile. */
#include <math.h>
#include "sim_internal.h"

double sim_glare_psf(const struct sim_glare *g, double r_px)
{
    double c = g->core_px, a = g->tail_px, n = g->tail_power, w = g->tail_weight;
    double core = exp(-0.5 * r_px * r_px / (c * c)) / (2.0 * M_PI * c * c);
    double tail = (n - 1.0) / (M_PI * a * a) * pow(1.0 + r_px * r_px / (a * a), -n);
    return (1.0 - w) * core + w * tail;
}

double sim_glare_mass(const struct sim_glare *g, double r_px)
{
    double c = g->core_px, a = g->tail_px, n = g->tail_power, w = g->tail_weight;
    double core = -expm1(-0.5 * r_px * r_px / (c * c));
    double tail = -expm1((1.0 - n) * log1p(r_px * r_px / (a * a)));
    return (1.0 - w) * core + w * tail;
}

/* (1 / pi b^2) Int_disc K(|x - y|) dy at |x| = r: full circles of radius rho < b - r hold
 * mass(b - r); a circle of radius rho in (|r - b|, r + b) has the arc 2 rho acos((r^2 + rho^2 -
 * b^2) / (2 r rho)) inside the disc. That range is integrated with rho = m - h cos(phi), which
 * takes away the square-root ends of the arc. */
double sim_glare_disc(const struct sim_glare *g, double r_px)
{
    double b = g->spot_px;
    r_px = fabs(r_px);
    double full = r_px < b ? sim_glare_mass(g, b - r_px) : 0.0;
    if (r_px == 0.0)
        return full / (M_PI * b * b);
    double lo = fabs(r_px - b), hi = r_px + b, m = 0.5 * (lo + hi), h = 0.5 * (hi - lo);
    double scale = g->core_px < g->tail_px ? g->core_px : g->tail_px;
    int panels = (int)ceil(2.0 * h / scale);
    panels = panels < 2 ? 2 : (panels > 64 ? 64 : panels);
    const double *x = g->gl->x[SIM_GL_MAX], *w = g->gl->w[SIM_GL_MAX];
    double sum = 0.0, len = M_PI / panels;
    for (int p = 0; p < panels; p++)
        for (int i = 0; i < SIM_GL_MAX; i++) {
            double phi = (p + x[i]) * len, rho = m - h * cos(phi);
            double c = (r_px * r_px + rho * rho - b * b) / (2.0 * r_px * rho);
            c = c > 1.0 ? 1.0 : (c < -1.0 ? -1.0 : c);
            sum += w[i] * len * h * sin(phi) * sim_glare_psf(g, rho) * 2.0 * rho * acos(c);
        }
    return (full + sum) / (M_PI * b * b);
}

static double glare_phi_at(const struct sim_glare *g, double r_mm)
{
    double r_px = r_mm / g->pixel_mm;
    return 2.0 * M_PI * r_px * sim_glare_disc(g, r_px) / g->pixel_mm; /* Phi = 2 pi r Psi, per mm */
}

double sim_glare_phi(const void *ctx, double r_mm, double *dphi_dr)
{
    const struct sim_glare *g = ctx;
    /* the slope by a central difference (Phi is odd in r, so it holds at r = 0 too) */
    double d = 1e-5 * (r_mm + (g->core_px + g->spot_px) * g->pixel_mm);
    double hi = glare_phi_at(g, r_mm + d), lo = r_mm - d >= 0.0 ? glare_phi_at(g, r_mm - d) : -glare_phi_at(g, d - r_mm);
    *dphi_dr = (hi - lo) / (2.0 * d);
    return glare_phi_at(g, r_mm);
}
