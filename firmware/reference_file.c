/* The clear-water reference as a text file, format 1 (README "The measurement: bracket, reference, absolute scale"): a
 * header of `key = value` lines, then one CSV row per bin of its merged profile; format 2 (a
 * colour sensor's, README "Colour sensors"): the geometry once, then each channel's spot and
 * rows. Written whole or not at all; read back with every value checked. */
#include "reference_file.h"

#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include "atomic_file.h"
#include "pc_limits.h"

static int write_ref(FILE *fp, void *ctx, char *err, size_t err_len)
{
    (void)err;
    (void)err_len;
    const pc_reference *r = ctx;
    fprintf(fp, "# phasecam clear-water reference, format 1\n");
    fprintf(fp, "bins = %u\nr_max_px = %.17g\nspot_total_dn_per_us = %.17g\n", r->bins, r->r_max_px,
            r->spot_dn_per_us);
    fprintf(fp, "spot_total_err = %.17g\naperture_px = %.17g\nspot_exposure_us = %u\n",
            r->spot_err_dn_per_us, r->aperture_px, r->spot_exposure_us);
    fprintf(fp, "center_x_px = %.17g\ncenter_y_px = %.17g\n", r->center_x_px, r->center_y_px);
    fprintf(fp, "bin,psi_dn_per_us,psi_err_dn_per_us,exposure_us,count,flags\n");
    for (uint32_t k = 0; k < r->bins; k++)
        fprintf(fp, "%u,%.17g,%.17g,%u,%u,%u\n", k, r->profile.psi[k], r->profile.psi_err[k],
                r->profile.exposure_us[k], r->profile.count[k], (unsigned)r->profile.flags[k]);
    return 0;
}

static void write_rows(FILE *fp, const pc_profile *p, uint32_t bins)
{
    fprintf(fp, "bin,psi_dn_per_us,psi_err_dn_per_us,exposure_us,count,flags\n");
    for (uint32_t k = 0; k < bins; k++)
        fprintf(fp, "%u,%.17g,%.17g,%u,%u,%u\n", k, p->psi[k], p->psi_err[k], p->exposure_us[k],
                p->count[k], (unsigned)p->flags[k]);
}

/* Format 2, a colour reference: the geometry once, then per channel (r, g, b) its spot and rows. */
static int write_ref_colour(FILE *fp, void *ctx, char *err, size_t err_len)
{
    (void)err;
    (void)err_len;
    const pc_reference *r = ctx;
    fprintf(fp, "# phasecam clear-water reference, format 2\nchannels = %u\n", r->channels);
    fprintf(fp, "bins = %u\nr_max_px = %.17g\naperture_px = %.17g\nspot_exposure_us = %u\n",
            r->bins, r->r_max_px, r->aperture_px, r->spot_exposure_us);
    fprintf(fp, "center_x_px = %.17g\ncenter_y_px = %.17g\n", r->center_x_px, r->center_y_px);
    for (uint32_t ch = 0; ch < r->channels && ch < PC_MAX_CHANNELS; ch++) {
        const pc_profile *p = ch ? &r->colour[ch - 1].profile : &r->profile;
        double d = ch ? r->colour[ch - 1].spot_dn_per_us : r->spot_dn_per_us;
        double e = ch ? r->colour[ch - 1].spot_err_dn_per_us : r->spot_err_dn_per_us;
        fprintf(fp, "channel = %s\nspot_total_dn_per_us = %.17g\nspot_total_err = %.17g\n",
                pc_channel_name(ch), d, e);
        write_rows(fp, p, r->bins);
    }
    return 0;
}

int fw_reference_save(const char *path, const pc_reference *ref, char *err, size_t err_len)
{
    if (!ref->valid)
        return fw_errf(-EINVAL, err, err_len, "no valid reference to write to %s", path);
    if (ref->channels > 1 && ref->channels != PC_MAX_CHANNELS)
        return fw_errf(-EINVAL, err, err_len, "%s: a reference of %u channels, expected 1 or %d",
                       path, ref->channels, PC_MAX_CHANNELS);
    if (ref->channels > 1)
        return fw_atomic_write_file(path, write_ref_colour, (void *)ref, err, err_len);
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

/* The flags a reference profile carries (pc.h's pc_profile). */
#define ROW_FLAGS (PC_FLAG_FEW_PIXELS | PC_FLAG_SATURATED)

/* One bin's row "bin,psi,psi_err,exposure_us,count,flags" into p, every field whole and in
 * range (no sign: sscanf's %u took -1 as 4294967295). */
static int bin_row(FILE *fp, const char *path, unsigned line, uint32_t k, char *buf, size_t n,
                   pc_profile *p, char *err, size_t err_len)
{
    char *f[7];
    int nf = 0;
    if (fgets(buf, (int)n, fp)) {
        buf[strcspn(buf, "\r\n")] = '\0';
        for (char *c = buf; nf < 7; c++) {
            f[nf++] = c;
            if (!(c = strchr(c, ',')))
                break;
            *c = '\0';
        }
    }
    uint64_t idx, e, cnt, fl;
    double psi, pe;
    if (nf != 6 || fw_parse_u64(f[0], PC_MAX_BINS, &idx) || idx != k ||
        fw_parse_double(f[1], &psi) || fw_parse_double(f[2], &pe) || pe < 0)
        return fw_errf(-EINVAL, err, err_len,
                       "%s:%u: expected 'bin,psi,psi_err,exposure_us,count,flags' for bin %u",
                       path, line, k);
    if (fw_parse_u64(f[3], PC_EXPOSURE_US_MAX, &e) || (e != 0 && e < PC_EXPOSURE_US_MIN))
        return fw_errf(-EINVAL, err, err_len, "%s:%u: bin %u: exposure_us '%.24s', expected 0 (none) "
                       "or whole microseconds %d to %d", path, line, k, f[3], PC_EXPOSURE_US_MIN,
                       PC_EXPOSURE_US_MAX);
    if (fw_parse_u64(f[4], UINT32_MAX, &cnt))
        return fw_errf(-EINVAL, err, err_len, "%s:%u: bin %u: count '%.24s', expected a whole "
                       "number 0 to %u", path, line, k, f[4], UINT32_MAX);
    if (fw_parse_u64(f[5], ROW_FLAGS, &fl) || (fl & ~(uint64_t)ROW_FLAGS))
        return fw_errf(-EINVAL, err, err_len, "%s:%u: bin %u: flags '%.24s', expected 0 or a sum of "
                       "%u (few_pixels) and %u (saturated)", path, line, k, f[5],
                       (unsigned)PC_FLAG_FEW_PIXELS, (unsigned)PC_FLAG_SATURATED);
    p->psi[k] = psi;
    p->psi_err[k] = pe;
    p->exposure_us[k] = (uint32_t)e;
    p->count[k] = (uint32_t)cnt;
    p->saturated[k] = 0;
    p->flags[k] = (uint16_t)fl;
    return 0;
}

/* "KEY = WORD" on the next line, WORD into val (at most n - 1 bytes). */
static int header_word(FILE *fp, const char *path, unsigned *line, const char *key,
                       const char *expect, char *val, size_t n, char *err, size_t err_len)
{
    char buf[256], name[64], v[64];
    if (!fgets(buf, sizeof buf, fp))
        return fw_errf(-EINVAL, err, err_len, "%s:%u: file ends before '%s'", path, *line + 1, key);
    (*line)++;
    if (sscanf(buf, "%63s = %63s", name, v) != 2 || strcmp(name, key) != 0)
        return fw_errf(-EINVAL, err, err_len, "%s:%u: expected '%s = %s'", path, *line, key, expect);
    if (strlen(v) >= n)
        return fw_errf(-EINVAL, err, err_len, "%s:%u: expected '%s = %s'", path, *line, key, expect);
    memcpy(val, v, strlen(v) + 1);
    return 0;
}

/* Format 2 after its first line: channels, the geometry, then each channel's spot and rows. */
static int load_colour(FILE *fp, const char *path, pc_reference *ref, char *buf, size_t bufn,
                       char *err, size_t err_len)
{
    unsigned line = 1;
    double v[6], channels, bins;
    int rc;
    if ((rc = header_value(fp, path, &line, "channels", PC_MAX_CHANNELS, PC_MAX_CHANNELS, &channels,
                           err, err_len)) ||
        (rc = header_value(fp, path, &line, "bins", PC_BINS_MIN, PC_BINS_MAX, &bins, err, err_len)))
        return rc;
    if (bins != floor(bins))
        return fw_errf(-EINVAL, err, err_len, "%s:3: bins = %g, expected a whole number", path, bins);
    static const char *keys[] = {"r_max_px", "aperture_px", "spot_exposure_us", "center_x_px",
                                 "center_y_px"};
    static const double lo[] = {1, 0.5, PC_EXPOSURE_US_MIN, -PC_CENTER_PX_ABS_MAX,
                                -PC_CENTER_PX_ABS_MAX};
    static const double hi[] = {PC_MAX_FRAME_SIDE, 1e4, PC_EXPOSURE_US_MAX, PC_CENTER_PX_ABS_MAX,
                                PC_CENTER_PX_ABS_MAX};
    for (int i = 0; i < 5; i++)
        if ((rc = header_value(fp, path, &line, keys[i], lo[i], hi[i], &v[i], err, err_len)))
            return rc;
    if (v[2] != floor(v[2]))
        return fw_errf(-EINVAL, err, err_len, "%s:6: spot_exposure_us = %g, expected a whole number "
                       "of us", path, v[2]);
    ref->channels = PC_MAX_CHANNELS;
    ref->bins = (uint32_t)bins;
    ref->r_max_px = v[0];
    ref->aperture_px = v[1];
    ref->spot_exposure_us = (uint32_t)v[2];
    ref->center_x_px = v[3];
    ref->center_y_px = v[4];
    for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++) {
        char name[16];
        if ((rc = header_word(fp, path, &line, "channel", pc_channel_name(ch), name, sizeof name,
                              err, err_len)))
            return rc;
        if (strcmp(name, pc_channel_name(ch)))
            return fw_errf(-EINVAL, err, err_len, "%s:%u: channel = %.15s, expected %s (r, g, b in "
                           "turn)", path, line, name, pc_channel_name(ch));
        double d, e;
        if ((rc = header_value(fp, path, &line, "spot_total_dn_per_us", 1e-300, 1e30, &d, err,
                               err_len)) ||
            (rc = header_value(fp, path, &line, "spot_total_err", 0, 1e30, &e, err, err_len)))
            return rc;
        pc_profile *p = ch ? &ref->colour[ch - 1].profile : &ref->profile;
        if (ch) {
            ref->colour[ch - 1].spot_dn_per_us = d;
            ref->colour[ch - 1].spot_err_dn_per_us = e;
        } else {
            ref->spot_dn_per_us = d;
            ref->spot_err_dn_per_us = e;
        }
        if (!fgets(buf, (int)bufn, fp) || strncmp(buf, "bin,psi_dn_per_us,", 18))
            return fw_errf(-EINVAL, err, err_len, "%s:%u: expected the column header line", path,
                           line + 1);
        line++;
        p->bins = ref->bins;
        p->dr_px = ref->r_max_px / ref->bins;
        for (uint32_t k = 0; k < ref->bins; k++) {
            line++;
            if ((rc = bin_row(fp, path, line, k, buf, bufn, p, err, err_len)))
                return rc;
        }
    }
    if (fgets(buf, (int)bufn, fp))
        return fw_errf(-EINVAL, err, err_len, "%s:%u: data after the last bin", path, line + 1);
    ref->valid = 1;
    return 0;
}

int fw_reference_load(const char *path, pc_reference *ref, char *err, size_t err_len)
{
    FILE *fp = fopen(path, "r");
    if (!fp)
        return fw_errf(-errno, err, err_len, "cannot read reference %s: %s", path, strerror(errno));
    memset(ref, 0, sizeof *ref);
    char buf[512];
    unsigned line = 1;
    int rc = 0;
    double bins, v[8];
    if (!fgets(buf, sizeof buf, fp) ||
        (strncmp(buf, "# phasecam clear-water reference, format 1", 42) &&
         strncmp(buf, "# phasecam clear-water reference, format 2", 42))) {
        rc = fw_errf(-EINVAL, err, err_len, "%s:1: not a phasecam reference (format 1, or 2 for "
                     "a colour sensor)", path);
        goto out;
    }
    if (buf[41] == '2') {
        rc = load_colour(fp, path, ref, buf, sizeof buf, err, err_len);
        goto out;
    }
    static const char *keys[] = {"r_max_px", "spot_total_dn_per_us", "spot_total_err",
                                 "aperture_px", "spot_exposure_us", "center_x_px", "center_y_px"};
    static const double lo[] = {1, 1e-300, 0, 0.5, PC_EXPOSURE_US_MIN, -PC_CENTER_PX_ABS_MAX,
                                -PC_CENTER_PX_ABS_MAX};
    static const double hi[] = {PC_MAX_FRAME_SIDE, 1e30, 1e30, 1e4, PC_EXPOSURE_US_MAX,
                                PC_CENTER_PX_ABS_MAX, PC_CENTER_PX_ABS_MAX};
    if ((rc = header_value(fp, path, &line, "bins", PC_BINS_MIN, PC_BINS_MAX, &bins, err, err_len)))
        goto out;
    if (bins != floor(bins)) {
        rc = fw_errf(-EINVAL, err, err_len, "%s:2: bins = %g, expected a whole number", path, bins);
        goto out;
    }
    for (int i = 0; i < 7; i++)
        if ((rc = header_value(fp, path, &line, keys[i], lo[i], hi[i], &v[i], err, err_len)))
            goto out;
    if (v[4] != floor(v[4])) {
        rc = fw_errf(-EINVAL, err, err_len, "%s:7: spot_exposure_us = %g, expected a whole number of us",
                     path, v[4]);
        goto out;
    }
    ref->bins = (uint32_t)bins;
    ref->r_max_px = v[0];
    ref->spot_dn_per_us = v[1];
    ref->spot_err_dn_per_us = v[2];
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
        line++;
        if ((rc = bin_row(fp, path, line, k, buf, sizeof buf, &ref->profile, err, err_len)))
            goto out;
    }
    if (fgets(buf, sizeof buf, fp)) {
        rc = fw_errf(-EINVAL, err, err_len, "%s:%u: data after the last bin", path, line + 1);
        goto out;
    }
    ref->valid = 1;
out:
    fclose(fp);
    if (rc) memset(ref, 0, sizeof *ref);
    return rc;
}
