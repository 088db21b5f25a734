/* The measurement as an instance: pairs in, one result out (pc_measurement.h). */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "pc_internal.h"

#define FAIL(...)                                                                                  \
    do {                                                                                           \
        if (msg && msg_len) snprintf(msg, msg_len, __VA_ARGS__);                                   \
        return PC_ERR_ARGUMENT;                                                                    \
    } while (0)

void pc_bracket_single(pc_bracket *b, uint32_t exposure_us)
{
    memset(b, 0, sizeof *b);
    b->exposures_us[0] = exposure_us;
    b->n_exposures = 1;
    b->frames_per_exposure = 1;
    b->reference_subtraction = 1;
    b->ms_correction = 1;
}

static uint32_t ref_channels(const pc_reference *r) { return r->channels ? r->channels : 1; }

/* A Bayer measurement under a light of one primary (lit_channels one channel): that channel
 * alone is measured, and its reference is a one-channel one (PC_MAX_CHANNELS if not lit). */
static uint32_t lit_channel(const pc_settings *s)
{
    for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++)
        if (s->cfa != PC_CFA_MONO && s->lit_channels == 1u << ch) return ch;
    return PC_MAX_CHANNELS;
}

static pc_status check_reference(const pc_reference *r, uint32_t channels, char *msg, size_t msg_len)
{
    if (ref_channels(r) != channels)
        FAIL("reference has %u channel%s, the measurement %u (cfa): expected a reference captured "
             "with the same cfa", ref_channels(r), ref_channels(r) == 1 ? "" : "s", channels);
    for (uint32_t ch = 1; ch < channels; ch++) {
        const pc_reference_channel *c = &r->colour[ch - 1];
        if (c->profile.bins != r->bins)
            FAIL("reference channel %s has %u bins, expected %u as channel r", pc_channel_name(ch),
                 c->profile.bins, r->bins);
        if (!(c->spot_dn_per_us > 0) || !isfinite(c->spot_dn_per_us) ||
            !(c->spot_err_dn_per_us >= 0) || !isfinite(c->spot_err_dn_per_us))
            FAIL("reference channel %s spot is %g +- %g DN/us, expected a positive total with a "
                 "finite error", pc_channel_name(ch), c->spot_dn_per_us, c->spot_err_dn_per_us);
    }
    if (r->bins < PC_MIN_BINS || r->bins > PC_MAX_BINS || r->profile.bins != r->bins)
        FAIL("reference has %u bins (profile %u), expected %d to %d in both", r->bins,
             r->profile.bins, PC_MIN_BINS, PC_MAX_BINS);
    if (!(r->r_max_px >= 1.0 && r->r_max_px <= PC_MAX_FRAME_SIDE))
        FAIL("reference r_max_px is %g, expected 1 to %d", r->r_max_px, PC_MAX_FRAME_SIDE);
    if (!(r->spot_dn_per_us > 0) || !isfinite(r->spot_dn_per_us) || !(r->spot_err_dn_per_us >= 0) ||
        !isfinite(r->spot_err_dn_per_us))
        FAIL("reference spot is %g +- %g DN/us, expected a positive total with a finite error",
             r->spot_dn_per_us, r->spot_err_dn_per_us);
    if (!(r->aperture_px >= 0) || !isfinite(r->aperture_px))
        FAIL("reference aperture_px is %g, expected 0 or more", r->aperture_px);
    return PC_OK;
}

pc_status pc_measurement_init(pc_measurement *m, const pc_settings *s, const pc_bracket *b,
                              const pc_reference *ref, pc_workspace *ws, char *msg, size_t msg_len)
{
    if (pc_settings_check(s, msg, msg_len) != PC_OK) return PC_ERR_ARGUMENT;
    if (b->n_exposures < 1 || b->n_exposures > PC_MAX_EXPOSURES)
        FAIL("%u exposures in the bracket, expected 1 to %d", b->n_exposures, PC_MAX_EXPOSURES);
    if (b->frames_per_exposure < 1 || b->frames_per_exposure > PC_MAX_FRAMES_PER_EXPOSURE)
        FAIL("%u frames per exposure, expected 1 to %d", b->frames_per_exposure,
             PC_MAX_FRAMES_PER_EXPOSURE);
    if (ref && !ref->valid) ref = NULL;
    if (ref && check_reference(ref, lit_channel(s) < PC_MAX_CHANNELS ? 1 : pc_cfa_channels(s->cfa),
                               msg, msg_len) != PC_OK)
        return PC_ERR_ARGUMENT;
    memset(m, 0, offsetof(pc_measurement, annuli));
    m->channels = pc_cfa_channels(s->cfa);
    for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++) m->channel_scale[ch] = 1.0;
    m->settings = *s;
    m->bracket = *b;
    m->reference = ref;
    m->ws = ws;
    /* longest first: the first pair finds the centre, and the longest shows the halo best */
    uint32_t *e = m->bracket.exposures_us;
    for (uint32_t i = 1; i < b->n_exposures; i++)
        for (uint32_t j = i; j > 0 && e[j] > e[j - 1]; j--) {
            uint32_t t = e[j];
            e[j] = e[j - 1];
            e[j - 1] = t;
        }
    for (uint32_t i = 0; i < b->n_exposures; i++)
        if (e[i] == 0 || (i + 1 < b->n_exposures && e[i] == e[i + 1]))
            FAIL("exposure %u us is listed twice or is 0, expected distinct exposures above 0", e[i]);
    if (ref) m->settings.bins = ref->bins; /* the reference fixes the bins: profiles must line up */
    return PC_OK;
}

uint32_t pc_measurement_exposure_us(const pc_measurement *m, uint32_t i)
{
    return i < m->bracket.n_exposures ? m->bracket.exposures_us[i] : 0;
}

uint32_t pc_measurement_pairs_left(const pc_measurement *m)
{
    return m->bracket.n_exposures * m->bracket.frames_per_exposure - m->pairs_added;
}

/* The centre search, on a Bayer frame with the channels brought to one level. */
static pc_status find_center(const pc_measurement *m, const pc_frame *f, const pc_frame *d,
                             const pc_settings *s, pc_center *c)
{
    if (m->channels == 1) return pc_find_center(f, d, s, m->ws, c);
    return pc_find_center_cfa(f, d, s, m->channel_scale, m->ws, c);
}

/* Spot aperture: twice the unsaturated spot's half-maximum radius plus 3 px; 0 if saturated. */
static double aperture_from(const pc_measurement *m, const pc_frame *f, const pc_frame *d,
                            const pc_settings *s)
{
    pc_settings q = *s;
    q.refine_center = 0;
    pc_center c;
    if (find_center(m, f, d, &q, &c) != PC_OK || c.spot_saturated_px > 0) return 0;
    return 2.0 * c.spot_radius_px + 3.0;
}

/* The first pair: read noise, centre (found, or given), the bins' geometry. */
static pc_status first_pair(pc_measurement *m, const pc_frame *f, const pc_frame *d)
{
    const pc_settings *s = &m->settings;
    m->width_px = f->width;
    m->height_px = f->height;
    m->read_noise_dn = s->read_noise_dn;
    if (m->read_noise_dn < 0) {
        double mean = 0, spread = 0;
        if (d) pc_dark_stats_u16(d, m->ws, &mean, &spread);
        m->read_noise_dn = d ? spread : 2.0;
    }
    if (m->channels > 1) { /* each channel to the brightest's level */
        double mean[PC_MAX_CHANNELS], top = 0;
        pc_channel_means(f, d, s->cfa, mean);
        for (uint32_t ch = 0; ch < m->channels; ch++) top = mean[ch] > top ? mean[ch] : top;
        for (uint32_t ch = 0; ch < m->channels; ch++)
            m->channel_scale[ch] = mean[ch] > 0 && top > 0 ? top / mean[ch] : 1.0;
    }
    pc_center *c = &m->center;
    pc_status st = find_center(m, f, d, s, c);
    if (st != PC_OK) m->global_flags |= PC_GFLAG_NO_BEAM;
    if (s->center_given) {
        /* keep the found spot's size only if it is where the caller says the beam is */
        double dx = s->center_x_px - c->x_px, dy = s->center_y_px - c->y_px;
        double near = 2.0 * (c->spot_radius_px + 3.0);
        if (!c->found || dx * dx + dy * dy > near * near) {
            c->spot_radius_px = 0;
            c->found = 0;
        }
        c->x_px = s->center_x_px;
        c->y_px = s->center_y_px;
        c->err_px = 0;
    } else if (st != PC_OK) {
        return PC_ERR_NO_BEAM;
    }
    m->r_full_circle_px = pc_full_circle_px(c->x_px, c->y_px, f->width, f->height);
    if (c->x_px < 0 || c->y_px < 0 || c->x_px > (double)f->width || c->y_px > (double)f->height ||
        m->r_full_circle_px < 0)
        m->global_flags |= PC_GFLAG_CENTER_OUTSIDE;
    double r_max = m->reference ? m->reference->r_max_px
                                : (s->r_max_px > 0 ? s->r_max_px : m->r_full_circle_px);
    if (!(r_max >= 1.0)) r_max = 1.0;
    m->r_max_px = r_max;
    if (r_max < (double)s->bins) m->global_flags |= PC_GFLAG_TOO_FEW_RADII;
    m->aperture_px = m->reference ? m->reference->aperture_px : 0;
    /* a Bayer frame taken as mono: outside the spot, over the largest full circle */
    if (m->channels == 1 && c->found && m->r_full_circle_px > 0 &&
        pc_looks_like_mosaic(f, d, c->x_px, c->y_px, 2.0 * c->spot_radius_px + s->spot_margin_px,
                             m->r_full_circle_px))
        m->global_flags |= PC_GFLAG_LOOKS_LIKE_MOSAIC;
    return PC_OK;
}

pc_status pc_measurement_add_pair(pc_measurement *m, const pc_frame *f, const pc_frame *d,
                                  uint32_t exposure_us)
{
    if (m->failed != PC_OK) return m->failed;
    uint32_t e = 0;
    while (e < m->bracket.n_exposures && m->bracket.exposures_us[e] != exposure_us) e++;
    if (e == m->bracket.n_exposures || m->frames_added[e] >= m->bracket.frames_per_exposure)
        return PC_ERR_ARGUMENT;
    if (pc_frames_check(f, d) != PC_OK) return PC_ERR_FRAME;
    if (m->pairs_added > 0 && (f->width != m->width_px || f->height != m->height_px))
        return PC_ERR_FRAME;
    const pc_settings *s = &m->settings;
    const int first_of_exposure = m->frames_added[e] == 0;
    if (m->pairs_added == 0) {
        pc_status st = first_pair(m, f, d);
        if (st != PC_OK) return m->failed = st;
    } else if (first_of_exposure && !s->center_given) {
        /* the direct spot is what saturates in the shortest exposure, not the longest */
        pc_settings q = *s;
        q.refine_center = 0;
        pc_center c2;
        if (find_center(m, f, d, &q, &c2) == PC_OK &&
            c2.spot_radius_px < m->center.spot_radius_px)
            m->center.spot_radius_px = c2.spot_radius_px;
    }
    pc_annuli *a = &m->annuli[0][e];
    if (first_of_exposure)
        for (uint32_t ch = 0; ch < m->channels; ch++) {
            pc_annuli_reset(&m->annuli[ch][e], m->r_max_px, s->bins);
            if (m->channels > 1) m->annuli[ch][e].pixel_share = ch == PC_CH_G ? 0.5 : 0.25;
        }
    if (m->channels > 1) {
        pc_annulus_hist *const hist[PC_MAX_CHANNELS] = {&m->ws->hist, &m->ws->hist_gb[0],
                                                        &m->ws->hist_gb[1]};
        pc_annuli *const out[PC_MAX_CHANNELS] = {&m->annuli[0][e], &m->annuli[1][e], &m->annuli[2][e]};
        pc_bin_annuli_cfa_add_parallel(f, d, s->cfa, m->center.x_px, m->center.y_px,
                                       s->outlier_sigma, s->gain_dn_per_e, m->read_noise_dn,
                                       s->robust_annuli, hist, out, m->ws->parallel);
    } else
        pc_bin_annuli_add_parallel(f, d, m->center.x_px, m->center.y_px, s->outlier_sigma,
                                   s->gain_dn_per_e, m->read_noise_dn,
                                   s->robust_annuli && s->outlier_sigma > 0, &m->ws->hist, a,
                                   m->ws->parallel);
    if (e + 1 == m->bracket.n_exposures) { /* the shortest exposure: the direct spot */
        if (m->aperture_px <= 0) m->aperture_px = aperture_from(m, f, d, s);
        if (m->aperture_px > 0) {
            pc_spot_sum sp[PC_MAX_CHANNELS];
            if (m->channels > 1)
                pc_spot_total_cfa(f, d, s->cfa, m->center.x_px, m->center.y_px, m->aperture_px,
                                  m->read_noise_dn, s->gain_dn_per_e, sp);
            else
                pc_spot_total(f, d, m->center.x_px, m->center.y_px, m->aperture_px,
                              m->read_noise_dn, s->gain_dn_per_e, &sp[0]);
            double t = (double)exposure_us;
            uint32_t all_px = 0;
            for (uint32_t ch = 0; ch < m->channels; ch++) all_px += sp[ch].pixels;
            for (uint32_t ch = 0; ch < m->channels; ch++) {
                /* a channel sees the spot through its share of the aperture's pixels: D as if
                 * every pixel were of its colour, in the units of the profile's per-pixel means
                 * (the halo-in-aperture correction and ss need that; T does not mind) */
                const double scale = m->channels > 1 && sp[ch].pixels > 0
                                         ? (double)all_px / (double)sp[ch].pixels : 1.0;
                const double tot = sp[ch].total_dn * scale, err = sp[ch].err_dn * scale;
                m->spot_sum_dn_per_us[ch] += tot / t;
                m->spot_var[ch] += (err / t) * (err / t);
                m->spot_saturated_px[ch] += sp[ch].saturated;
            }
            m->spot_frames++;
        }
    }
    m->frames_added[e]++;
    m->pairs_added++;
    return PC_OK;
}

static uint32_t clamp_u32(uint64_t v) { return v < UINT32_MAX ? (uint32_t)v : UINT32_MAX; }

/* Each exposure's profile, merged per bin into ws->merged; pixel counts and all_saturated. */
static void merge_exposures(pc_measurement *m, uint32_t ch, pc_result *out)
{
    pc_workspace *ws = m->ws;
    uint64_t used = 0, sat = 0, outl = 0;
    int all_saturated = 1;
    for (uint32_t i = 0; i < m->bracket.n_exposures; i++) {
        const pc_annuli *a = &m->annuli[ch][i];
        uint64_t u = 0, st = 0, o = 0;
        for (uint32_t k = 0; k < a->bins; k++) {
            u += a->count[k];
            st += a->saturated[k];
            o += a->outliers[k];
        }
        used += u;
        sat += st;
        outl += o;
        /* most of the frame clipped even in this exposure: no exposure saw it */
        if (!(st > 0 && (double)st > 0.5 * (double)(u + st + o))) all_saturated = 0;
        pc_profile_from_annuli(a, m->bracket.exposures_us[i], &ws->profile);
        if (i == 0) ws->merged = ws->profile;
        else pc_profile_merge(&ws->merged, &ws->profile);
    }
    out->pixels_used = clamp_u32(used);
    out->pixels_saturated = clamp_u32(sat);
    out->pixels_outlier = clamp_u32(outl);
    if (all_saturated) out->global_flags |= PC_GFLAG_ALL_SATURATED;
    if ((double)outl > PC_DENSE_DEFECTS_SHARE * (double)(used + sat + outl))
        out->global_flags |= PC_GFLAG_DENSE_DEFECTS;
    /* each bin's rejections in the exposure that supplied it (the longest where none did) */
    for (uint32_t k = 0; k < ws->merged.bins && k < PC_MAX_BINS; k++) {
        uint32_t e = 0;
        while (e + 1 < m->bracket.n_exposures && m->bracket.exposures_us[e] != ws->merged.exposure_us[k]) e++;
        if (m->bracket.exposures_us[e] != ws->merged.exposure_us[k]) e = 0;
        out->outliers[k] = m->annuli[ch][e].outliers[k];
    }
}

/* The halo darker than the dark: more than a few usable bins outside the spot significantly
 * below zero (noise puts 0.13 % of bins below -3 sigma). Judged before any reference subtraction. */
static int dark_above_frame(const pc_profile *p, const pc_center *c, double margin_px)
{
    const double spot_edge = c->found ? c->spot_radius_px + margin_px : 0.0;
    uint32_t usable = 0, below = 0;
    for (uint32_t k = 0; k < p->bins; k++) {
        if (p->flags[k] & (PC_FLAG_FEW_PIXELS | PC_FLAG_SATURATED)) continue;
        if (p->dr_px * (double)k < spot_edge || !(p->psi_err[k] > 0)) continue;
        usable++;
        below += p->psi[k] < -3.0 * p->psi_err[k];
    }
    return (double)below > 2.0 + 0.05 * (double)usable;
}

/* chi2_red a fit may reach by noise: about n_eff independent bins, 5 sigma of chi^2's spread. */
static int fits_poor(const pc_result *o)
{
    double n_eff = o->independent_bins > 1 ? o->independent_bins : 1;
    double allowed = 1.0 + 5.0 * sqrt(2.0 / n_eff);
    double best = o->fit.chi2_red;
    if (o->fit2.determined && o->fit2.chi2_red < best) best = o->fit2.chi2_red;
    return o->fit.ok && !(best <= allowed);
}

/* The correction's model error, PC_MS_MODEL_ERR of what it moved, as one systematic: in every
 * bin with the same sign (p_sys_ms), and in g and ss, added to their errors. */
static void ms_systematic(pc_result *o, double g_before, double ss_before, const double *p_before)
{
    for (uint32_t k = 0; k < o->bins; k++)
        o->p_sys_ms[k] = o->valid[k] && p_before[k] > 0 ? PC_MS_MODEL_ERR * (o->p[k] - p_before[k]) : 0;
    if (o->fit.ok) {
        o->fit.g_sys_ms = PC_MS_MODEL_ERR * fabs(o->fit.g - g_before);
        o->fit.g_err = hypot(o->fit.g_err, o->fit.g_sys_ms);
    }
    if (o->absolute_ok) {
        o->ss_sys_ms_per_mm = PC_MS_MODEL_ERR * fabs(o->ss_per_mm - ss_before);
        o->ss_err_per_mm = hypot(o->ss_err_per_mm, o->ss_sys_ms_per_mm);
        pc_beta_errors(o);
    }
}

/* The second-order correction, decided on the thickness it finds: multiple scattering inflates
 * the measured ss (about 17 % at ss Z 0.3), so ss Z is taken after the correction; beyond
 * PC_TAU_THICK the correction is outside its model and is undone (ms_thick). Bins it moves by
 * more than PC_MS_BIN_MAX of p are not valid (ms_dominated): next to the spot the second
 * order's self-convolution is steep and 20 % of it does not bound its error (make run's two
 * innermost bins read +44 % and +17 % corrected, -21 % and -17 % uncorrected). */
static pc_status correct_multiple_scattering(pc_measurement *m, const pc_settings *s, double d_us,
                                             double d_err, pc_result *out)
{
    pc_workspace *ws = m->ws;
    const double g0 = out->fit.g, ss0 = out->ss_per_mm;
    memcpy(ws->p_before_ms, out->p, out->bins * sizeof out->p[0]);
    ws->profile = ws->merged; /* free after the merge: the uncorrected profile, to undo */
    if (pc_ms_correct(&ws->merged, s, &m->center, m->r_full_circle_px, d_us, ws, out) != PC_OK) {
        ws->merged = ws->profile;
        pc_status st = pc_invert(&ws->merged, s, &m->center, m->r_full_circle_px, ws, out);
        pc_absolute(s, d_us, d_err, out);
        if (out->tau_s > PC_TAU_THICK) out->global_flags |= PC_GFLAG_MS_THICK;
        return st;
    }
    pc_absolute(s, d_us, d_err, out);
    if (out->absolute_ok && out->ss_per_mm * s->depth_mm > PC_TAU_THICK) {
        ws->merged = ws->profile;
        pc_status st = pc_invert(&ws->merged, s, &m->center, m->r_full_circle_px, ws, out);
        pc_absolute(s, d_us, d_err, out);
        out->global_flags |= PC_GFLAG_MS_THICK;
        return st;
    }
    int dominated = 0;
    for (uint32_t k = 0; k < out->bins; k++)
        if (out->valid[k] && fabs(out->p[k] - ws->p_before_ms[k]) > PC_MS_BIN_MAX * out->p[k]) {
            ws->merged.flags[k] |= PC_FLAG_MS_DOMINATED;
            dominated = 1;
        }
    pc_status st = PC_OK;
    if (dominated) {
        st = pc_invert(&ws->merged, s, &m->center, m->r_full_circle_px, ws, out);
        pc_absolute(s, d_us, d_err, out);
    }
    out->global_flags |= PC_GFLAG_MS_CORRECTED;
    out->tau_s = out->absolute_ok ? out->ss_per_mm * s->depth_mm : out->tau_s;
    ms_systematic(out, g0, ss0, ws->p_before_ms);
    return st;
}

static pc_status ready(const pc_measurement *m, pc_result *out)
{
    memset(out, 0, sizeof *out);
    if (m->failed == PC_ERR_NO_BEAM) {
        out->bins = m->settings.bins;
        for (uint32_t k = 0; k < out->bins; k++) out->flags[k] = PC_FLAG_FEW_PIXELS;
        out->center = m->center;
        out->global_flags = m->global_flags;
        out->read_noise_dn = m->read_noise_dn;
        return PC_ERR_NO_BEAM;
    }
    return pc_measurement_pairs_left(m) == 0 ? PC_OK : PC_ERR_ARGUMENT;
}

/* The direct spot, D per microsecond; 0 if it saturated or was never summed. */
static int spot(const pc_measurement *m, uint32_t ch, double *d_us, double *d_err)
{
    const int ok = m->spot_frames > 0 && m->spot_saturated_px[ch] == 0;
    *d_us = ok ? m->spot_sum_dn_per_us[ch] / m->spot_frames : 0;
    *d_err = ok ? sqrt(m->spot_var[ch]) / m->spot_frames : 0;
    return ok;
}

/* The reference's profile and spot for channel ch (a one-channel reference: its one, the lit
 * channel's). */
static const pc_profile *ref_profile(const pc_reference *r, uint32_t ch)
{
    return ch == 0 || ref_channels(r) == 1 ? &r->profile : &r->colour[ch - 1].profile;
}
static double ref_spot(const pc_reference *r, uint32_t ch)
{
    return ch == 0 || ref_channels(r) == 1 ? r->spot_dn_per_us : r->colour[ch - 1].spot_dn_per_us;
}
static double ref_spot_err(const pc_reference *r, uint32_t ch)
{
    return ch == 0 || ref_channels(r) == 1 ? r->spot_err_dn_per_us
                                           : r->colour[ch - 1].spot_err_dn_per_us;
}

pc_status pc_measurement_finish_reference(pc_measurement *m, pc_reference *ref, pc_result *out)
{
    memset(ref, 0, sizeof *ref);
    pc_status st = ready(m, out);
    if (st != PC_OK) return st;
    int all_ok = 1;
    /* a light of one primary on a Bayer sensor: the lit channel's reference alone, one channel */
    const uint32_t lit = m->channels > 1 ? lit_channel(&m->settings) : PC_MAX_CHANNELS;
    const uint32_t first = lit < PC_MAX_CHANNELS ? lit : 0;
    ref->channels = lit < PC_MAX_CHANNELS ? 1 : m->channels;
    for (uint32_t ch = ref->channels; ch-- > 1;) { /* g and b first: out keeps r's */
        merge_exposures(m, ch, out);
        double du, de;
        all_ok &= spot(m, ch, &du, &de);
        ref->colour[ch - 1].profile = m->ws->merged;
        ref->colour[ch - 1].spot_dn_per_us = du;
        ref->colour[ch - 1].spot_err_dn_per_us = de;
    }
    merge_exposures(m, first, out);
    double d_us, d_err;
    const int spot_ok = spot(m, first, &d_us, &d_err) && all_ok;
    ref->profile = m->ws->merged;
    ref->spot_dn_per_us = d_us;
    ref->spot_err_dn_per_us = d_err;
    ref->aperture_px = m->aperture_px;
    ref->spot_exposure_us = m->bracket.exposures_us[m->bracket.n_exposures - 1];
    ref->center_x_px = m->center.x_px;
    ref->center_y_px = m->center.y_px;
    ref->bins = m->settings.bins;
    ref->r_max_px = m->r_max_px;
    ref->valid = spot_ok;
    out->center = m->center;
    out->spot_dn_per_us = d_us;
    out->spot_err_dn_per_us = d_err;
    out->bins = m->settings.bins;
    out->global_flags = m->global_flags;
    if (!spot_ok) out->global_flags |= PC_GFLAG_SPOT_SATURATED;
    return spot_ok ? PC_OK : PC_ERR_NO_DATA;
}

pc_status pc_measurement_finish(pc_measurement *m, pc_result *out)
{
    return pc_measurement_finish_channel(m, 0, out);
}

pc_status pc_measurement_finish_channel(pc_measurement *m, uint32_t ch, pc_result *out)
{
    if (ch >= m->channels) {
        memset(out, 0, sizeof *out);
        return PC_ERR_ARGUMENT;
    }
    pc_status st = ready(m, out);
    if (st != PC_OK) return st;
    merge_exposures(m, ch, out);
    out->global_flags |= m->global_flags;
    pc_workspace *ws = m->ws;
    const pc_reference *ref = m->reference;
    const pc_center *c = &m->center;
    const double r_full = m->r_full_circle_px;
    pc_settings s = m->settings;
    double d_us, d_err;
    const int spot_ok = spot(m, ch, &d_us, &d_err);

    if (dark_above_frame(&ws->merged, c, s.spot_margin_px)) out->global_flags |= PC_GFLAG_DARK_ABOVE_FRAME;
    /* a saturated spot says nothing of the transmission: no st, no glare scale (spot_saturated) */
    if (ref && spot_ok) {
        pc_extinction(d_us, d_err, ref_spot(ref, ch), ref_spot_err(ref, ch), s.depth_mm, out);
        if (out->st_measured && s.st_per_mm < 0) s.st_per_mm = out->st_per_mm;
        if (m->bracket.reference_subtraction)
            pc_profile_subtract(&ws->merged, ref_profile(ref, ch), out->transmission,
                                out->transmission_err);
    }
    st = pc_invert(&ws->merged, &s, c, r_full, ws, out);
    /* the halo inside the spot's aperture adds to D in the frame, not in clear water: take it
     * out, then redo the extinction and the slant correction that used D */
    if (spot_ok && st == PC_OK && out->fit.ok) {
        double halo, halo_err;
        pc_spot_halo(&s, out, m->aperture_px, &halo, &halo_err);
        if (halo > 0 && halo < d_us) {
            d_us -= halo;
            d_err = sqrt(d_err * d_err + halo_err * halo_err);
            if (ref) {
                out->global_flags &= ~(uint32_t)(PC_GFLAG_TOO_CLEAR | PC_GFLAG_TOO_TURBID);
                pc_extinction(d_us, d_err, ref_spot(ref, ch), ref_spot_err(ref, ch), s.depth_mm,
                              out);
                if (out->st_measured && m->settings.st_per_mm < 0) {
                    s.st_per_mm = out->st_per_mm;
                    st = pc_invert(&ws->merged, &s, c, r_full, ws, out);
                }
            }
        }
    }
    out->center = *c;
    out->r_full_circle_px = r_full > 0 ? r_full : 0;
    out->read_noise_dn = m->read_noise_dn;
    if (!spot_ok) out->global_flags |= PC_GFLAG_SPOT_SATURATED;
    else pc_absolute(&s, d_us, d_err, out);
    /* multiple scattering: ss Z from the absolute scale, else st Z as its upper bound */
    double st_used = s.st_per_mm > 0 ? s.st_per_mm : 0;
    out->tau_s = out->absolute_ok ? out->ss_per_mm * s.depth_mm : st_used * s.depth_mm;
    if (m->bracket.ms_correction && out->absolute_ok && out->tau_s > PC_TAU_MS_CORRECT) {
        st = correct_multiple_scattering(m, &s, d_us, d_err, out);
    } else if (out->tau_s > PC_TAU_THICK) {
        out->global_flags |= PC_GFLAG_MS_THICK;
    }
    if (!out->fit.ok) out->global_flags |= PC_GFLAG_FIT_FAILED;
    if (out->fit.ok && out->fit.at_bound) out->global_flags |= PC_GFLAG_FIT_AT_BOUND;
    if (fits_poor(out)) out->global_flags |= PC_GFLAG_FIT_POOR;
    if (s.st_per_mm < 0) out->global_flags |= PC_GFLAG_SLANT_UNCORRECTED;
    if (st != PC_OK || out->n_valid == 0) {
        out->global_flags |= PC_GFLAG_NO_HALO;
        return PC_ERR_NO_DATA;
    }
    return PC_OK;
}

pc_status pc_measure(pc_measurement *m, const pc_frame *frame, const pc_frame *dark,
                     const pc_settings *s, pc_workspace *ws, pc_result *out)
{
    pc_bracket b;
    pc_bracket_single(&b, 1);
    b.ms_correction = 0;
    pc_status st = pc_measurement_init(m, s, &b, NULL, ws, NULL, 0);
    if (st == PC_OK) st = pc_measurement_add_pair(m, frame, dark, 1);
    if (st != PC_OK && st != PC_ERR_NO_BEAM) {
        memset(out, 0, sizeof *out);
        return st;
    }
    return pc_measurement_finish(m, out);
}
