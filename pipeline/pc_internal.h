/* Helpers shared by the pipeline's stages; not part of the public API. */
#ifndef PC_INTERNAL_H
#define PC_INTERNAL_H
#include <math.h>
#include "pc.h"

/* One sample as a double, dark subtracted; formats checked by pc_frames_check. */
static inline double pc_sample(const pc_frame *f, uint32_t x, uint32_t y)
{
    size_t i = (size_t)y * f->stride + x;
    if (f->format == PC_PIXFMT_U16)
        return (double)((const uint16_t *)f->data)[i];
    return (double)((const float *)f->data)[i];
}

static inline double pc_sample_sub(const pc_frame *f, const pc_frame *d, uint32_t x, uint32_t y)
{
    return d ? pc_sample(f, x, y) - pc_sample(d, x, y) : pc_sample(f, x, y);
}

static inline int pc_finite(double v) { return isfinite(v); }


/* The HG fits' weight of a bin, 1 / err^2 with err floored at 1e-6 of p (pc_fit.c). */
double pc_fit_weight(double p, double err);

/* The bins' covariance as a banded Cholesky factor over the valid bins (index[0..m-1]):
 * chol[i * band + b] = L[i][i - b]. pt and ht are m-long scratch for the whitened data and model. */
typedef struct {
    const double *chol;
    const uint16_t *index;
    uint32_t m, band;
    double *pt, *ht;
} pc_whitener;

/* v = L^-1 v and v = L^-T v in place (pc_fit.c): the two make C^-1 = L^-T L^-1 */
void pc_whiten(const pc_whitener *wh, double *v);
void pc_whiten_back(const pc_whitener *wh, double *v);

/* The HG fit by generalised least squares: residuals whitened by wh (pc_fit.c). */
void pc_fit_hg_whitened(const double *theta_deg, const double *p, const double *p_err,
                        const uint8_t *valid, uint32_t n, const pc_whitener *wh, pc_hg_fit *out);

/* beta's errors: p's own and ss's (the scale every bin shares), from o->p_err and o->ss_err. */
void pc_beta_errors(pc_result *o);

/* Shape of the single-scattering Phi(r) for HG g, up to a constant (pc_absolute.c). */
double pc_model_phi_shape(const pc_settings *s, double g, double r_px);

#endif
