/* Absolute scattering and extinction from the direct spot (docs/PHYSICS.md "Absolute scattering",
 * "A reference frame of clear water"). */
#include <math.h>
#include "pc_internal.h"

void pc_spot_total(const pc_frame *f, const pc_frame *d, double cx, double cy, double radius_px,
                   double read_noise_dn, double gain_dn_per_e, pc_spot_sum *out)
{
    pc_spot_sum per_channel[PC_MAX_CHANNELS]; /* mono: every pixel in channel 0 */
    pc_spot_total_cfa(f, d, PC_CFA_MONO, cx, cy, radius_px, read_noise_dn, gain_dn_per_e, per_channel);
    *out = per_channel[0];
}

void pc_extinction(double d, double d_err, double dref, double dref_err, double depth_mm,
                   pc_result *out)
{
    out->st_measured = 0;
    out->transmission = 0;
    out->transmission_err = 0;
    out->st_per_mm = 0;
    out->st_err_per_mm = 0;
    if (!(d > 0) || !(dref > 0) || !(depth_mm > 0) || !isfinite(d) || !isfinite(dref)) {
        out->global_flags |= PC_GFLAG_TOO_TURBID;
        return;
    }
    double t = d / dref;
    double rel = sqrt((d_err / d) * (d_err / d) + (dref_err / dref) * (dref_err / dref));
    out->transmission = t;
    out->transmission_err = t * rel;
    out->st_per_mm = -log(t) / depth_mm;
    out->st_err_per_mm = rel / depth_mm;
    if (t > PC_T_MAX) out->global_flags |= PC_GFLAG_TOO_CLEAR;
    else if (t < PC_T_MIN) out->global_flags |= PC_GFLAG_TOO_TURBID;
    else out->st_measured = 1;
}

void pc_beta_errors(pc_result *o)
{
    const double ss = o->ss_per_mm, rel_ss = ss > 0 ? o->ss_err_per_mm / ss : 0;
    for (uint32_t k = 0; k < o->bins; k++) {
        double e = o->p_err[k], ps = o->p[k] * rel_ss;
        o->beta_err_per_mm_sr[k] = ss * sqrt(e * e + ps * ps) / (4.0 * M_PI);
    }
}

void pc_absolute(const pc_settings *s, double d, double d_err, pc_result *o)
{
    o->absolute_ok = 0;
    o->spot_dn_per_us = d;
    o->spot_err_dn_per_us = d_err;
    for (uint32_t k = 0; k < o->bins; k++) o->beta_per_mm_sr[k] = o->beta_err_per_mm_sr[k] = 0;
    if (!(d > 0) || !isfinite(d) || !o->fit.ok || !(o->fit.scale > 0)) return;
    /* ss p = 2 Z p_raw / (D pixel^2); p = p_raw / scale, so ss = 2 Z scale / (D pixel^2) */
    double ss = 2.0 * s->depth_mm * o->fit.scale / (d * s->pixel_mm * s->pixel_mm);
    double rel = sqrt((d_err / d) * (d_err / d) + o->fit.scale_err * o->fit.scale_err /
                                                      (o->fit.scale * o->fit.scale));
    o->ss_per_mm = ss;
    o->ss_err_per_mm = ss * rel;
    double cone = 0, cone_var = 0, t_prev = 0, b_prev = 0, e_prev = 0;
    int have = 0;
    o->cone_min_deg = 0;
    o->cone_max_deg = 0;
    for (uint32_t k = 0; k < o->bins; k++) {
        o->beta_per_mm_sr[k] = ss * o->p[k] / (4.0 * M_PI);
        o->beta_err_per_mm_sr[k] = 0;
        if (!o->valid[k]) continue;
        double t = o->theta_deg[k] * (M_PI / 180.0);
        double b = 2.0 * M_PI * o->beta_per_mm_sr[k] * sin(t);
        double e = 2.0 * M_PI * o->beta_err_per_mm_sr[k] * sin(t);
        if (have) {
            cone += 0.5 * (b + b_prev) * (t - t_prev);
            cone_var += 0.25 * (e * e + e_prev * e_prev) * (t - t_prev) * (t - t_prev);
        } else {
            o->cone_min_deg = o->theta_deg[k];
        }
        o->cone_max_deg = o->theta_deg[k];
        t_prev = t;
        b_prev = b;
        e_prev = e;
        have = 1;
    }
    pc_beta_errors(o);
    /* the cone shares D's error fully */
    o->ss_cone_per_mm = cone;
    o->ss_cone_err_per_mm = sqrt(cone_var + cone * cone * (d_err / d) * (d_err / d));
    o->absolute_ok = 1;
}

/* The shape of the single-scattering Phi(r) (docs/PHYSICS.md "Exact geometry"): up to a constant,
 * Int_{atan(r/Z)}^{pi/2} p(cos t) cos t exp(-st r tan(t/2)) dt, here with the fitted HG. */
double pc_model_phi_shape(const pc_settings *s, double g, double r_px)
{
    double r_mm = r_px * s->pixel_mm, t0 = atan(r_mm / s->depth_mm);
    double st = s->st_per_mm > 0 ? s->st_per_mm : 0;
    const int n = 64;
    double h = (0.5 * M_PI - t0) / n, sum = 0;
    for (int i = 0; i < n; i++) {
        double t = t0 + (i + 0.5) * h;
        sum += pc_hg(g, cos(t)) * cos(t) * exp(-st * r_mm * tan(0.5 * t)) * h;
    }
    return sum;
}

void pc_spot_halo(const pc_settings *s, const pc_result *o, double aperture_px, double *halo,
                  double *halo_err)
{
    *halo = 0;
    *halo_err = 0;
    if (!o->fit.ok || !(aperture_px > 0) || !isfinite(aperture_px)) return;
    /* scale: measured Phi over model shape at the innermost valid bins, weighted by their noise */
    double sw = 0, swx = 0;
    uint32_t used = 0;
    for (uint32_t k = 0; k < o->bins && used < PC_SPOT_HALO_BINS; k++) {
        if (!o->valid[k] || !(o->r_px[k] > aperture_px) || !(o->psi_err_dn[k] > 0)) continue;
        double shape = pc_model_phi_shape(s, o->fit.g, o->r_px[k]);
        if (!(shape > 0)) continue;
        double x = 2.0 * M_PI * o->r_px[k] * o->psi_dn[k] / shape;
        double xe = 2.0 * M_PI * o->r_px[k] * o->psi_err_dn[k] / shape;
        sw += 1.0 / (xe * xe);
        swx += x / (xe * xe);
        used++;
    }
    if (!used || !(sw > 0)) return;
    double scale = swx / sw, scale_err = sqrt(1.0 / sw);
    const int n = 32;
    double integral = 0, h = aperture_px / n;
    for (int i = 0; i < n; i++) integral += pc_model_phi_shape(s, o->fit.g, (i + 0.5) * h) * h;
    *halo = scale * integral;
    double model = PC_SPOT_HALO_MODEL_ERR * *halo, noise = scale_err * integral;
    *halo_err = sqrt(model * model + noise * noise);
    if (!isfinite(*halo) || *halo < 0) *halo = *halo_err = 0;
}
