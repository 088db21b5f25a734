/* Second-order scattering correction (docs/PHYSICS.md "Limits to report"). In the
 * small-angle limit a photon scattered at heights h1 > h2 with angles a1, a2 lands at
 * h1 a1 + h2 a2: the sum of two independent single-scattering displacements, ordered, so
 * Psi_2 = (Psi_1 * Psi_1) / (2 D) with * the 2D convolution and D the direct-spot total. */
#include <math.h>
#include <string.h>
#include "pc_internal.h"

#define OUTER_NODES PC_MAX_BINS
#define OUTER_FACTOR 4.0 /* the table reaches 4 r_max; beyond, Psi_1 is taken as 0 */
#define PHI_NODES 48

/* The model Psi_1(r) in DN/us per px^2: (D ss / 2) pixel Int p cos e^{-st r tan/2} / (2 pi r). */
static double model_psi(const pc_settings *s, const pc_result *o, double d, double r_px)
{
    double phi_px = 0.5 * d * o->ss_per_mm * s->pixel_mm * pc_model_phi_shape(s, o->fit.g, r_px);
    return phi_px / (2.0 * M_PI * r_px);
}

typedef struct {
    const double *inner, *outer;
    uint32_t n_inner;
    double dr, r_max, dr_outer;
} psi_table;

static double psi_at(const psi_table *t, double r)
{
    if (r < t->r_max) {
        double u = r / t->dr - 0.5;
        if (u <= 0) { /* Psi_1 ~ 1/r at the centre */
            double rr = r > 0.02 * t->dr ? r : 0.02 * t->dr;
            return t->inner[0] * (0.5 * t->dr) / rr;
        }
        uint32_t k = (uint32_t)u;
        if (k + 1 >= t->n_inner) return t->inner[t->n_inner - 1];
        double f = u - (double)k;
        return (1 - f) * t->inner[k] + f * t->inner[k + 1];
    }
    double u = (r - t->r_max) / t->dr_outer;
    if (u >= OUTER_NODES - 1) return 0;
    uint32_t k = (uint32_t)u;
    double f = u - (double)k;
    return (1 - f) * t->outer[k] + f * t->outer[k + 1];
}

pc_status pc_ms_correct(pc_profile *p, const pc_settings *s, const pc_center *c,
                        double r_full_circle_px, double d, pc_workspace *ws, pc_result *o)
{
    if (!o->absolute_ok || !o->fit.ok || !(d > 0) || p->bins != o->bins) return PC_ERR_ARGUMENT;
    const uint32_t n = p->bins;
    const double dr = p->dr_px, r_max = dr * (double)n;
    /* the tables live in the workspace's scratch; pc_invert reuses them afterwards */
    double *inner = ws->scratch_a, *outer = ws->scratch_b, *corr = ws->scratch_c;
    for (uint32_t k = 0; k < n; k++) {
        double r = dr * ((double)k + 0.5);
        inner[k] = o->valid[k] ? p->psi[k] : model_psi(s, o, d, r);
    }
    psi_table t = {inner, outer, n, dr, r_max, (OUTER_FACTOR - 1.0) * r_max / (OUTER_NODES - 1)};
    for (uint32_t k = 0; k < OUTER_NODES; k++) outer[k] = model_psi(s, o, d, r_max + t.dr_outer * k);

    /* (f*f)(r) = 2 Int_{x.r < r/2} f(|x|) f(|r - x|) d^2x, polar about the origin */
    const double r_end = OUTER_FACTOR * r_max;
    for (uint32_t k = 0; k < n; k++) {
        corr[k] = 0;
        if (!o->valid[k]) continue;
        double r = o->r_px[k], total = 0;
        for (double rho = 0.5 * dr; rho < r_end; rho += (rho < r_max ? dr : t.dr_outer)) {
            double drho = rho < r_max ? dr : t.dr_outer;
            double phi_min = rho > 0.5 * r ? acos(0.5 * r / rho) : 0.0;
            double span = M_PI - phi_min, ring = 0;
            for (int i = 0; i < PHI_NODES; i++) {
                double phi = phi_min + (i + 0.5) * span / PHI_NODES;
                double q = sqrt(r * r + rho * rho - 2.0 * r * rho * cos(phi));
                ring += psi_at(&t, q);
            }
            ring *= 2.0 * span / PHI_NODES; /* both half-planes of phi */
            total += psi_at(&t, rho) * rho * drho * ring;
        }
        corr[k] = 2.0 * total / (2.0 * d);
    }
    for (uint32_t k = 0; k < n; k++) {
        if (!o->valid[k]) continue;
        p->psi[k] -= corr[k];
        /* the model's own error is not noise: pc_measurement_finish carries it as a systematic */
    }
    return pc_invert(p, s, c, r_full_circle_px, ws, o);
}
