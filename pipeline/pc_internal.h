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

/* beta's errors: p's own and ss's (the scale every bin shares), from o->p_err and o->ss_err. */
void pc_beta_errors(pc_result *o);

/* Shape of the single-scattering Phi(r) for HG g, up to a constant (pc_absolute.c). */
double pc_model_phi_shape(const pc_settings *s, double g, double r_px);

#endif
