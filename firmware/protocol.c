/* Exposure bracket, frame averaging, reference and absolute scattering around the pipeline. */
#include "protocol.h"

#include <errno.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "atomic_file.h"

_Static_assert(FW_MAX_EXPOSURES == PC_MAX_EXPOSURES, "firmware and pipeline brackets differ");

void fw_protocol_default(struct fw_protocol *p)
{
    memset(p, 0, sizeof *p);
    p->exposures_us[0] = 1000;
    p->n_exposures = 1;
    p->frames_per_exposure = 1;
    p->reference_subtraction = 1;
    p->ms_correction = 1;
}

void fw_protocol_from_plan(const struct fw_capture_plan *plan, struct fw_protocol *p)
{
    fw_protocol_default(p);
    if (plan->n_exposures > 0 && plan->n_exposures <= FW_MAX_EXPOSURES) {
        memcpy(p->exposures_us, plan->exposures_us, plan->n_exposures * sizeof(uint32_t));
        p->n_exposures = plan->n_exposures;
    } else {
        p->exposures_us[0] = plan->exposure_us;
    }
    p->frames_per_exposure = plan->frames_per_exposure ? plan->frames_per_exposure : 1;
    p->progress = plan->progress;
    p->progress_ctx = plan->progress_ctx;
    p->stage = plan->stage;
    p->abort_flag = plan->abort_flag;
}

static void progress(const struct fw_protocol *p, int pct)
{
    if (p->progress) p->progress(p->progress_ctx, pct);
}

static int cmp_desc(const void *a, const void *b)
{
    uint32_t x = *(const uint32_t *)a, y = *(const uint32_t *)b;
    return (x < y) - (x > y);
}

/* Spot aperture: twice the unsaturated spot's half-maximum radius plus 3 px. */
static double aperture_from(const pc_frame *f, const pc_frame *d, const pc_settings *s,
                            pc_workspace *ws)
{
    pc_settings q = *s;
    q.refine_center = 0;
    pc_center c;
    if (pc_find_center(f, d, &q, ws, &c) != PC_OK || c.spot_saturated_px > 0) return 0;
    return 2.0 * c.spot_radius_px + 3.0;
}

/* pc_invert rewrites the result; the extinction found before it stays */
static pc_status invert_keeping(const pc_profile *m, const pc_settings *s, const pc_center *c,
                                double r_full, pc_workspace *ws, pc_result *out)
{
    uint32_t keep_flags = out->global_flags;
    int st_measured = out->st_measured;
    double t = out->transmission, te = out->transmission_err, stm = out->st_per_mm,
           ste = out->st_err_per_mm;
    pc_status st = pc_invert(m, s, c, r_full, ws, out);
    out->global_flags |= keep_flags;
    out->st_measured = st_measured;
    out->transmission = t;
    out->transmission_err = te;
    out->st_per_mm = stm;
    out->st_err_per_mm = ste;
    return st;
}

int fw_protocol_run(const struct fw_pair_source *src, const struct fw_protocol *p,
                    const pc_settings *s_in, const struct fw_reference *ref,
                    struct fw_reference *ref_out, pc_workspace *ws, pc_result *out, char *err,
                    size_t err_len)
{
    char msg[256];
    if (pc_settings_check(s_in, msg, sizeof msg) != PC_OK)
        return fw_errf(-EINVAL, err, err_len, "settings: %s", msg);
    if (p->n_exposures < 1 || p->n_exposures > FW_MAX_EXPOSURES)
        return fw_errf(-EINVAL, err, err_len, "%u exposures in the bracket, expected 1 to %d",
                       p->n_exposures, FW_MAX_EXPOSURES);
    if (p->frames_per_exposure < 1 || p->frames_per_exposure > FW_MAX_FRAMES_PER_EXPOSURE)
        return fw_errf(-EINVAL, err, err_len, "%u frames per exposure, expected 1 to %d",
                       p->frames_per_exposure, FW_MAX_FRAMES_PER_EXPOSURE);
    if (ref && !ref->valid) ref = NULL;
    pc_settings s = *s_in;
    uint32_t exp[FW_MAX_EXPOSURES];
    memcpy(exp, p->exposures_us, p->n_exposures * sizeof exp[0]);
    qsort(exp, p->n_exposures, sizeof exp[0], cmp_desc); /* longest first: it finds the centre */
    for (uint32_t i = 0; i + 1 < p->n_exposures; i++)
        if (exp[i] == exp[i + 1] || exp[i + 1] == 0)
            return fw_errf(-EINVAL, err, err_len, "exposure %u us is listed twice or is 0", exp[i]);

    memset(out, 0, sizeof *out);
    pc_center center;
    memset(&center, 0, sizeof center);
    double r_full = 0, r_max = 0, read_noise = s.read_noise_dn;
    double aperture = ref ? ref->aperture_px : 0;
    double spot_sum = 0, spot_var = 0;
    uint32_t spot_frames = 0, spot_sat = 0;
    const uint32_t total = p->n_exposures * p->frames_per_exposure;
    uint32_t done = 0;
    uint64_t px_used = 0, px_sat = 0, px_out = 0;
    progress(p, 0);

    for (uint32_t i = 0; i < p->n_exposures; i++) {
        const int shortest = i + 1 == p->n_exposures;
        for (uint32_t j = 0; j < p->frames_per_exposure; j++) {
            if (p->abort_flag && *p->abort_flag)
                return fw_errf(-ECANCELED, err, err_len, "measurement aborted after %u of %u frames",
                               done, total);
            pc_frame f, d;
            int rc = src->get(src->ctx, exp[i], j, &f, &d, err, err_len);
            if (rc) return rc;
            if (pc_frames_check(&f, &d) != PC_OK)
                return fw_errf(-EINVAL, err, err_len, "frame and dark at %u us differ in size or format",
                               exp[i]);
            if (i == 0 && j == 0) {
                if (read_noise < 0) {
                    double mean, spread;
                    pc_dark_stats(&d, &mean, &spread);
                    read_noise = spread;
                }
                pc_status st = pc_find_center(&f, &d, &s, ws, &center);
                if (s.center_given) {
                    center.x_px = s.center_x_px;
                    center.y_px = s.center_y_px;
                    center.err_px = 0;
                } else if (st != PC_OK && !ref_out) {
                    out->global_flags |= PC_GFLAG_NO_BEAM;
                    out->center = center;
                    return fw_errf(-ENODATA, err, err_len, "pipeline: no beam found in the %u us frame",
                                   exp[i]);
                } else if (st != PC_OK) {
                    /* clear water still shows the spot; without it the reference is useless */
                    return fw_errf(-ENODATA, err, err_len, "reference: no direct spot in the %u us frame",
                                   exp[i]);
                }
                r_full = pc_full_circle_px(center.x_px, center.y_px, f.width, f.height);
                r_max = s.r_max_px > 0 ? s.r_max_px : r_full;
                if (ref) { /* the reference fixes the bins: profiles must line up */
                    r_max = ref->r_max_px;
                    s.bins = ref->bins;
                }
                if (!(r_max >= 1.0)) r_max = 1.0;
            }
            if (j == 0 && i > 0 && !s.center_given) {
                /* the direct spot is what saturates in the shortest exposure, not the longest */
                pc_settings q = s;
                q.refine_center = 0;
                pc_center c2;
                if (pc_find_center(&f, &d, &q, ws, &c2) == PC_OK && c2.spot_radius_px < center.spot_radius_px)
                    center.spot_radius_px = c2.spot_radius_px;
            }
            if (j == 0) pc_annuli_reset(&ws->annuli, r_max, s.bins);
            pc_bin_annuli_add(&f, &d, center.x_px, center.y_px, s.outlier_sigma, s.gain_dn_per_e,
                              read_noise, &ws->annuli);
            if (shortest) {
                if (aperture <= 0) aperture = aperture_from(&f, &d, &s, ws);
                if (aperture > 0) {
                    pc_spot_sum sp;
                    pc_spot_total(&f, &d, center.x_px, center.y_px, aperture, read_noise,
                                  s.gain_dn_per_e, &sp);
                    spot_sum += sp.total_dn / exp[i];
                    spot_var += (sp.err_dn / exp[i]) * (sp.err_dn / exp[i]);
                    spot_sat += sp.saturated;
                    spot_frames++;
                }
            }
            done++;
            progress(p, (int)(90 * done / total));
        }
        for (uint32_t k = 0; k < ws->annuli.bins; k++) {
            px_used += ws->annuli.count[k];
            px_sat += ws->annuli.saturated[k];
            px_out += ws->annuli.outliers[k];
        }
        pc_profile_from_annuli(&ws->annuli, exp[i], &ws->profile);
        if (i == 0) ws->merged = ws->profile;
        else pc_profile_merge(&ws->merged, &ws->profile);
    }
    if (p->stage) p->stage(p->progress_ctx, FW_STAGE_PROCESSING);

    const int spot_ok = spot_frames > 0 && spot_sat == 0;
    double d_us = spot_ok ? spot_sum / spot_frames : 0;
    double d_err = spot_ok ? sqrt(spot_var) / spot_frames : 0;

    if (ref_out) {
        memset(ref_out, 0, sizeof *ref_out);
        ref_out->profile = ws->merged;
        ref_out->spot_measured = spot_ok;
        ref_out->spot_total_dn_per_us = d_us;
        ref_out->spot_total_err = d_err;
        ref_out->aperture_px = aperture;
        ref_out->spot_exposure_us = exp[p->n_exposures - 1];
        ref_out->center_x_px = center.x_px;
        ref_out->center_y_px = center.y_px;
        ref_out->bins = s.bins;
        ref_out->r_max_px = r_max;
        ref_out->valid = spot_ok;
        out->center = center;
        out->spot_dn_per_us = d_us;
        out->spot_err_dn_per_us = d_err;
        out->bins = s.bins;
        progress(p, 100);
        if (!spot_ok)
            return fw_errf(-ENODATA, err, err_len,
                           "reference: the direct spot saturated even at %u us, expected an exposure "
                           "short enough to leave it unsaturated", exp[p->n_exposures - 1]);
        return 0;
    }

    double transmission = 1.0, transmission_err = 0.0;
    if (ref) {
        pc_extinction(d_us, d_err, ref->spot_total_dn_per_us, ref->spot_total_err, s.depth_mm, out);
        if (spot_ok) {
            transmission = out->transmission;
            transmission_err = out->transmission_err;
        }
        if (out->st_measured && s.st_per_mm < 0) s.st_per_mm = out->st_per_mm;
        if (p->reference_subtraction && spot_ok)
            pc_profile_subtract(&ws->merged, &ref->profile, transmission, transmission_err);
    }
    pc_status st = invert_keeping(&ws->merged, &s, &center, r_full, ws, out);
    /* the halo inside the spot's aperture adds to D in the frame, not in clear water: take it
     * out, then redo the extinction and the slant correction that used D */
    if (spot_ok && st == PC_OK && out->fit.ok) {
        double halo, halo_err;
        pc_spot_halo(&s, out, aperture, &halo, &halo_err);
        if (halo > 0 && halo < d_us) {
            d_us -= halo;
            d_err = sqrt(d_err * d_err + halo_err * halo_err);
            if (ref) {
                out->global_flags &= ~(uint32_t)(PC_GFLAG_TOO_CLEAR | PC_GFLAG_TOO_TURBID);
                pc_extinction(d_us, d_err, ref->spot_total_dn_per_us, ref->spot_total_err, s.depth_mm, out);
                if (out->st_measured && s_in->st_per_mm < 0) {
                    s.st_per_mm = out->st_per_mm;
                    st = invert_keeping(&ws->merged, &s, &center, r_full, ws, out);
                }
            }
        }
    }
    out->center = center;
    out->r_full_circle_px = r_full > 0 ? r_full : 0;
    out->read_noise_dn = read_noise;
    out->pixels_used = (uint32_t)(px_used < UINT32_MAX ? px_used : UINT32_MAX);
    out->pixels_saturated = (uint32_t)(px_sat < UINT32_MAX ? px_sat : UINT32_MAX);
    out->pixels_outlier = (uint32_t)(px_out < UINT32_MAX ? px_out : UINT32_MAX);
    if (center.x_px < 0 || center.y_px < 0 || r_full < 0) out->global_flags |= PC_GFLAG_CENTER_OUTSIDE;
    if (!spot_ok) out->global_flags |= PC_GFLAG_SPOT_SATURATED;
    else pc_absolute(&s, d_us, d_err, out);
    /* multiple scattering: ss Z from the absolute scale, else st Z as its upper bound */
    double st_used = s.st_per_mm > 0 ? s.st_per_mm : 0;
    out->tau_s = out->absolute_ok ? out->ss_per_mm * s.depth_mm : st_used * s.depth_mm;
    if (out->tau_s > PC_TAU_THICK) out->global_flags |= PC_GFLAG_MS_THICK;
    else if (p->ms_correction && out->absolute_ok && out->tau_s > PC_TAU_MS_CORRECT &&
             pc_ms_correct(&ws->merged, &s, &center, r_full, d_us, ws, out) == PC_OK) {
        out->global_flags |= PC_GFLAG_MS_CORRECTED;
        pc_absolute(&s, d_us, d_err, out);
    }
    if (!out->fit.ok) out->global_flags |= PC_GFLAG_FIT_FAILED;
    progress(p, 100);
    if (st != PC_OK || out->n_valid == 0) {
        out->global_flags |= PC_GFLAG_NO_HALO;
        return fw_errf(-ENODATA, err, err_len, "pipeline: no valid bin (%u bins, %u exposures)",
                       s.bins, p->n_exposures);
    }
    return 0;
}

/* ---- the reference file ---- */
static int write_ref(FILE *fp, void *ctx, char *err, size_t err_len)
{
    (void)err;
    (void)err_len;
    const struct fw_reference *r = ctx;
    fprintf(fp, "# phasecam clear-water reference, format 1\n");
    fprintf(fp, "bins = %u\nr_max_px = %.17g\nspot_total_dn_per_us = %.17g\n", r->bins, r->r_max_px,
            r->spot_total_dn_per_us);
    fprintf(fp, "spot_total_err = %.17g\naperture_px = %.17g\nspot_exposure_us = %u\n",
            r->spot_total_err, r->aperture_px, r->spot_exposure_us);
    fprintf(fp, "center_x_px = %.17g\ncenter_y_px = %.17g\n", r->center_x_px, r->center_y_px);
    fprintf(fp, "bin,psi_dn_per_us,psi_err_dn_per_us,exposure_us,count,flags\n");
    for (uint32_t k = 0; k < r->bins; k++)
        fprintf(fp, "%u,%.17g,%.17g,%u,%u,%u\n", k, r->profile.psi[k], r->profile.psi_err[k],
                r->profile.exposure_us[k], r->profile.count[k], (unsigned)r->profile.flags[k]);
    return 0;
}

int fw_reference_save(const char *path, const struct fw_reference *ref, char *err, size_t err_len)
{
    if (!ref->valid)
        return fw_errf(-EINVAL, err, err_len, "no valid reference to write to %s", path);
    return fw_atomic_write_file(path, write_ref, (void *)ref, err, err_len);
}

static int header_value(FILE *fp, const char *path, unsigned *line, const char *key, double lo,
                        double hi, double *v, char *err, size_t err_len)
{
    char buf[256], name[64];
    if (!fgets(buf, sizeof buf, fp))
        return fw_errf(-EINVAL, err, err_len, "%s:%u: file ends before '%s'", path, *line + 1, key);
    (*line)++;
    char val[128];
    if (sscanf(buf, "%63s = %127s", name, val) != 2 || strcmp(name, key) != 0 ||
        fw_parse_double(val, v) || !(*v >= lo && *v <= hi))
        return fw_errf(-EINVAL, err, err_len, "%s:%u: expected '%s = <a number from %g to %g>'",
                       path, *line, key, lo, hi);
    return 0;
}

int fw_reference_load(const char *path, struct fw_reference *ref, char *err, size_t err_len)
{
    FILE *fp = fopen(path, "r");
    if (!fp)
        return fw_errf(-errno, err, err_len, "cannot read reference %s: %s", path, strerror(errno));
    memset(ref, 0, sizeof *ref);
    char buf[512];
    unsigned line = 1;
    int rc = 0;
    double bins, v[8];
    if (!fgets(buf, sizeof buf, fp) || strncmp(buf, "# phasecam clear-water reference, format 1", 42)) {
        rc = fw_errf(-EINVAL, err, err_len, "%s:1: not a phasecam reference (format 1)", path);
        goto out;
    }
    static const char *keys[] = {"r_max_px", "spot_total_dn_per_us", "spot_total_err",
                                 "aperture_px", "spot_exposure_us", "center_x_px", "center_y_px"};
    static const double lo[] = {1, 1e-300, 0, 0.5, 1, -1e6, -1e6};
    static const double hi[] = {PC_MAX_FRAME_SIDE, 1e30, 1e30, 1e4, 6e7, 1e6, 1e6};
    if ((rc = header_value(fp, path, &line, "bins", PC_MIN_BINS, PC_MAX_BINS, &bins, err, err_len)))
        goto out;
    for (int i = 0; i < 7; i++)
        if ((rc = header_value(fp, path, &line, keys[i], lo[i], hi[i], &v[i], err, err_len)))
            goto out;
    ref->bins = (uint32_t)bins;
    ref->r_max_px = v[0];
    ref->spot_total_dn_per_us = v[1];
    ref->spot_total_err = v[2];
    ref->aperture_px = v[3];
    ref->spot_exposure_us = (uint32_t)v[4];
    ref->center_x_px = v[5];
    ref->center_y_px = v[6];
    if (!fgets(buf, sizeof buf, fp) || strncmp(buf, "bin,psi_dn_per_us,", 18)) {
        rc = fw_errf(-EINVAL, err, err_len, "%s:%u: expected the column header line", path, line + 1);
        goto out;
    }
    line++;
    ref->profile.bins = ref->bins;
    ref->profile.dr_px = ref->r_max_px / ref->bins;
    for (uint32_t k = 0; k < ref->bins; k++) {
        unsigned idx, e, cnt, fl;
        double psi, pe;
        line++;
        if (!fgets(buf, sizeof buf, fp) ||
            sscanf(buf, "%u,%lf,%lf,%u,%u,%u", &idx, &psi, &pe, &e, &cnt, &fl) != 6 || idx != k ||
            !isfinite(psi) || !isfinite(pe) || pe < 0 || fl > 0xffff) {
            rc = fw_errf(-EINVAL, err, err_len,
                         "%s:%u: expected 'bin,psi,psi_err,exposure_us,count,flags' for bin %u",
                         path, line, k);
            goto out;
        }
        ref->profile.psi[k] = psi;
        ref->profile.psi_err[k] = pe;
        ref->profile.exposure_us[k] = e;
        ref->profile.count[k] = cnt;
        ref->profile.saturated[k] = 0;
        ref->profile.flags[k] = (uint16_t)fl;
    }
    if (fgets(buf, sizeof buf, fp)) {
        rc = fw_errf(-EINVAL, err, err_len, "%s:%u: data after the last bin", path, line + 1);
        goto out;
    }
    ref->spot_measured = 1;
    ref->valid = 1;
out:
    fclose(fp);
    if (rc) memset(ref, 0, sizeof *ref);
    return rc;
}
