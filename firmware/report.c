/* Result files and the terminal table. Never prints NaN or Inf (see report.h). */
#include "report.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <string.h>
#include <time.h>
#include "atomic_file.h"
#include "board.h"
#include "fw_config.h"

/* by bit; a bit no flag uses yet is NULL */
static const char *const bin_flag_names[] = {"in_spot",      "beyond_frame", "low_snr",
                                             "few_pixels",   "not_positive", "saturated",
                                             "edge_of_fit",  "unresolved",   NULL,
                                             "ms_dominated"};
static const char *const global_flag_names[] = {"no_beam",   "center_outside", "all_saturated",
                                                "no_halo",   "fit_failed",     "too_few_radii",
                                                "too_clear", "too_turbid",     "ms_thick",
                                                "ms_corrected", "spot_saturated", "fit_at_bound",
                                                "fit_poor", "dark_above_frame", "slant_uncorrected",
                                                "dense_defects", "looks_like_mosaic"};
#define N_BIN_FLAGS (sizeof bin_flag_names / sizeof bin_flag_names[0])
#define N_GLOBAL_FLAGS (sizeof global_flag_names / sizeof global_flag_names[0])
_Static_assert(PC_FLAG_MS_DOMINATED == 1u << (N_BIN_FLAGS - 1), "bin flag names out of step with pc.h");
_Static_assert(PC_GFLAG_LOOKS_LIKE_MOSAIC == 1u << (N_GLOBAL_FLAGS - 1),
               "global flag names out of step with pc.h");

static const char *flag_name(uint32_t bit, const char *const *names, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (bit == 1u << i)
            return names[i];
    return NULL;
}

const char *fw_bin_flag_name(uint32_t bit) { return flag_name(bit, bin_flag_names, N_BIN_FLAGS); }
const char *fw_global_flag_name(uint32_t bit)
{
    return flag_name(bit, global_flag_names, N_GLOBAL_FLAGS);
}

static uint32_t nbins(const pc_result *r) { return r->bins < PC_MAX_BINS ? r->bins : PC_MAX_BINS; }

int fw_bin_valid(const pc_result *r, uint32_t i)
{
    return i < nbins(r) && r->valid[i] == 1 && isfinite(r->p[i]) && isfinite(r->p_err[i]) &&
           isfinite(r->theta_deg[i]);
}

const char *fw_report_normalisation(const pc_result *r)
{
    if (r->fit.ok)
        return "p is normalised so that the fitted Henyey-Greenstein model integrates to 4*pi over "
               "the sphere (p = data / hg_fit.scale, p_err alike); the HG curve is pc_hg(g, cos theta)";
    return "the Henyey-Greenstein fit failed (hg_fit.ok = 0): p has no 4*pi normalisation through "
           "the fit and is as the pipeline left it";
}

/* Finite numbers as %.9g, anything else as `bad` ("0" or "null"). */
static void put_num(FILE *fp, double v, const char *bad)
{
    if (isfinite(v))
        fprintf(fp, "%.9g", v);
    else
        fputs(bad, fp);
}

static int stream_status(FILE *fp) { return ferror(fp) ? -EIO : 0; }

/* ---- CSV ---- */
static void csv_rows(FILE *fp, const pc_result *r, const char *prefix)
{
    for (uint32_t i = 0; i < nbins(r); i++) {
        fputs(prefix, fp);
        put_num(fp, r->theta_deg[i], "0");
        fputc(',', fp);
        put_num(fp, r->p[i], "0");
        fputc(',', fp);
        put_num(fp, r->p_err[i], "0");
        fprintf(fp, ",%d,", fw_bin_valid(r, i));
        put_num(fp, r->resolution_deg[i], "0");
        fputc('\n', fp);
    }
}

int fw_report_write_csv(FILE *fp, const pc_result *r)
{
    fputs("theta_deg,p,p_err,valid,resolution_deg\n", fp);
    csv_rows(fp, r, "");
    return stream_status(fp);
}

/* A channel's colour: its Bayer channel, or light_colors' colour (both PC_CH_*). */
static uint32_t chan_id(const struct fw_channels *c, uint32_t ch)
{
    return c->light_sequence && ch < PC_MAX_CHANNELS ? c->channel[ch] : ch;
}
static const char *chan_name(const struct fw_channels *c, uint32_t ch)
{
    return pc_channel_name(chan_id(c, ch));
}

int fw_report_write_csv_channels(FILE *fp, const struct fw_channels *c)
{
    if (c->n <= 1) return fw_report_write_csv(fp, c->r[0]);
    fputs("channel,theta_deg,p,p_err,valid,resolution_deg\n", fp);
    for (uint32_t ch = 0; ch < c->n; ch++) {
        char prefix[8];
        snprintf(prefix, sizeof prefix, "%s,", chan_name(c, ch));
        csv_rows(fp, c->r[ch], prefix);
    }
    return stream_status(fp);
}

/* ---- JSON ---- */
/* Length of the valid UTF-8 sequence at s, 0 if none. */
static size_t utf8_len(const unsigned char *s)
{
    size_t n;
    unsigned c = s[0];
    if (c < 0x80)
        return 1;
    if (c >= 0xc2 && c <= 0xdf)
        n = 2;
    else if (c >= 0xe0 && c <= 0xef)
        n = 3;
    else if (c >= 0xf0 && c <= 0xf4)
        n = 4;
    else
        return 0;
    for (size_t i = 1; i < n; i++)
        if ((s[i] & 0xc0) != 0x80)
            return 0;
    if ((c == 0xe0 && s[1] < 0xa0) || (c == 0xed && s[1] > 0x9f) || (c == 0xf0 && s[1] < 0x90) ||
        (c == 0xf4 && s[1] > 0x8f))
        return 0; /* overlong, surrogate or past U+10FFFF */
    return n;
}

/* A JSON string; bytes that are not UTF-8 become U+FFFD. NULL is null. */
static void put_str(FILE *fp, const char *s)
{
    if (!s) {
        fputs("null", fp);
        return;
    }
    fputc('"', fp);
    for (const unsigned char *p = (const unsigned char *)s; *p;) {
        if (*p == '"' || *p == '\\') {
            fprintf(fp, "\\%c", *p++);
        } else if (*p < 0x20) {
            fprintf(fp, "\\u%04x", *p++);
        } else {
            size_t n = utf8_len(p);
            if (n == 0) {
                fputs("\\ufffd", fp);
                p++;
            } else {
                fwrite(p, 1, n, fp);
                p += n;
            }
        }
    }
    fputc('"', fp);
}

int fw_label_check(const char *label, char *err, size_t err_len)
{
    size_t len = strlen(label);
    if (len == 0 || len > FW_LABEL_MAX)
        return fw_errf(-EINVAL, err, err_len, "label of %zu bytes, expected 1 to %d bytes of text",
                       len, FW_LABEL_MAX);
    for (const unsigned char *p = (const unsigned char *)label; *p;) {
        size_t n = utf8_len(p);
        size_t at = (size_t)(p - (const unsigned char *)label);
        if (n == 0)
            return fw_errf(-EINVAL, err, err_len, "label: byte %zu (0x%02x) is not UTF-8, expected "
                           "printable UTF-8 text", at, *p);
        /* C0, DEL and C1 controls */
        if (*p < 0x20 || *p == 0x7f || (p[0] == 0xc2 && p[1] < 0xa0))
            return fw_errf(-EINVAL, err, err_len, "label: a control character at byte %zu, expected "
                           "printable UTF-8 text", at);
        p += n;
    }
    return 0;
}

void fw_report_utc_now(char *buf, size_t n)
{
    time_t t = time(NULL);
    struct tm tm;
    if (!gmtime_r(&t, &tm) || !strftime(buf, n, "%Y-%m-%dT%H:%M:%SZ", &tm))
        snprintf(buf, n, "unknown");
}

static void key(FILE *fp, const char *indent, const char *k)
{
    fprintf(fp, "%s\"%s\": ", indent, k);
}

static void kv_num(FILE *fp, const char *indent, const char *k, double v, int last)
{
    key(fp, indent, k);
    put_num(fp, v, "null");
    fputs(last ? "\n" : ",\n", fp);
}

static void kv_uint(FILE *fp, const char *indent, const char *k, unsigned long long v, int last)
{
    key(fp, indent, k);
    fprintf(fp, "%llu%s", v, last ? "\n" : ",\n");
}

static void kv_str(FILE *fp, const char *indent, const char *k, const char *v, int last)
{
    key(fp, indent, k);
    put_str(fp, v);
    fputs(last ? "\n" : ",\n", fp);
}

enum arr { A_THETA, A_P, A_P_ERR, A_R, A_VALID, A_FLAGS, A_BETA, A_BETA_ERR, A_RESOLUTION, A_P_SYS,
           A_OUTLIERS };

static void kv_array(FILE *fp, const pc_result *r, const char *k, enum arr which)
{
    key(fp, "  ", k);
    fputc('[', fp);
    for (uint32_t i = 0; i < nbins(r); i++) {
        if (i)
            fputs(i % 8 ? ", " : ",\n    ", fp);
        switch (which) {
        case A_THETA: put_num(fp, r->theta_deg[i], "0"); break;
        case A_P: put_num(fp, r->p[i], "0"); break;
        case A_P_ERR: put_num(fp, r->p_err[i], "0"); break;
        case A_R: put_num(fp, r->r_px[i], "0"); break;
        case A_VALID: fprintf(fp, "%d", fw_bin_valid(r, i)); break;
        case A_FLAGS: fprintf(fp, "%u", (unsigned)r->flags[i]); break;
        case A_BETA: put_num(fp, r->beta_per_mm_sr[i], "0"); break;
        case A_BETA_ERR: put_num(fp, r->beta_err_per_mm_sr[i], "0"); break;
        case A_RESOLUTION: put_num(fp, r->resolution_deg[i], "0"); break;
        case A_P_SYS: put_num(fp, r->p_sys_ms[i], "0"); break;
        case A_OUTLIERS: fprintf(fp, "%u", (unsigned)r->outliers[i]); break;
        }
    }
    fputs("],\n", fp);
}

/* The band of p's correlation matrix: a row per valid bin k, [k, c(k, k+1), ..., c(k, k+m)] up
 * to the last bin whose window shares data with k's (zero beyond) or CORRELATION_MAX_LAG bins
 * (wide windows at many bins would make megabytes); null where bin l has no p. */
#define CORRELATION_MAX_LAG 64u
static void put_correlation(FILE *fp, const pc_result *r)
{
    key(fp, "  ", "p_correlation");
    fputs("{\n    \"what\": \"correlation of the statistical errors (p_err) of p between bin k and the "
          "bins after it; each row is [k, c(k,k+1), c(k,k+2), ...] up to the last bin whose "
          "derivative window shares data with k's, zero beyond, or 64 bins at most; the matrix is "
          "symmetric; "
          "p_sys_ms is fully correlated across bins on top of it\",\n    \"rows\": [", fp);
    int first = 1;
    for (uint32_t k = 0; k < nbins(r); k++) {
        if (!fw_bin_valid(r, k))
            continue;
        fprintf(fp, "%s\n      [%u", first ? "" : ",", (unsigned)k);
        first = 0;
        uint32_t reach = pc_correlation_reach(r, k);
        if (reach > k + CORRELATION_MAX_LAG)
            reach = k + CORRELATION_MAX_LAG;
        for (uint32_t l = k + 1; l <= reach; l++) {
            double c = pc_correlation(r, k, l);
            if (isfinite(c))
                fprintf(fp, ", %.4f", c);
            else
                fputs(", null", fp);
        }
        fputc(']', fp);
    }
    fputs("\n    ]\n  },\n", fp);
}

/* The document's head: version, ids, time, label, inputs. */
static void json_head(FILE *fp, const struct fw_report_meta *meta)
{
    const char *I = "  ", *II = "    ";
    fputs("{\n", fp);
    kv_str(fp, I, "phasecam_version", FW_VERSION, 0);
    if (meta->measurement_id)
        kv_str(fp, I, "measurement_id", meta->measurement_id, 0);
    char now[32];
    fw_report_utc_now(now, sizeof now);
    kv_str(fp, I, "time_utc", meta->time_utc ? meta->time_utc : now, 0);
    kv_str(fp, I, "label", meta->label, 0);
    kv_str(fp, I, "command", meta->command, 0);
    key(fp, I, "inputs");
    fputs("{\n", fp);
    kv_str(fp, II, "frame", meta->frame_path, 0);
    kv_str(fp, II, "dark", meta->dark_path, 0);
    key(fp, II, "files");
    fputc('[', fp);
    for (uint32_t i = 0; i < meta->n_files && meta->files; i++) {
        const struct fw_report_file *f = &meta->files[i];
        fputs(i ? ",\n      {\"role\": " : "\n      {\"role\": ", fp);
        put_str(fp, f->role);
        fputs(", \"path\": ", fp);
        put_str(fp, f->path);
        if (f->exposure_us)
            fprintf(fp, ", \"exposure_us\": %u", (unsigned)f->exposure_us);
        else
            fputs(", \"exposure_us\": null", fp);
        fputs(", \"sha256\": ", fp);
        put_str(fp, f->sha256);
        fputc('}', fp);
    }
    fputs(meta->n_files && meta->files ? "\n    ],\n" : "],\n", fp);
    kv_str(fp, II, "board", meta->board_path, 0);
    kv_str(fp, II, "board_sha256", meta->board_sha256, 0);
    kv_str(fp, II, "scene", meta->scene_path, 0);
    kv_uint(fp, II, "width_px", meta->width_px, 0);
    kv_uint(fp, II, "height_px", meta->height_px, 0);
    kv_num(fp, II, "saturation_dn", meta->saturation_dn, 1);
    fputs("  },\n", fp);
}

/* What one measurement (one channel) holds, from normalisation to read_noise_dn; I and II the
 * indents of its keys and of their objects' keys; last: no comma after it. */
static void json_measurement(FILE *fp, const pc_result *r, const char *I, const char *II, int last)
{
    uint32_t n_valid = 0;
    for (uint32_t i = 0; i < nbins(r); i++)
        n_valid += (uint32_t)fw_bin_valid(r, i);
    kv_str(fp, I, "normalisation", fw_report_normalisation(r), 0);
    kv_uint(fp, I, "bins", nbins(r), 0);
    kv_uint(fp, I, "n_valid", n_valid, 0);
    kv_num(fp, I, "dr_px", r->dr_px, 0);
    kv_num(fp, I, "r_max_px", r->r_max_px, 0);
    kv_num(fp, I, "r_full_circle_px", r->r_full_circle_px, 0);
    kv_array(fp, r, "theta_deg", A_THETA);
    kv_array(fp, r, "p", A_P);
    kv_array(fp, r, "p_err", A_P_ERR);
    kv_array(fp, r, "p_sys_ms", A_P_SYS);
    kv_array(fp, r, "valid", A_VALID);
    kv_array(fp, r, "resolution_deg", A_RESOLUTION);
    kv_num(fp, I, "independent_bins", r->independent_bins, 0);
    put_correlation(fp, r);
    kv_array(fp, r, "r_px", A_R);
    kv_array(fp, r, "flags", A_FLAGS);
    key(fp, I, "flag_bits");
    fputs("{", fp);
    for (size_t i = 0, first = 1; i < N_BIN_FLAGS; i++)
        if (bin_flag_names[i]) {
            fprintf(fp, "%s\"%s\": %u", first ? "" : ", ", bin_flag_names[i], 1u << i);
            first = 0;
        }
    fputs("},\n", fp);

    key(fp, I, "center");
    fputs("{\n", fp);
    kv_num(fp, II, "x_px", r->center.x_px, 0);
    kv_num(fp, II, "y_px", r->center.y_px, 0);
    kv_num(fp, II, "err_px", r->center.err_px, 0);
    kv_uint(fp, II, "found", r->center.found ? 1 : 0, 1);
    fputs("  },\n", fp);
    key(fp, I, "spot");
    fputs("{\n", fp);
    kv_num(fp, II, "radius_px", r->center.spot_radius_px, 0);
    kv_num(fp, II, "peak_dn", r->center.spot_peak_dn, 0);
    kv_num(fp, II, "total_dn", r->center.spot_total_dn, 0);
    kv_uint(fp, II, "saturated_px", r->center.spot_saturated_px, 1);
    fputs("  },\n", fp);
    key(fp, I, "hg_fit");
    fputs("{\n", fp);
    kv_num(fp, II, "g", r->fit.g, 0);
    kv_num(fp, II, "g_err", r->fit.g_err, 0);
    kv_num(fp, II, "chi2_red", r->fit.chi2_red, 0);
    kv_num(fp, II, "scale", r->fit.scale, 0);
    kv_uint(fp, II, "n_bins", r->fit.n_bins, 0);
    kv_uint(fp, II, "at_bound", r->fit.ok && r->fit.at_bound ? 1 : 0, 0);
    kv_num(fp, II, "g_sys_ms", r->fit.g_sys_ms, 0);
    kv_str(fp, II, "method", r->fit.generalised ? "generalised" : "weighted", 0);
    kv_uint(fp, II, "ok", r->fit.ok ? 1 : 0, 1);
    fputs("  },\n", fp);
    key(fp, I, "tthg_fit");
    fputs("{\n", fp);
    kv_num(fp, II, "g1", r->fit2.g1, 0);
    kv_num(fp, II, "g1_err", r->fit2.g1_err, 0);
    kv_num(fp, II, "g2", r->fit2.g2, 0);
    kv_num(fp, II, "g2_err", r->fit2.g2_err, 0);
    kv_num(fp, II, "w", r->fit2.w, 0);
    kv_num(fp, II, "w_err", r->fit2.w_err, 0);
    kv_num(fp, II, "chi2_red", r->fit2.chi2_red, 0);
    kv_num(fp, II, "scale", r->fit2.scale, 0);
    kv_uint(fp, II, "n_bins", r->fit2.n_bins, 0);
    kv_uint(fp, II, "improves_on_hg", r->fit2.improves_on_hg ? 1 : 0, 0);
    kv_uint(fp, II, "determined", r->fit2.determined ? 1 : 0, 0);
    kv_uint(fp, II, "ok", r->fit2.ok ? 1 : 0, 1);
    fputs("  },\n", fp);
    key(fp, I, "global_flags");
    fputc('[', fp);
    int first = 1;
    for (size_t i = 0; i < 32; i++) {
        uint32_t bit = 1u << i;
        if (!(r->global_flags & bit))
            continue;
        const char *name = fw_global_flag_name(bit);
        fputs(first ? "" : ", ", fp);
        if (name)
            put_str(fp, name);
        else
            fprintf(fp, "\"bit%zu\"", i);
        first = 0;
    }
    fputs("],\n", fp);
    kv_uint(fp, I, "global_flags_value", r->global_flags, 0);
    key(fp, I, "extinction");
    fputs("{\n", fp);
    kv_uint(fp, II, "measured", r->st_measured ? 1 : 0, 0);
    kv_num(fp, II, "transmission", r->transmission, 0);
    kv_num(fp, II, "transmission_err", r->transmission_err, 0);
    kv_num(fp, II, "st_per_mm", r->st_measured ? r->st_per_mm : NAN, 0);
    kv_num(fp, II, "st_err_per_mm", r->st_measured ? r->st_err_per_mm : NAN, 1);
    fputs("  },\n", fp);
    kv_num(fp, I, "tau_s", r->tau_s, 0);
    key(fp, I, "absolute");
    fputs("{\n", fp);
    kv_uint(fp, II, "ok", r->absolute_ok ? 1 : 0, 0);
    kv_num(fp, II, "spot_dn_per_us", r->spot_dn_per_us, 0);
    kv_num(fp, II, "spot_err_dn_per_us", r->spot_err_dn_per_us, 0);
    kv_num(fp, II, "ss_per_mm", r->absolute_ok ? r->ss_per_mm : NAN, 0);
    kv_num(fp, II, "ss_err_per_mm", r->absolute_ok ? r->ss_err_per_mm : NAN, 0);
    kv_num(fp, II, "ss_sys_ms_per_mm", r->absolute_ok ? r->ss_sys_ms_per_mm : NAN, 0);
    kv_num(fp, II, "ss_cone_per_mm", r->absolute_ok ? r->ss_cone_per_mm : NAN, 0);
    kv_num(fp, II, "ss_cone_err_per_mm", r->absolute_ok ? r->ss_cone_err_per_mm : NAN, 0);
    kv_num(fp, II, "cone_min_deg", r->cone_min_deg, 0);
    kv_num(fp, II, "cone_max_deg", r->cone_max_deg, 1);
    fputs("  },\n", fp);
    if (r->absolute_ok) {
        kv_array(fp, r, "beta_per_mm_sr", A_BETA);
        kv_array(fp, r, "beta_err_per_mm_sr", A_BETA_ERR);
    }
    key(fp, I, "pixels");
    fputs("{\n", fp);
    kv_uint(fp, II, "used", r->pixels_used, 0);
    kv_uint(fp, II, "saturated", r->pixels_saturated, 0);
    kv_uint(fp, II, "outliers", r->pixels_outlier, 1);
    fputs("  },\n", fp);
    kv_array(fp, r, "outliers_per_bin", A_OUTLIERS);
    kv_num(fp, I, "read_noise_dn", r->read_noise_dn, last);
}

/* The settings, and the document's end. */
static int json_settings(FILE *fp, const pc_settings *s)
{
    const char *I = "  ", *II = "    ";
    key(fp, I, "settings");
    fputs("{\n", fp);
    kv_num(fp, II, "depth_mm", s->depth_mm, 0);
    kv_num(fp, II, "pixel_mm", s->pixel_mm, 0);
    kv_uint(fp, II, "bins", s->bins, 0);
    kv_num(fp, II, "r_max_px", s->r_max_px, 0);
    kv_num(fp, II, "st_per_mm", s->st_per_mm, 0);
    kv_uint(fp, II, "center_given", s->center_given ? 1 : 0, 0);
    kv_num(fp, II, "center_x_px", s->center_x_px, 0);
    kv_num(fp, II, "center_y_px", s->center_y_px, 0);
    kv_num(fp, II, "outlier_sigma", s->outlier_sigma, 0);
    kv_num(fp, II, "gain_dn_per_e", s->gain_dn_per_e, 0);
    kv_num(fp, II, "read_noise_dn", s->read_noise_dn, 0);
    kv_num(fp, II, "snr_min", s->snr_min, 0);
    kv_uint(fp, II, "deriv_half_width", s->deriv_half_width, 0);
    kv_num(fp, II, "deriv_rel_err", s->deriv_rel_err, 0);
    kv_num(fp, II, "deriv_bias_sigma", s->deriv_bias_sigma, 0);
    kv_uint(fp, II, "exact_geometry", s->exact_geometry ? 1 : 0, 0);
    kv_uint(fp, II, "slant_iterations", s->slant_iterations > 0 ? (unsigned)s->slant_iterations : 0,
            0);
    kv_uint(fp, II, "refine_center", s->refine_center ? 1 : 0, 0);
    kv_num(fp, II, "spot_margin_px", s->spot_margin_px, 0);
    kv_uint(fp, II, "robust_annuli", s->robust_annuli ? 1 : 0, s->cfa == PC_CFA_MONO);
    int lit = -1; /* a light of one primary on a colour sensor: the channel measured */
    for (int ch = 0; ch < PC_MAX_CHANNELS; ch++)
        if (s->lit_channels == 1u << ch) lit = ch;
    if (s->cfa != PC_CFA_MONO)
        kv_str(fp, II, "cfa", pc_cfa_name(s->cfa), lit < 0);
    if (s->cfa != PC_CFA_MONO && lit >= 0)
        kv_str(fp, II, "lit_channel", pc_channel_name((uint32_t)lit), 1);
    fputs("  }\n}\n", fp);
    return stream_status(fp);
}

int fw_report_write_json(FILE *fp, const pc_result *r, const pc_settings *s,
                         const struct fw_report_meta *meta)
{
    static const struct fw_report_meta none = {0};
    json_head(fp, meta ? meta : &none);
    json_measurement(fp, r, "  ", "    ", 0);
    return json_settings(fp, s);
}

int fw_report_write_json_channels(FILE *fp, const struct fw_channels *c, const pc_settings *s,
                                  const struct fw_report_meta *meta)
{
    if (c->n <= 1 && c->cfa != PC_CFA_MONO && s) { /* one channel of a colour frame (lit) */
        pc_settings q = *s;
        q.cfa = c->cfa;
        q.lit_channels = c->lit_channels;
        return fw_report_write_json(fp, c->r[0], &q, meta);
    }
    if (c->n <= 1) return fw_report_write_json(fp, c->r[0], s, meta);
    static const struct fw_report_meta none = {0};
    json_head(fp, meta ? meta : &none);
    kv_str(fp, "  ", "cfa", pc_cfa_name(c->cfa), 0);
    if (c->light_sequence) {
        char list[32] = "";
        for (uint32_t ch = 0; ch < c->n; ch++)
            fw_join(list, sizeof list, ",", fw_light_color_name(c->channel[ch]));
        kv_str(fp, "  ", "light_colors", list, 0);
    }
    kv_uint(fp, "  ", "n_channels", c->n, 0);
    key(fp, "  ", "channels");
    fputs("{\n", fp);
    for (uint32_t ch = 0; ch < c->n; ch++) {
        key(fp, "    ", chan_name(c, ch));
        fputs("{\n", fp);
        json_measurement(fp, c->r[ch], "      ", "        ", 1);
        fputs(ch + 1 < c->n ? "    },\n" : "    }\n", fp);
    }
    fputs("  },\n", fp);
    return json_settings(fp, s);
}

static const char *fmt(char *buf, size_t n, const char *f, double v)
{
    if (isfinite(v))
        snprintf(buf, n, f, v);
    else
        snprintf(buf, n, "-");
    return buf;
}

/* ---- SVG ---- */
/* The plot on the left, a column of text on the right. Every text sits on its own row of the
 * column, or at an axis tick at least one label's size from the next, so no two can overlap;
 * each text's box (from its length at a generous glyph width) is kept for the tests. */
#define SVG_W 1000.0
#define SVG_H 540.0
#define PLOT_L 80.0
#define PLOT_T 44.0
#define PLOT_W 560.0
#define PLOT_H 430.0
#define PANEL_X 668.0
#define PANEL_W (SVG_W - PANEL_X - 12.0)
#define PANEL_FONT 12.0
#define PANEL_ROW 17.0

static struct fw_svg_box svg_boxes[FW_SVG_MAX_BOXES];
static unsigned svg_n_boxes;

unsigned fw_report_svg_boxes(const struct fw_svg_box **boxes)
{
    *boxes = svg_boxes;
    return svg_n_boxes;
}

/* An upper bound on a glyph's advance in em in DejaVu Sans (Debian's sans-serif, among the
 * widest): W, M, m, w about 1.0, other capitals 0.79, = + < > 0.84, lower case and digits 0.64;
 * anything not ASCII counts as a full em (CJK is 1.0). Bold is at most 12 % wider. */
static double glyph_em(const unsigned char *c)
{
    if (*c >= 0x80) return 1.0;
    if (strchr("WMmw@%", *c)) return 1.0;
    if (strchr("=+<>~^#&", *c)) return 0.84;
    if (*c >= 'A' && *c <= 'Z') return 0.79;
    if (strchr("ijl.,:;'|! ", *c)) return 0.33;
    return 0.64;
}

static int is_bold(const char *attrs) { return attrs && strstr(attrs, "bold"); }

/* The width bound of s at size px: per code point (continuation bytes not counted). */
static double text_width(const char *s, double size, int bold)
{
    double em = 0;
    for (const unsigned char *p = (const unsigned char *)s; *p; p++)
        if ((*p & 0xc0) != 0x80)
            em += glyph_em(p);
    return em * size * (bold ? 1.12 : 1.0);
}

static void box_add(double x0, double y0, double x1, double y1, const char *what)
{
    if (svg_n_boxes >= FW_SVG_MAX_BOXES)
        return;
    struct fw_svg_box *b = &svg_boxes[svg_n_boxes++];
    *b = (struct fw_svg_box){x0, y0, x1, y1, ""};
    snprintf(b->text, sizeof b->text, "%s", what);
}

/* Text for XML: & < > " escaped, control bytes and what is not UTF-8 as U+FFFD. */
static void put_xml(FILE *fp, const char *s)
{
    for (const unsigned char *p = (const unsigned char *)s; *p;) {
        size_t n = utf8_len(p);
        if (*p == '&') fputs("&amp;", fp);
        else if (*p == '<') fputs("&lt;", fp);
        else if (*p == '>') fputs("&gt;", fp);
        else if (*p == '"') fputs("&quot;", fp);
        else if (*p < 0x20 || *p == 0x7f || n == 0) fputs("\xef\xbf\xbd", fp);
        else {
            fwrite(p, 1, n, fp);
            p += n;
            continue;
        }
        p++;
    }
}

enum anchor { A_START, A_MIDDLE, A_END };

/* One line of text at baseline y; its box is registered. */
static void svg_text(FILE *fp, double x, double y, enum anchor an, double size, const char *attrs,
                     const char *s)
{
    static const char *const names[] = {"start", "middle", "end"};
    double w = text_width(s, size, is_bold(attrs)), x0 = an == A_START ? x : an == A_MIDDLE ? x - w / 2 : x - w;
    box_add(x0, y - 0.8 * size, x0 + w, y + 0.25 * size, s);
    fprintf(fp, "<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"%s\" font-size=\"%.0f\"%s%s>", x, y,
            names[an], size, attrs ? " " : "", attrs ? attrs : "");
    put_xml(fp, s);
    fputs("</text>\n", fp);
}

/* A step of 1, 2 or 5 times a power of ten giving about `ticks` intervals over span. */
static double nice_step(double span, double ticks)
{
    double raw = span / ticks, mag = pow(10.0, floor(log10(raw)));
    const double m[] = {1.0, 2.0, 5.0, 10.0};
    for (int i = 0; i < 4; i++)
        if (m[i] * mag >= raw)
            return m[i] * mag;
    return 10.0 * mag;
}

struct axes {
    double x_max, dec_lo, dec_hi;
};

static double sx(const struct axes *a, double t) { return PLOT_L + PLOT_W * t / a->x_max; }
static double sy(const struct axes *a, double v)
{
    return PLOT_T + PLOT_H * (a->dec_hi - log10(v)) / (a->dec_hi - a->dec_lo);
}

/* A bin the plot shows: valid with p > 0. */
static int plotted(const pc_result *r, uint32_t i) { return fw_bin_valid(r, i) && r->p[i] > 0.0; }

static int fit_drawable(const pc_result *r)
{
    return r->fit.ok && isfinite(r->fit.g) && fabs(r->fit.g) < 1.0;
}

/* The two-term curve is drawn when its parameters are measured. */
static int tthg_drawable(const pc_result *r)
{
    return r->fit2.ok && r->fit2.determined && isfinite(r->fit2.scale) && r->fit2.scale > 0 &&
           fabs(r->fit2.g1) < 1.0 && fabs(r->fit2.g2) < 1.0 && isfinite(r->fit2.w);
}

static void svg_axes(FILE *fp, const struct axes *a)
{
    char s[64];
    fprintf(fp, "<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" fill=\"none\" "
                "stroke=\"#000\"/>\n", PLOT_L, PLOT_T, PLOT_W, PLOT_H);
    double step = nice_step(a->x_max, 6.0);
    for (int k = 0;; k++) {
        double t = k * step;
        if (t > a->x_max * (1.0 + 1e-9))
            break;
        double x = sx(a, t);
        fprintf(fp, "<line x1=\"%.2f\" y1=\"%.1f\" x2=\"%.2f\" y2=\"%.1f\" stroke=\"#ddd\"/>\n", x,
                PLOT_T, x, PLOT_T + PLOT_H);
        fprintf(fp, "<line x1=\"%.2f\" y1=\"%.1f\" x2=\"%.2f\" y2=\"%.1f\" stroke=\"#000\"/>\n", x,
                PLOT_T + PLOT_H, x, PLOT_T + PLOT_H + 5);
        snprintf(s, sizeof s, "%g", t);
        svg_text(fp, x, PLOT_T + PLOT_H + 20, A_MIDDLE, 13, NULL, s);
    }
    for (int d = (int)a->dec_lo; d <= (int)a->dec_hi; d++) {
        double y = sy(a, pow(10.0, d));
        fprintf(fp, "<line x1=\"%.1f\" y1=\"%.2f\" x2=\"%.1f\" y2=\"%.2f\" stroke=\"#ddd\"/>\n",
                PLOT_L, y, PLOT_L + PLOT_W, y);
        fprintf(fp, "<line x1=\"%.1f\" y1=\"%.2f\" x2=\"%.1f\" y2=\"%.2f\" stroke=\"#000\"/>\n",
                PLOT_L - 6, y, PLOT_L, y);
        /* 10 with the exponent raised 7 px in 10 px type */
        snprintf(s, sizeof s, "%d", d);
        double w = text_width("10", 13, 0) + text_width(s, 10, 0), x1 = PLOT_L - 9;
        snprintf(s, sizeof s, "10^%d", d);
        box_add(x1 - w, y + 4 - 0.8 * 13 - 7, x1, y + 4 + 0.25 * 13, s);
        fprintf(fp, "<text x=\"%.1f\" y=\"%.2f\" text-anchor=\"end\">10<tspan dy=\"-7\" "
                    "font-size=\"10\">%d</tspan></text>\n", x1, y + 4, d);
        for (int m = 2; m <= 9 && d < (int)a->dec_hi; m++) {
            double ym = sy(a, m * pow(10.0, d));
            fprintf(fp, "<line x1=\"%.1f\" y1=\"%.2f\" x2=\"%.1f\" y2=\"%.2f\" stroke=\"#000\"/>\n",
                    PLOT_L - 3, ym, PLOT_L, ym);
        }
    }
    svg_text(fp, PLOT_L + PLOT_W / 2, SVG_H - 18, A_MIDDLE, 13, NULL, "scattering angle θ (deg)");
    /* the y title turned a quarter: its box is the text's, turned */
    const char *yt = "p(θ), 4π over the sphere";
    double w = text_width(yt, 13, 0), cy = PLOT_T + PLOT_H / 2;
    box_add(22 - 0.8 * 13, cy - w / 2, 22 + 0.25 * 13, cy + w / 2, yt);
    fprintf(fp, "<text transform=\"translate(22,%.1f) rotate(-90)\" text-anchor=\"middle\">%s</text>\n",
            cy, yt);
}

/* The text column: rows top to bottom, long texts wrapped at a blank or comma. */
struct panel {
    FILE *fp;
    double y;
};

static void panel_row(struct panel *p, double size, const char *attrs, const char *s)
{
    char line[256];
    while (*s) {
        /* the longest prefix within the column, cut after a blank or comma if any */
        size_t bytes = 0, cut = 0;
        double w = 0;
        while (s[bytes] && bytes + 4 < sizeof line) {
            size_t n = utf8_len((const unsigned char *)s + bytes);
            if (n == 0) n = 1;
            double gw = glyph_em((const unsigned char *)s + bytes) * size * (is_bold(attrs) ? 1.12 : 1.0);
            if (bytes > 0 && w + gw > PANEL_W) break;
            w += gw;
            bytes += n;
            if (s[bytes - 1] == ' ' || s[bytes - 1] == ',') cut = bytes;
        }
        if (s[bytes] && cut > 0) bytes = cut;
        memcpy(line, s, bytes);
        line[bytes] = '\0';
        p->y += size + 5.0 > PANEL_ROW ? size + 5.0 : PANEL_ROW;
        svg_text(p->fp, PANEL_X, p->y, A_START, size, attrs, line);
        s += bytes;
        while (*s == ' ') s++;
    }
}

static void panel_printf(struct panel *p, const char *f, ...) FW_PRINTF(2, 3);
static void panel_printf(struct panel *p, const char *f, ...)
{
    char s[512];
    va_list ap;
    va_start(ap, f);
    vsnprintf(s, sizeof s, f, ap);
    va_end(ap);
    panel_row(p, PANEL_FONT, NULL, s);
}

/* value ± error with its unit, or "not measured" and why */
static void panel_value(struct panel *p, const char *name, int measured, double v, double e,
                        const char *f, const char *unit, const char *why)
{
    char a[32], b[32];
    if (measured && isfinite(v)) {
        snprintf(a, sizeof a, f, v);
        if (isfinite(e)) snprintf(b, sizeof b, "%.2g", e);
        panel_printf(p, "%s = %s%s%s%s", name, a, isfinite(e) ? " ± " : "", isfinite(e) ? b : "", unit);
    } else {
        panel_printf(p, "%s: not measured (%s)", name, why);
    }
}

/* The legend's sample glyph at the start of the next row, then its text beside it. */
enum glyph { G_POINT, G_HG, G_TTHG, G_RANGE };
static void panel_legend(struct panel *p, enum glyph g, const char *s)
{
    double y = p->y + PANEL_ROW, x = PANEL_X, mid = y - 4.0;
    switch (g) {
    case G_POINT:
        fprintf(p->fp, "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#1f77b4\"/>"
                       "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"2.2\" fill=\"#1f77b4\"/>\n",
                x + 12, mid - 6, x + 12, mid + 6, x + 12, mid);
        break;
    case G_HG:
        fprintf(p->fp, "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#d62728\" "
                       "stroke-width=\"1.5\"/>\n", x, mid, x + 24, mid);
        break;
    case G_TTHG:
        fprintf(p->fp, "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#2ca02c\" "
                       "stroke-width=\"1.5\" stroke-dasharray=\"6 3\"/>\n", x, mid, x + 24, mid);
        break;
    case G_RANGE:
        fprintf(p->fp, "<rect x=\"%.1f\" y=\"%.1f\" width=\"24\" height=\"10\" fill=\"#e8f3e8\" "
                       "stroke=\"#9c9\"/>\n", x, mid - 5);
        break;
    }
    p->y = y;
    svg_text(p->fp, x + 32, y, A_START, PANEL_FONT, NULL, s);
}

static void svg_curve(FILE *fp, const pc_result *r, const struct axes *a, int two_term)
{
    fprintf(fp, "<polyline fill=\"none\" stroke=\"%s\" stroke-width=\"1.5\"%s points=\"",
            two_term ? "#2ca02c" : "#d62728", two_term ? " stroke-dasharray=\"6 3\"" : "");
    const int samples = 400;
    double y_floor = PLOT_T + PLOT_H + 20.0, y_ceil = PLOT_T - 20.0;
    for (int k = 0, first = 1; k <= samples; k++) {
        double t = a->x_max * k / samples, c = cos(t * M_PI / 180.0);
        double v = two_term ? r->fit2.scale * (r->fit2.w * pc_hg(r->fit2.g1, c) +
                                               (1 - r->fit2.w) * pc_hg(r->fit2.g2, c))
                            : pc_hg(r->fit.g, c);
        double y = v > 0 ? sy(a, v) : y_floor;
        if (!isfinite(y))
            continue;
        y = fmin(fmax(y, y_ceil), y_floor); /* the clip path hides what is past the frame */
        fprintf(fp, "%s%.2f,%.2f", first ? "" : " ", sx(a, t), y);
        first = 0;
    }
    fputs("\"/>\n", fp);
}

static void svg_panel(FILE *fp, const pc_result *r, const struct fw_report_meta *meta, double t_lo,
                      double t_hi, uint32_t n)
{
    struct panel p = {fp, PLOT_T - 17.0};
    char a[32], b[32], c[32], fl[400];
    const char *label = meta && meta->label && meta->label[0] ? meta->label : NULL;
    panel_row(&p, 15, "font-weight=\"bold\"", label ? label : "(no label)");
    char now[32];
    fw_report_utc_now(now, sizeof now);
    panel_printf(&p, "measured %s (UTC)", meta && meta->time_utc ? meta->time_utc : now);
    if (meta && meta->measurement_id)
        panel_printf(&p, "measurement %s", meta->measurement_id);
    p.y += 6;
    if (r->fit.ok && r->fit.at_bound)
        panel_printf(&p, "HG: g %s %.4f, at the search bound (a limit)", r->fit.g < 0 ? "≤" : "≥",
                     r->fit.g);
    else if (r->fit.ok)
        panel_printf(&p, "HG: g = %s ± %s, χ²_red %s", fmt(a, sizeof a, "%.4f", r->fit.g),
                     fmt(b, sizeof b, "%.4f", r->fit.g_err), fmt(c, sizeof c, "%.3g", r->fit.chi2_red));
    else
        panel_printf(&p, "HG fit failed");
    if (tthg_drawable(r)) {
        panel_printf(&p, "two-term HG: w = %s ± %s, χ²_red %s", fmt(a, sizeof a, "%.3f", r->fit2.w),
                     fmt(b, sizeof b, "%.3f", r->fit2.w_err), fmt(c, sizeof c, "%.3g", r->fit2.chi2_red));
        panel_printf(&p, "g1 = %s ± %s, g2 = %s ± %s", fmt(a, sizeof a, "%.4f", r->fit2.g1),
                     fmt(b, sizeof b, "%.4f", r->fit2.g1_err), fmt(c, sizeof c, "%.3f", r->fit2.g2),
                     fmt(fl, sizeof fl, "%.3f", r->fit2.g2_err));
        if (!r->fit2.improves_on_hg)
            panel_printf(&p, "(no better than HG)");
    } else if (r->fit2.ok && !r->fit2.improves_on_hg) {
        panel_printf(&p, "two-term HG: not determined (no better than HG)");
    } else if (r->fit2.ok) {
        panel_printf(&p, "two-term HG: not determined (a parameter at its bound or unbounded)");
    } else {
        panel_printf(&p, "two-term HG: fit failed");
    }
    panel_value(&p, "st", r->st_measured, r->st_per_mm, r->st_err_per_mm, "%.4g", " /mm",
                "no reference");
    panel_value(&p, "ss", r->absolute_ok, r->ss_per_mm, r->ss_err_per_mm, "%.4g", " /mm",
                "no unsaturated spot");
    panel_value(&p, "transmission", r->st_measured, r->transmission, r->transmission_err, "%.4f", "",
                "no reference");
    if (r->absolute_ok && isfinite(r->tau_s))
        panel_printf(&p, "tau_s = ss Z = %.3g", r->tau_s);
    else if (isfinite(r->tau_s) && r->tau_s > 0)
        panel_printf(&p, "tau_s <= st Z = %.3g (a bound)", r->tau_s);
    else
        panel_printf(&p, "tau_s: not known (no ss, no st)");
    if (n > 0)
        panel_printf(&p, "valid θ: %.2f to %.2f deg, %u of %u bins", t_lo, t_hi, n, nbins(r));
    else
        panel_printf(&p, "valid θ: none, 0 of %u bins", nbins(r));
    fw_flag_list(fl, sizeof fl, r->global_flags, 1);
    for (char *q = fl; (q = strchr(q, ',')); q++) /* a blank after each comma: rows break there */
        if (strlen(fl) + 2 < sizeof fl) {
            memmove(q + 2, q + 1, strlen(q + 1) + 1);
            q[1] = ' ';
        }
    panel_printf(&p, "flags: %s", fl);
    p.y += 8;
    panel_legend(&p, G_POINT, "measured p ± 1σ");
    if (fit_drawable(r))
        panel_legend(&p, G_HG, "HG fit");
    if (tthg_drawable(r))
        panel_legend(&p, G_TTHG, "two-term HG fit");
    if (n > 0)
        panel_legend(&p, G_RANGE, "valid range");
}

/* The axes for data spanning lo to hi in p (none plotted: n 0) up to t_all degrees. */
static void axes_from_range(struct axes *a, uint32_t n, double t_all, double lo, double hi)
{
    if (n == 0) {
        a->x_max = t_all;
        lo = 0.1;
        hi = 10.0;
    }
    if (!(a->x_max > 0.0) || !isfinite(a->x_max))
        a->x_max = 1.0;
    double step = nice_step(a->x_max, 6.0);
    a->x_max = ceil(a->x_max / step * (1.0 - 1e-12)) * step;
    a->dec_lo = floor(log10(lo));
    a->dec_hi = ceil(log10(hi));
    if (a->dec_hi <= a->dec_lo)
        a->dec_hi = a->dec_lo + 1.0;
    if (a->dec_hi - a->dec_lo > 12.0)
        a->dec_lo = a->dec_hi - 12.0;
}

/* The document's head: size, id, background and the plot's clip. */
static void svg_open(FILE *fp, const struct fw_report_meta *meta)
{
    fprintf(fp, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
                "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%.0f\" height=\"%.0f\" "
                "viewBox=\"0 0 %.0f %.0f\" font-family=\"sans-serif\" font-size=\"13\">\n",
            SVG_W, SVG_H, SVG_W, SVG_H);
    if (meta && meta->measurement_id)
        fprintf(fp, "<!-- measurement_id %s -->\n", meta->measurement_id);
    fprintf(fp, "<rect width=\"100%%\" height=\"100%%\" fill=\"#fff\"/>\n");
    fprintf(fp, "<clipPath id=\"plot\"><rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\"/>"
                "</clipPath>\n", PLOT_L, PLOT_T, PLOT_W, PLOT_H);
}

static int write_svg(FILE *fp, const pc_result *r, const struct fw_report_meta *meta)
{
    struct axes a = {0.0, 0.0, 0.0};
    double lo = INFINITY, hi = 0.0, t_all = 0.0, t_lo = INFINITY, t_hi = 0.0;
    uint32_t n = 0;
    svg_n_boxes = 0;
    for (uint32_t i = 0; i < nbins(r); i++) {
        if (isfinite(r->theta_deg[i]) && r->theta_deg[i] > t_all)
            t_all = r->theta_deg[i];
        if (!plotted(r, i))
            continue;
        double p = r->p[i], e = fabs(r->p_err[i]);
        if (r->theta_deg[i] > a.x_max)
            a.x_max = r->theta_deg[i];
        t_lo = fmin(t_lo, r->theta_deg[i]);
        t_hi = fmax(t_hi, r->theta_deg[i]);
        lo = fmin(lo, p - e > 0.0 ? p - e : p);
        hi = fmax(hi, p + e);
        n++;
    }
    axes_from_range(&a, n, t_all, lo, hi);

    svg_open(fp, meta);
    char title[96];
    snprintf(title, sizeof title, "phase function p(θ): %u valid bins of %u", n, nbins(r));
    svg_text(fp, PLOT_L + PLOT_W / 2, 26, A_MIDDLE, 15, NULL, title);
    if (n > 0) /* the valid range, under everything */
        fprintf(fp, "<rect x=\"%.2f\" y=\"%.1f\" width=\"%.2f\" height=\"%.1f\" fill=\"#e8f3e8\"/>\n",
                sx(&a, t_lo), PLOT_T, sx(&a, t_hi) - sx(&a, t_lo), PLOT_H);
    svg_axes(fp, &a);

    fputs("<g clip-path=\"url(#plot)\">\n", fp);
    if (fit_drawable(r))
        svg_curve(fp, r, &a, 0);
    if (tthg_drawable(r))
        svg_curve(fp, r, &a, 1);
    double y_bottom = PLOT_T + PLOT_H + 5.0;
    fputs("<g stroke=\"#1f77b4\">\n", fp);
    for (uint32_t i = 0; i < nbins(r); i++) {
        if (!plotted(r, i))
            continue;
        double p = r->p[i], e = fabs(r->p_err[i]), x = sx(&a, r->theta_deg[i]);
        double y0 = p - e > 0.0 ? sy(&a, p - e) : y_bottom;
        fprintf(fp, "<line x1=\"%.2f\" y1=\"%.2f\" x2=\"%.2f\" y2=\"%.2f\"/>\n", x,
                fmin(y0, y_bottom), x, sy(&a, p + e));
    }
    fputs("</g>\n<g fill=\"#1f77b4\">\n", fp);
    for (uint32_t i = 0; i < nbins(r); i++)
        if (plotted(r, i))
            fprintf(fp, "<circle cx=\"%.2f\" cy=\"%.2f\" r=\"2.2\"/>\n", sx(&a, r->theta_deg[i]),
                    sy(&a, r->p[i]));
    fputs("</g>\n</g>\n", fp);
    if (n == 0)
        svg_text(fp, PLOT_L + PLOT_W / 2, PLOT_T + PLOT_H / 2, A_MIDDLE, 18, NULL, "no valid bins");
    svg_panel(fp, r, meta, t_lo, t_hi, n);
    fputs("</svg>\n", fp);
    return stream_status(fp);
}

int fw_report_write_svg(FILE *fp, const pc_result *r, const struct fw_report_meta *meta)
{
    return write_svg(fp, r, meta);
}

/* ---- terminal table ---- */

void fw_flag_list(char *buf, size_t n, uint32_t flags, int global)
{
    buf[0] = '\0';
    for (uint32_t i = 0; i < 32; i++) {
        uint32_t bit = 1u << i;
        if (!(flags & bit))
            continue;
        const char *name = global ? fw_global_flag_name(bit) : fw_bin_flag_name(bit);
        char unnamed[16];
        snprintf(unnamed, sizeof unnamed, "bit%u", i);
        fw_join(buf, n, ",", name ? name : unnamed);
    }
    if (!buf[0])
        snprintf(buf, n, global ? "none" : "-");
}

void fw_report_table(FILE *fp, const pc_result *r, unsigned max_rows)
{
    char a[32], b[32], c[32], d2[32], e2[32], f2[32], fl[160];
    uint32_t n = nbins(r), n_valid = 0;
    for (uint32_t i = 0; i < n; i++)
        n_valid += (uint32_t)fw_bin_valid(r, i);
    fprintf(fp, "phasecam: %u bins, %u valid, bin width %s px, r_max %s px\n", n, n_valid,
            fmt(a, sizeof a, "%.3f", r->dr_px), fmt(b, sizeof b, "%.1f", r->r_max_px));
    fprintf(fp, "centre (%s, %s) px +- %s px%s, spot radius %s px\n",
            fmt(a, sizeof a, "%.2f", r->center.x_px), fmt(b, sizeof b, "%.2f", r->center.y_px),
            fmt(c, sizeof c, "%.2f", r->center.err_px), r->center.found ? "" : " (not found)",
            fmt(fl, sizeof fl, "%.1f", r->center.spot_radius_px));
    if (r->fit.ok && r->fit.at_bound)
        fprintf(fp, "HG fit: g %s %s, at the search bound: a limit, not a measurement (fit_at_bound)\n",
                r->fit.g < 0 ? "<=" : ">=", fmt(a, sizeof a, "%.4f", r->fit.g));
    else if (r->fit.ok)
        fprintf(fp, "HG fit: g = %s +- %s, chi2_red %s over %u bins (about %s independent)\n",
                fmt(a, sizeof a, "%.4f", r->fit.g), fmt(b, sizeof b, "%.4f", r->fit.g_err),
                fmt(c, sizeof c, "%.3g", r->fit.chi2_red), r->fit.n_bins,
                fmt(d2, sizeof d2, "%.0f", r->independent_bins));
    else
        fprintf(fp, "HG fit: failed\n");
    if (r->fit2.ok && !r->fit2.improves_on_hg)
        fprintf(fp, "two-term HG: not determined, no better than HG (chi2_red %s): a second term "
                "is not needed\n",
                fmt(a, sizeof a, "%.3g", r->fit2.chi2_red));
    else if (r->fit2.ok && !r->fit2.determined)
        fprintf(fp, "two-term HG: not determined (g1 %s, g2 %s, w %s +- %s: a parameter at its bound "
                "or not bounded by the data); HG is the model used\n", fmt(a, sizeof a, "%.4f", r->fit2.g1),
                fmt(b, sizeof b, "%.3f", r->fit2.g2), fmt(c, sizeof c, "%.3f", r->fit2.w),
                fmt(d2, sizeof d2, "%.3g", r->fit2.w_err));
    else if (r->fit2.ok)
        fprintf(fp, "two-term HG: g1 = %s +- %s, g2 = %s +- %s, w = %s +- %s, chi2_red %s\n",
                fmt(a, sizeof a, "%.4f", r->fit2.g1), fmt(b, sizeof b, "%.4f", r->fit2.g1_err),
                fmt(c, sizeof c, "%.3f", r->fit2.g2), fmt(fl, sizeof fl, "%.3f", r->fit2.g2_err),
                fmt(d2, sizeof d2, "%.3f", r->fit2.w), fmt(e2, sizeof e2, "%.3f", r->fit2.w_err),
                fmt(f2, sizeof f2, "%.3g", r->fit2.chi2_red));
    if (r->st_measured)
        fprintf(fp, "extinction: transmission %s +- %s, st = %s +- %s /mm\n",
                fmt(a, sizeof a, "%.4f", r->transmission), fmt(b, sizeof b, "%.4f", r->transmission_err),
                fmt(c, sizeof c, "%.4g", r->st_per_mm), fmt(d2, sizeof d2, "%.2g", r->st_err_per_mm));
    else
        fprintf(fp, "extinction: transmission and st not measured (no reference)\n");
    if (r->absolute_ok)
        fprintf(fp, "scattering: ss = %s +- %s /mm, tau_s = ss Z = %s\n",
                fmt(a, sizeof a, "%.4g", r->ss_per_mm), fmt(b, sizeof b, "%.2g", r->ss_err_per_mm),
                fmt(c, sizeof c, "%.3g", r->tau_s));
    else if (isfinite(r->tau_s) && r->tau_s > 0)
        fprintf(fp, "scattering: ss not measured (no unsaturated direct spot), tau_s <= st Z = %s\n",
                fmt(c, sizeof c, "%.3g", r->tau_s));
    else
        fprintf(fp, "scattering: ss not measured (no unsaturated direct spot), tau_s not known "
                "(no ss, no st)\n");
    fw_flag_list(fl, sizeof fl, r->global_flags, 1);
    fprintf(fp, "global flags: %s\n", fl);
    if (r->global_flags & PC_GFLAG_LOOKS_LIKE_MOSAIC)
        fprintf(fp, "warning: looks_like_mosaic: the 2x2 cells' pixels differ far beyond the noise, "
                "as a colour sensor's Bayer mosaic does; measured as mono this is wrong: give the "
                "order with --cfa RGGB|BGGR|GRBG|GBRG (board file: cfa = ...)\n");
    fprintf(fp, "pixels: %u used, %u saturated, %u outliers\n", r->pixels_used, r->pixels_saturated,
            r->pixels_outlier);
    fprintf(fp, "normalisation: %s\n", fw_report_normalisation(r));
    if (max_rows == 0)
        max_rows = 1;
    uint32_t k = (n + max_rows - 1) / max_rows;
    if (k == 0)
        k = 1;
    fprintf(fp, "%10s %12s %12s  %-5s %s\n", "theta_deg", "p", "p_err", "valid", "flags");
    for (uint32_t i = 0; i < n; i += k) {
        fw_flag_list(fl, sizeof fl, r->flags[i], 0);
        fprintf(fp, "%10s %12s %12s  %-5s %s\n", fmt(a, sizeof a, "%.3f", r->theta_deg[i]),
                fmt(b, sizeof b, "%.5g", r->p[i]), fmt(c, sizeof c, "%.3g", r->p_err[i]),
                fw_bin_valid(r, i) ? "yes" : "no", fl);
    }
    if (k > 1)
        fprintf(fp, "(one bin in %u shown, of %u; the files hold all)\n", k, n);
}

/* ---- atomic files ---- */
struct report_ctx {
    const pc_result *r;
    const pc_settings *s;
    const struct fw_report_meta *meta;
};

static int csv_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    (void)err;
    (void)err_len;
    return fw_report_write_csv(fp, ((const struct report_ctx *)ctx)->r);
}

static int json_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    const struct report_ctx *j = ctx;
    (void)err;
    (void)err_len;
    return fw_report_write_json(fp, j->r, j->s, j->meta);
}

static int svg_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    const struct report_ctx *j = ctx;
    (void)err;
    (void)err_len;
    return fw_report_write_svg(fp, j->r, j->meta);
}

/* ---- absolute scattering CSV ---- */
static int beta_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    const pc_result *r = ((const struct report_ctx *)ctx)->r;
    if (!r->absolute_ok)
        return fw_errf(-ENODATA, err, err_len, "no absolute scattering: the direct spot was not "
                       "measured unsaturated, expected an exposure short enough for it");
    fputs("theta_deg,beta_per_mm_sr,beta_err_per_mm_sr,valid\n", fp);
    for (uint32_t i = 0; i < nbins(r); i++) {
        put_num(fp, r->theta_deg[i], "0");
        fputc(',', fp);
        put_num(fp, r->beta_per_mm_sr[i], "0");
        fputc(',', fp);
        put_num(fp, r->beta_err_per_mm_sr[i], "0");
        fprintf(fp, ",%d\n", fw_bin_valid(r, i));
    }
    return stream_status(fp);
}

int fw_report_beta_csv(const char *path, const pc_result *r, char *err, size_t err_len)
{
    struct report_ctx c = {r, NULL, NULL};
    return fw_atomic_write_file(path, beta_writer, &c, err, err_len);
}

/* ---- Mitsuba 3 tabphase ---- */
int fw_tthg_used(const pc_result *r)
{
    return r->fit2.ok && r->fit2.improves_on_hg && r->fit2.determined;
}

/* The fitted model used outside the measured range: two-term HG when it fits clearly better. */
static double model_p(const pc_result *r, double c)
{
    if (fw_tthg_used(r))
        return r->fit2.scale * (r->fit2.w * pc_hg(r->fit2.g1, c) + (1 - r->fit2.w) * pc_hg(r->fit2.g2, c));
    return pc_hg(r->fit.g, c);
}

uint32_t fw_tabphase_nodes(const pc_result *r)
{
    /* the forward peak's half-width in cos(theta) is 0.587 (1-g)^2 / (2g); 8 nodes across it */
    double g = r->fit.ok ? fabs(r->fit.g) : 0.9;
    if (g < 0.5) g = 0.5;
    double half = 0.587 * (1 - g) * (1 - g) / (2 * g);
    double n = 2.0 / (half / 8.0) + 1.0;
    if (n < 1025) n = 1025;
    if (n > 65537) n = 65537;
    return (uint32_t)n;
}

static int tabphase_write(FILE *fp, const pc_result *r, const char *id, char *err, size_t err_len);

static int tabphase_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    return tabphase_write(fp, ((const struct report_ctx *)ctx)->r, NULL, err, err_len);
}

/* id: the <phase>'s id attribute; NULL: none */
static int tabphase_write(FILE *fp, const pc_result *r, const char *id, char *err, size_t err_len)
{
    if (!r->fit.ok)
        return fw_errf(-ENODATA, err, err_len, "no tabphase: the HG fit failed, so nothing can "
                       "fill the unmeasured angles");
    int first = -1, last = -1;
    for (uint32_t i = 0; i < nbins(r); i++)
        if (fw_bin_valid(r, i) && r->p[i] > 0) {
            if (first < 0) first = (int)i;
            last = (int)i;
        }
    if (first < 0)
        return fw_errf(-ENODATA, err, err_len, "no tabphase: no valid bin");
    uint32_t n = fw_tabphase_nodes(r);
    double dmu = 2.0 / (n - 1);
    double t_lo = r->theta_deg[first], t_hi = r->theta_deg[last];
    const char *model = fw_tthg_used(r) ? "two-term HG" : "HG";
    fprintf(fp, "<!-- phasecam %s: Mitsuba 3 tabphase, %u values uniform in cos(theta) from -1 "
                "(backward) to +1 (forward); Mitsuba normalises them.\n", FW_VERSION, n);
    fprintf(fp, "     Measured: %.3f to %.3f deg (valid bins, linear in log p between them).\n", t_lo, t_hi);
    fprintf(fp, "     EXTRAPOLATED outside that range from the fitted %s (g = %.4f), not measured.\n",
            model, r->fit.g);
    fprintf(fp, "     Node spacing d(cos) = %.3g: %.3f deg at the forward end, %.3f deg at 90 deg. -->\n",
            dmu, acos(1.0 - dmu) * 180 / M_PI, dmu * 180 / M_PI);
    if (id)
        fprintf(fp, "<phase type=\"tabphase\" id=\"%s\">\n    <string name=\"values\" value=\"", id);
    else
        fputs("<phase type=\"tabphase\">\n    <string name=\"values\" value=\"", fp);
    for (uint32_t i = 0; i < n; i++) {
        double mu = -1.0 + dmu * i;
        if (mu > 1) mu = 1;
        double t = acos(mu) * 180 / M_PI, v;
        if (t < t_lo || t > t_hi) {
            v = model_p(r, mu);
        } else {
            /* valid bins a <= t <= b */
            int a = last, b = last;
            for (int k = last; k >= first; k--)
                if (fw_bin_valid(r, (uint32_t)k) && r->p[k] > 0) {
                    if (r->theta_deg[k] <= t) { a = k; break; }
                    b = k;
                }
            double ta = r->theta_deg[a], tb = r->theta_deg[b];
            double f = tb > ta ? (t - ta) / (tb - ta) : 0;
            v = exp((1 - f) * log(r->p[a]) + f * log(r->p[b]));
        }
        if (!isfinite(v) || v < 0) v = 0;
        fprintf(fp, i ? ", %.6g" : "%.6g", v);
    }
    fputs("\"/>\n</phase>\n", fp);
    return stream_status(fp);
}

int fw_report_tabphase(const char *path, const pc_result *r, char *err, size_t err_len)
{
    struct report_ctx c = {r, NULL, NULL};
    return fw_atomic_write_file(path, tabphase_writer, &c, err, err_len);
}

int fw_report_csv(const char *path, const pc_result *r, char *err, size_t err_len)
{
    struct report_ctx c = {r, NULL, NULL};
    return fw_atomic_write_file(path, csv_writer, &c, err, err_len);
}

int fw_report_json(const char *path, const pc_result *r, const pc_settings *s,
                   const struct fw_report_meta *meta, char *err, size_t err_len)
{
    struct report_ctx c = {r, s, meta};
    return fw_atomic_write_file(path, json_writer, &c, err, err_len);
}

int fw_report_svg(const char *path, const pc_result *r, const struct fw_report_meta *meta,
                  char *err, size_t err_len)
{
    struct report_ctx c = {r, NULL, meta};
    return fw_atomic_write_file(path, svg_writer, &c, err, err_len);
}

/* ---- a result set's files: each carries the measurement id ---- */
int fw_report_write_set_file(FILE *fp, enum fw_set_file which, const pc_result *r,
                             const pc_settings *s, const struct fw_report_meta *meta, char *err,
                             size_t err_len)
{
    const char *id = meta && meta->measurement_id ? meta->measurement_id : "none";
    struct report_ctx c = {r, s, meta};
    switch (which) {
    case FW_SET_CSV:
        fprintf(fp, "# measurement_id=%s\n", id);
        return fw_report_write_csv(fp, r);
    case FW_SET_JSON:
        return fw_report_write_json(fp, r, s, meta);
    case FW_SET_SVG:
        return write_svg(fp, r, meta);
    case FW_SET_TABPHASE:
        fprintf(fp, "<!-- measurement_id %s -->\n", id);
        return tabphase_writer(fp, &c, err, err_len);
    case FW_SET_BETA:
        fprintf(fp, "# measurement_id=%s\n", id);
        return beta_writer(fp, &c, err, err_len);
    }
    return fw_errf(-EINVAL, err, err_len, "no set file %d", (int)which);
}

/* ---- colour: one measurement per channel ---- */
static const char *channel_colour(uint32_t ch)
{
    return ch == PC_CH_R ? "#d62728" : ch == PC_CH_G ? "#2ca02c" : "#1f77b4";
}

static void svg_channel_curve(FILE *fp, const pc_result *r, const struct axes *a, const char *colour)
{
    fprintf(fp, "<polyline fill=\"none\" stroke=\"%s\" stroke-width=\"1.2\" stroke-opacity=\"0.7\" "
                "points=\"", colour);
    const int samples = 400;
    double y_floor = PLOT_T + PLOT_H + 20.0, y_ceil = PLOT_T - 20.0;
    for (int k = 0, first = 1; k <= samples; k++) {
        double t = a->x_max * k / samples, v = pc_hg(r->fit.g, cos(t * M_PI / 180.0));
        double y = v > 0 ? sy(a, v) : y_floor;
        if (!isfinite(y))
            continue;
        y = fmin(fmax(y, y_ceil), y_floor);
        fprintf(fp, "%s%.2f,%.2f", first ? "" : " ", sx(a, t), y);
        first = 0;
    }
    fputs("\"/>\n", fp);
}

static int write_svg_channels(FILE *fp, const struct fw_channels *c, const struct fw_report_meta *meta)
{
    struct axes a = {0.0, 0.0, 0.0};
    double lo = INFINITY, hi = 0.0, t_all = 0.0;
    uint32_t n = 0;
    svg_n_boxes = 0;
    for (uint32_t ch = 0; ch < c->n; ch++) {
        const pc_result *r = c->r[ch];
        for (uint32_t i = 0; i < nbins(r); i++) {
            if (isfinite(r->theta_deg[i]) && r->theta_deg[i] > t_all)
                t_all = r->theta_deg[i];
            if (!plotted(r, i))
                continue;
            double p = r->p[i], e = fabs(r->p_err[i]);
            if (r->theta_deg[i] > a.x_max)
                a.x_max = r->theta_deg[i];
            lo = fmin(lo, p - e > 0.0 ? p - e : p);
            hi = fmax(hi, p + e);
            n++;
        }
    }
    axes_from_range(&a, n, t_all, lo, hi);
    svg_open(fp, meta);
    char title[96];
    if (c->light_sequence)
        snprintf(title, sizeof title, "phase function p(θ) per light colour (%s camera): %u valid "
                 "bins", pc_cfa_name(c->cfa), n);
    else
        snprintf(title, sizeof title, "phase function p(θ) per channel (%s): %u valid bins",
                 pc_cfa_name(c->cfa), n);
    svg_text(fp, PLOT_L + PLOT_W / 2, 26, A_MIDDLE, 15, NULL, title);
    svg_axes(fp, &a);
    fputs("<g clip-path=\"url(#plot)\">\n", fp);
    double y_bottom = PLOT_T + PLOT_H + 5.0;
    for (uint32_t ch = 0; ch < c->n; ch++) {
        const pc_result *r = c->r[ch];
        const char *col = channel_colour(chan_id(c, ch));
        if (fit_drawable(r))
            svg_channel_curve(fp, r, &a, col);
        fprintf(fp, "<g class=\"channel-%s\" stroke=\"%s\">\n", chan_name(c, ch), col);
        for (uint32_t i = 0; i < nbins(r); i++) {
            if (!plotted(r, i))
                continue;
            double p = r->p[i], e = fabs(r->p_err[i]), x = sx(&a, r->theta_deg[i]);
            double y0 = p - e > 0.0 ? sy(&a, p - e) : y_bottom;
            fprintf(fp, "<line x1=\"%.2f\" y1=\"%.2f\" x2=\"%.2f\" y2=\"%.2f\"/>\n", x,
                    fmin(y0, y_bottom), x, sy(&a, p + e));
        }
        fprintf(fp, "</g>\n<g fill=\"%s\">\n", col);
        for (uint32_t i = 0; i < nbins(r); i++)
            if (plotted(r, i))
                fprintf(fp, "<circle cx=\"%.2f\" cy=\"%.2f\" r=\"2.0\"/>\n", sx(&a, r->theta_deg[i]),
                        sy(&a, r->p[i]));
        fputs("</g>\n", fp);
    }
    fputs("</g>\n", fp);
    if (n == 0)
        svg_text(fp, PLOT_L + PLOT_W / 2, PLOT_T + PLOT_H / 2, A_MIDDLE, 18, NULL, "no valid bins");
    struct panel pn = {fp, PLOT_T - 17.0};
    const char *label = meta && meta->label && meta->label[0] ? meta->label : NULL;
    panel_row(&pn, 15, "font-weight=\"bold\"", label ? label : "(no label)");
    char now[32], x[32], y[32], z[32], fl[400];
    fw_report_utc_now(now, sizeof now);
    panel_printf(&pn, "measured %s (UTC)", meta && meta->time_utc ? meta->time_utc : now);
    if (meta && meta->measurement_id)
        panel_printf(&pn, "measurement %s", meta->measurement_id);
    for (uint32_t ch = 0; ch < c->n; ch++) {
        const pc_result *r = c->r[ch];
        pn.y += 6;
        const double mid = pn.y + PANEL_ROW - PANEL_FONT * 0.35;
        fprintf(fp, "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"4\" fill=\"%s\"/>\n", PANEL_X - 9, mid,
                channel_colour(chan_id(c, ch)));
        if (r->fit.ok)
            panel_printf(&pn, "%s: HG g = %s ± %s, χ²_red %s", chan_name(c, ch),
                         fmt(x, sizeof x, "%.4f", r->fit.g), fmt(y, sizeof y, "%.4f", r->fit.g_err),
                         fmt(z, sizeof z, "%.3g", r->fit.chi2_red));
        else
            panel_printf(&pn, "%s: HG fit failed", chan_name(c, ch));
        panel_value(&pn, "st", r->st_measured, r->st_per_mm, r->st_err_per_mm, "%.4g", " /mm",
                    "no reference");
        panel_value(&pn, "ss", r->absolute_ok, r->ss_per_mm, r->ss_err_per_mm, "%.4g", " /mm",
                    "no unsaturated spot");
        fw_flag_list(fl, sizeof fl, r->global_flags, 1);
        panel_printf(&pn, "flags: %s", fl);
    }
    fputs("</svg>\n", fp);
    return stream_status(fp);
}

int fw_report_write_svg_channels(FILE *fp, const struct fw_channels *c,
                                 const struct fw_report_meta *meta)
{
    return c->n <= 1 ? write_svg(fp, c->r[0], meta) : write_svg_channels(fp, c, meta);
}

void fw_report_channel_lines(FILE *fp, const struct fw_channels *c)
{
    char a[32], b[32], d[32], e[32], fl[400];
    for (uint32_t ch = 0; ch < c->n && c->n > 1; ch++) {
        const pc_result *r = c->r[ch];
        uint32_t n_valid = 0;
        for (uint32_t i = 0; i < nbins(r); i++) n_valid += (uint32_t)fw_bin_valid(r, i);
        fw_flag_list(fl, sizeof fl, r->global_flags, 1);
        if (r->fit.ok)
            fprintf(fp, "channel %s: g = %s +- %s, chi2_red %s, %u valid bins, ss %s /mm, flags %s\n",
                    chan_name(c, ch), fmt(a, sizeof a, "%.4f", r->fit.g),
                    fmt(b, sizeof b, "%.4f", r->fit.g_err), fmt(d, sizeof d, "%.3g", r->fit.chi2_red),
                    n_valid, r->absolute_ok ? fmt(e, sizeof e, "%.4g", r->ss_per_mm) : "-", fl);
        else
            fprintf(fp, "channel %s: HG fit failed, %u valid bins, flags %s\n", chan_name(c, ch),
                    n_valid, fl);
    }
}

void fw_report_table_channels(FILE *fp, const struct fw_channels *c, unsigned max_rows)
{
    if (c->n <= 1) {
        for (uint32_t ch = 0; c->cfa != PC_CFA_MONO && ch < PC_MAX_CHANNELS; ch++)
            if (c->lit_channels == 1u << ch)
                fprintf(fp, "phasecam: colour frame (%s) under a light of one colour: channel %s "
                        "alone (the pixels that light reaches)\n", pc_cfa_name(c->cfa),
                        pc_channel_name(ch));
        fw_report_table(fp, c->r[0], max_rows);
        return;
    }
    if (c->light_sequence)
        fprintf(fp, "phasecam: one measurement per light colour (light_colors, %s camera); the table "
                "is channel %s's\n", pc_cfa_name(c->cfa), chan_name(c, 0));
    else
        fprintf(fp, "phasecam: colour frame (%s), one measurement per channel; the table is channel "
                "r's\n", pc_cfa_name(c->cfa));
    fw_report_table(fp, c->r[0], max_rows);
    fw_report_channel_lines(fp, c);
}

struct channels_ctx {
    const struct fw_channels *c;
    const pc_settings *s;
    const struct fw_report_meta *meta;
};

static int beta_channels_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    const struct fw_channels *c = ((const struct channels_ctx *)ctx)->c;
    if (c->n <= 1) {
        struct report_ctx rc = {c->r[0], NULL, NULL};
        return beta_writer(fp, &rc, err, err_len);
    }
    for (uint32_t ch = 0; ch < c->n; ch++)
        if (!c->r[ch]->absolute_ok)
            return fw_errf(-ENODATA, err, err_len, "no absolute scattering in channel %s: its direct "
                           "spot was not measured unsaturated, expected an exposure short enough "
                           "for it", chan_name(c, ch));
    fputs("channel,theta_deg,beta_per_mm_sr,beta_err_per_mm_sr,valid\n", fp);
    for (uint32_t ch = 0; ch < c->n; ch++) {
        const pc_result *r = c->r[ch];
        for (uint32_t i = 0; i < nbins(r); i++) {
            fprintf(fp, "%s,", chan_name(c, ch));
            put_num(fp, r->theta_deg[i], "0");
            fputc(',', fp);
            put_num(fp, r->beta_per_mm_sr[i], "0");
            fputc(',', fp);
            put_num(fp, r->beta_err_per_mm_sr[i], "0");
            fprintf(fp, ",%d\n", fw_bin_valid(r, i));
        }
    }
    return stream_status(fp);
}

/* Mitsuba 3's tabphase is one table of values (no spectral form): one per channel, each with its
 * id ("phase_r", ...), for a plugin of each colour or an RGB render per channel. */
static int tabphase_channels_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    const struct fw_channels *c = ((const struct channels_ctx *)ctx)->c;
    if (c->n <= 1) {
        struct report_ctx rc = {c->r[0], NULL, NULL};
        return tabphase_writer(fp, &rc, err, err_len);
    }
    fprintf(fp, "<!-- phasecam %s: a colour (%s) measurement, one Mitsuba 3 tabphase per channel "
                "(id phase_r, phase_g, phase_b); tabphase has no spectral form. -->\n<scene "
                "version=\"3.0.0\">\n", FW_VERSION, pc_cfa_name(c->cfa));
    for (uint32_t ch = 0; ch < c->n; ch++) {
        const pc_result *r = c->r[ch];
        if (!r->fit.ok)
            return fw_errf(-ENODATA, err, err_len, "no tabphase: channel %s's HG fit failed, so "
                           "nothing can fill its unmeasured angles", chan_name(c, ch));
        char id[16];
        snprintf(id, sizeof id, "phase_%s", chan_name(c, ch));
        fprintf(fp, "<!-- channel %s -->\n", chan_name(c, ch));
        int rcode = tabphase_write(fp, r, id, err, err_len);
        if (rcode) return rcode;
    }
    fputs("</scene>\n", fp);
    return stream_status(fp);
}

static int csv_channels_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    (void)err;
    (void)err_len;
    return fw_report_write_csv_channels(fp, ((const struct channels_ctx *)ctx)->c);
}

static int json_channels_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    const struct channels_ctx *j = ctx;
    (void)err;
    (void)err_len;
    return fw_report_write_json_channels(fp, j->c, j->s, j->meta);
}

static int svg_channels_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    const struct channels_ctx *j = ctx;
    (void)err;
    (void)err_len;
    return fw_report_write_svg_channels(fp, j->c, j->meta);
}

int fw_report_csv_channels(const char *path, const struct fw_channels *c, char *err, size_t err_len)
{
    struct channels_ctx x = {c, NULL, NULL};
    return fw_atomic_write_file(path, csv_channels_writer, &x, err, err_len);
}

int fw_report_json_channels(const char *path, const struct fw_channels *c, const pc_settings *s,
                            const struct fw_report_meta *meta, char *err, size_t err_len)
{
    struct channels_ctx x = {c, s, meta};
    return fw_atomic_write_file(path, json_channels_writer, &x, err, err_len);
}

int fw_report_svg_channels(const char *path, const struct fw_channels *c,
                           const struct fw_report_meta *meta, char *err, size_t err_len)
{
    struct channels_ctx x = {c, NULL, meta};
    return fw_atomic_write_file(path, svg_channels_writer, &x, err, err_len);
}

int fw_report_beta_csv_channels(const char *path, const struct fw_channels *c, char *err,
                                size_t err_len)
{
    struct channels_ctx x = {c, NULL, NULL};
    return fw_atomic_write_file(path, beta_channels_writer, &x, err, err_len);
}

int fw_report_tabphase_channels(const char *path, const struct fw_channels *c, char *err,
                                size_t err_len)
{
    struct channels_ctx x = {c, NULL, NULL};
    return fw_atomic_write_file(path, tabphase_channels_writer, &x, err, err_len);
}

int fw_report_write_set_file_channels(FILE *fp, enum fw_set_file which, const struct fw_channels *c,
                                      const pc_settings *s, const struct fw_report_meta *meta,
                                      char *err, size_t err_len)
{
    if (c->n <= 1 && c->cfa != PC_CFA_MONO && s) { /* one channel of a colour frame (lit) */
        pc_settings q = *s;
        q.cfa = c->cfa;
        q.lit_channels = c->lit_channels;
        return fw_report_write_set_file(fp, which, c->r[0], &q, meta, err, err_len);
    }
    if (c->n <= 1) return fw_report_write_set_file(fp, which, c->r[0], s, meta, err, err_len);
    const char *id = meta && meta->measurement_id ? meta->measurement_id : "none";
    struct channels_ctx x = {c, s, meta};
    switch (which) {
    case FW_SET_CSV:
        fprintf(fp, "# measurement_id=%s\n", id);
        return fw_report_write_csv_channels(fp, c);
    case FW_SET_JSON:
        return fw_report_write_json_channels(fp, c, s, meta);
    case FW_SET_SVG:
        return write_svg_channels(fp, c, meta);
    case FW_SET_TABPHASE:
        fprintf(fp, "<!-- measurement_id %s -->\n", id);
        return tabphase_channels_writer(fp, &x, err, err_len);
    case FW_SET_BETA:
        fprintf(fp, "# measurement_id=%s\n", id);
        return beta_channels_writer(fp, &x, err, err_len);
    }
    return fw_errf(-EINVAL, err, err_len, "no set file %d", (int)which);
}
