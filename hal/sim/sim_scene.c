/* Scene files (tests/scenes/README.md): `key = value` lines, `#` comments. Every key is
 * validated as it is read; a bad line is refused with "path:line: what, expected what". */
#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "pc_limits.h"
#include "sim_internal.h"

#define XSTR(x) #x
#define STR(x) XSTR(x)

#define SIM_MAX_PIXELS (1u << 26) /* largest sensor: 67 Mpx, 512 MiB of double per map */
/* Beyond this HG's 1 + g^2 - 2 g cos(theta) cancels in double precision (to nothing near
 * g = 1 - 1e-8), and the peak, 0.006 degrees wide, is far below any pixel. */
#define SIM_G_MAX 0.9999

static const char *const fx_names[SIM_FX_COUNT] = {
    "single_scattering", "direct_spot", "black_level", "shot_noise", "read_noise", "quantisation",
    "clipping", "multiple_scattering", "glare", "vignetting", "fixed_pattern", "hot_pixels",
    "dead_pixels", "prnu", "dark_current", "bayer", "beam_tilt", "glass_bottom", "camera_rotation",
};
#define FX_LIST                                                                                          \
    "single_scattering direct_spot black_level shot_noise read_noise quantisation clipping "             \
    "multiple_scattering glare vignetting fixed_pattern hot_pixels dead_pixels prnu dark_current bayer " \
    "beam_tilt glass_bottom camera_rotation"

static const char *const bayer_names[4] = {"RGGB", "BGGR", "GRBG", "GBRG"};

const char *sim_effect_name(sim_effect fx)
{
    return (unsigned)fx < SIM_FX_COUNT ? fx_names[fx] : "unknown";
}

int sim_scene_has(const struct sim_scene *s, sim_effect fx)
{
    return s && (unsigned)fx < SIM_FX_COUNT && ((s->effects >> fx) & 1u);
}

static void channel_from_main(struct sim_scene *s, int ch)
{
    struct sim_channel *c = &s->chan[ch];
    c->phase = s->phase;
    c->medium_none = s->medium_none;
    if (s->phase.kind == PC_PHASE_TABLE) {
        memcpy(c->table_theta_rad, s->table_theta_rad, s->phase.table_n * sizeof(double));
        memcpy(c->table_p, s->table_p, s->phase.table_n * sizeof(double));
        c->phase.table_theta_rad = c->table_theta_rad;
        c->phase.table_p = c->table_p;
    }
    memcpy(c->table_path, s->table_path, sizeof c->table_path);
}

/* The standard bench: milk-like HG 0.9 on the 12-bit sensor (tests/scenes/milk_hg09.scene). */
void sim_scene_default(struct sim_scene *s)
{
    memset(s, 0, sizeof *s);
    s->phase.kind = PC_PHASE_HG;
    s->phase.g = 0.9;
    s->phase.w = 1.0;
    s->ss_per_mm = 0.004;
    s->st_per_mm = 0.004;
    s->depth_mm = 50.0;
    s->pixel_mm = 0.05;
    s->width_px = 2028;
    s->height_px = 1520;
    s->beam_x_px = 1014.0;
    s->beam_y_px = 760.0;
    s->beam_radius_mm = 0.2;
    s->beam_power_e_per_us = 3.503e5;
    s->exposure_us = 1000;
    s->analogue_gain = 1.0;
    s->gain_dn_per_e = 1.0;
    s->black_level_dn = 256.0;
    s->read_noise_e = 2.5;
    s->bit_depth = 12;
    s->seed = 1;
    s->effects = SIM_FX_DEFAULT_MASK;
    s->ms_photons = 1000000;
    s->ms_min_order = 2;
    s->ms_max_order = 1000;
    s->ms_bin_mm = 0.25;
    s->glare_fraction = 0.01;
    s->glare_core_px = 2.0;
    s->glare_tail_px = 30.0;
    s->glare_tail_power = 1.5;
    s->glare_tail_weight = 0.5;
    s->camera_distance_mm = 150.0;
    s->sensor_seed = 1;
    s->fpn_dn = 1.0;
    s->prnu_sigma = 0.01;
    s->hot_fraction = 1e-4;
    s->hot_pixel_e_per_s = 1e6;
    s->dead_fraction = 1e-4;
    s->dark_current_e_per_s = 10.0;
    s->bayer_order = SIM_BAYER_RGGB;
    for (int ch = 0; ch < SIM_CHANNELS; ch++) {
        channel_from_main(s, ch);
        s->chan[ch].ss_per_mm = s->ss_per_mm;
        s->chan[ch].st_per_mm = s->st_per_mm;
        s->chan[ch].beam_power_e_per_us = s->beam_power_e_per_us;
    }
    s->beam_tilt_deg = 0.0;
    s->beam_tilt_azimuth_deg = 0.0;
    s->glass_thickness_mm = 3.0;
    s->glass_index = 1.5;
    s->medium_index = 1.333;
    s->camera_rotation_deg = 0.0;
}

void sim_scene_medium(const struct sim_scene *s, int ch, struct sim_medium_view *m)
{
    if (ch < 0 || ch >= SIM_CHANNELS) {
        m->phase = &s->phase;
        m->none = s->medium_none;
        m->ss_per_mm = s->ss_per_mm;
        m->st_per_mm = s->st_per_mm;
        m->beam_power_e_per_us = s->beam_power_e_per_us;
        return;
    }
    const struct sim_channel *c = &s->chan[ch];
    m->phase = &c->phase;
    m->none = c->medium_none;
    m->ss_per_mm = c->ss_per_mm;
    m->st_per_mm = c->st_per_mm;
    m->beam_power_e_per_us = c->beam_power_e_per_us;
}

/* ---- the keys ---- */
enum key_id {
    K_MEDIUM, K_SS, K_ST, K_DEPTH, K_PIXEL, K_WIDTH, K_HEIGHT, K_BEAM_X, K_BEAM_Y, K_RADIUS,
    K_POWER, K_EXPOSURE, K_AGAIN, K_GAIN, K_BLACK, K_READ, K_BITS, K_SEED, K_EFFECTS,
    K_MS_PHOTONS, K_MS_MIN, K_MS_MAX, K_MS_BIN,
    K_GLARE_F, K_GLARE_CORE, K_GLARE_TAIL, K_GLARE_POW, K_GLARE_W,
    K_CAM_DIST, K_FLAT,
    K_SENSOR_SEED, K_FPN, K_PRNU, K_HOT_F, K_HOT_E, K_DEAD_F, K_DARK,
    K_BAYER, K_MED_R, K_MED_G, K_MED_B, K_SS_R, K_SS_G, K_SS_B, K_ST_R, K_ST_G, K_ST_B,
    K_P_R, K_P_G, K_P_B,
    K_TILT, K_TILT_AZ, K_GLASS_T, K_GLASS_N, K_MED_N, K_ROT,
    K_PROJ_BLACK, K_PROJ_LATENCY,
    K_COUNT
};
enum vtype { V_MEDIUM, V_REAL, V_U32, V_U64, V_EFFECTS, V_BAYER, V_FLAT };

struct key_def {
    const char *name;
    enum vtype type;
    size_t off;
    double lo, hi;
    int lo_open; /* 1: lo itself is refused */
    const char *expect;
    int ch;      /* V_MEDIUM: the channel, -1 for the main medium */
};

#define F(field) offsetof(struct sim_scene, field)
#define MEDIUM_EXPECT "hg G, tthg G1 G2 W (|G| <= 0.9999, 0 <= W <= 1), table FILE.csv or none"
static const struct key_def keys[K_COUNT] = {
    [K_MEDIUM] = {"medium", V_MEDIUM, 0, 0, 0, 0, MEDIUM_EXPECT, -1},
    [K_SS] = {"ss_per_mm", V_REAL, F(ss_per_mm), 0, 1, 0, "a scattering coefficient in 1/mm, 0 to 1", 0},
    [K_ST] = {"st_per_mm", V_REAL, F(st_per_mm), PC_ST_PER_MM_MIN, PC_ST_PER_MM_MAX, 0, "an extinction coefficient in 1/mm, ss_per_mm to " STR(PC_ST_PER_MM_MAX), 0},
    [K_DEPTH] = {"depth_mm", V_REAL, F(depth_mm), PC_DEPTH_MM_MIN_EXCL, PC_DEPTH_MM_MAX, 1, "a depth in mm, above " STR(PC_DEPTH_MM_MIN_EXCL) " and at most " STR(PC_DEPTH_MM_MAX), 0},
    [K_PIXEL] = {"pixel_mm", V_REAL, F(pixel_mm), PC_PIXEL_MM_MIN_EXCL, PC_PIXEL_MM_MAX, 1, "a pixel pitch on the screen in mm, above " STR(PC_PIXEL_MM_MIN_EXCL) " and at most " STR(PC_PIXEL_MM_MAX), 0},
    [K_WIDTH] = {"sensor_width_px", V_U32, F(width_px), PC_SENSOR_PX_MIN, PC_SENSOR_PX_MAX, 0, "a whole number of pixels, " STR(PC_SENSOR_PX_MIN) " to " STR(PC_SENSOR_PX_MAX), 0},
    [K_HEIGHT] = {"sensor_height_px", V_U32, F(height_px), PC_SENSOR_PX_MIN, PC_SENSOR_PX_MAX, 0, "a whole number of pixels, " STR(PC_SENSOR_PX_MIN) " to " STR(PC_SENSOR_PX_MAX), 0},
    [K_BEAM_X] = {"beam_x_px", V_REAL, F(beam_x_px), -PC_SENSOR_PX_MAX, 2 * PC_SENSOR_PX_MAX, 0, "a column in px, -sensor_width_px to 2 sensor_width_px", 0},
    [K_BEAM_Y] = {"beam_y_px", V_REAL, F(beam_y_px), -PC_SENSOR_PX_MAX, 2 * PC_SENSOR_PX_MAX, 0, "a row in px, -sensor_height_px to 2 sensor_height_px", 0},
    [K_RADIUS] = {"beam_radius_mm", V_REAL, F(beam_radius_mm), 0, 50, 1, "a radius in mm, above 0 and at most 50", 0},
    [K_POWER] = {"beam_power_e_per_us", V_REAL, F(beam_power_e_per_us), 0, 1e12, 0, "electrons per us, 0 to 1e12", 0},
    [K_EXPOSURE] = {"exposure_us", V_U32, F(exposure_us), PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX, 0, "a whole number of us, " STR(PC_EXPOSURE_US_MIN) " to " STR(PC_EXPOSURE_US_MAX), 0},
    [K_AGAIN] = {"analogue_gain", V_REAL, F(analogue_gain), PC_ANALOGUE_GAIN_MIN, PC_ANALOGUE_GAIN_MAX, 0, "a gain factor, " STR(PC_ANALOGUE_GAIN_MIN) " to " STR(PC_ANALOGUE_GAIN_MAX), 0},
    [K_GAIN] = {"gain_dn_per_e", V_REAL, F(gain_dn_per_e), PC_GAIN_DN_PER_E_MIN_EXCL, PC_GAIN_DN_PER_E_MAX, 1, "DN per electron, above " STR(PC_GAIN_DN_PER_E_MIN_EXCL) " and at most " STR(PC_GAIN_DN_PER_E_MAX), 0},
    [K_BLACK] = {"black_level_dn", V_REAL, F(black_level_dn), 0, 65535, 0, "DN, 0 to 2^bit_depth - 1", 0},
    [K_READ] = {"read_noise_e", V_REAL, F(read_noise_e), 0, 1000, 0, "electrons rms, 0 to 1000", 0},
    [K_BITS] = {"bit_depth", V_U32, F(bit_depth), PC_BIT_DEPTH_MIN, PC_BIT_DEPTH_MAX, 0, "a whole number of bits, " STR(PC_BIT_DEPTH_MIN) " to " STR(PC_BIT_DEPTH_MAX), 0},
    [K_SEED] = {"seed", V_U64, F(seed), 0, 0, 0, "a whole number, 0 to 18446744073709551615", 0},
    [K_EFFECTS] = {"effects", V_EFFECTS, F(effects), 0, 0, 0, "none, or names from: " FX_LIST, 0},
    [K_MS_PHOTONS] = {"ms_photons", V_U64, F(ms_photons), 1, 1e10, 0, "a whole number of photons, 1 to 10000000000", 0},
    [K_MS_MIN] = {"ms_min_order", V_U32, F(ms_min_order), 1, 1000, 0, "a whole scattering order, 1 to ms_max_order", 0},
    [K_MS_MAX] = {"ms_max_order", V_U32, F(ms_max_order), 1, 1000, 0, "a whole scattering order, ms_min_order to 1000", 0},
    [K_MS_BIN] = {"ms_bin_mm", V_REAL, F(ms_bin_mm), 0, 10, 1, "a bin width in mm, above 0 and at most 10", 0},
    [K_GLARE_F] = {"glare_fraction", V_REAL, F(glare_fraction), 0, 1, 0, "a share of the direct power, 0 to 1", 0},
    [K_GLARE_CORE] = {"glare_core_px", V_REAL, F(glare_core_px), 0, 1000, 1, "a Gaussian sd in px, above 0 and at most 1000", 0},
    [K_GLARE_TAIL] = {"glare_tail_px", V_REAL, F(glare_tail_px), 0, 10000, 1, "a tail scale in px, above 0 and at most 10000", 0},
    [K_GLARE_POW] = {"glare_tail_power", V_REAL, F(glare_tail_power), 1, 10, 1, "a power above 1 and at most 10", 0},
    [K_GLARE_W] = {"glare_tail_weight", V_REAL, F(glare_tail_weight), 0, 1, 0, "the tail's share of the glare, 0 to 1", 0},
    [K_CAM_DIST] = {"camera_distance_mm", V_REAL, F(camera_distance_mm), 0, 1e5, 1, "a distance in mm, above 0 and at most 100000", 0},
    [K_FLAT] = {"vignetting_table", V_FLAT, 0, 0, 0, 0, "FILE.csv with rows r_mm,gain", 0},
    [K_SENSOR_SEED] = {"sensor_seed", V_U64, F(sensor_seed), 0, 0, 0, "a whole number, 0 to 18446744073709551615", 0},
    [K_FPN] = {"fpn_dn", V_REAL, F(fpn_dn), 0, 1000, 0, "DN rms, 0 to 1000", 0},
    [K_PRNU] = {"prnu_sigma", V_REAL, F(prnu_sigma), 0, 0.5, 0, "a relative rms, 0 to 0.5", 0},
    [K_HOT_F] = {"hot_fraction", V_REAL, F(hot_fraction), 0, 0.5, 0, "a fraction of the pixels, 0 to 0.5", 0},
    [K_HOT_E] = {"hot_pixel_e_per_s", V_REAL, F(hot_pixel_e_per_s), 0, 1e12, 0, "electrons per second, 0 to 1e12", 0},
    [K_DEAD_F] = {"dead_fraction", V_REAL, F(dead_fraction), 0, 0.5, 0, "a fraction of the pixels, 0 to 0.5", 0},
    [K_DARK] = {"dark_current_e_per_s", V_REAL, F(dark_current_e_per_s), 0, 1e9, 0, "electrons per second, 0 to 1e9", 0},
    [K_BAYER] = {"bayer_order", V_BAYER, F(bayer_order), 0, 0, 0, "RGGB, BGGR, GRBG or GBRG", 0},
    [K_MED_R] = {"medium_r", V_MEDIUM, 0, 0, 0, 0, MEDIUM_EXPECT, 0},
    [K_MED_G] = {"medium_g", V_MEDIUM, 0, 0, 0, 0, MEDIUM_EXPECT, 1},
    [K_MED_B] = {"medium_b", V_MEDIUM, 0, 0, 0, 0, MEDIUM_EXPECT, 2},
    [K_SS_R] = {"ss_r_per_mm", V_REAL, F(chan[0].ss_per_mm), 0, 1, 0, "a scattering coefficient in 1/mm, 0 to 1", 0},
    [K_SS_G] = {"ss_g_per_mm", V_REAL, F(chan[1].ss_per_mm), 0, 1, 0, "a scattering coefficient in 1/mm, 0 to 1", 0},
    [K_SS_B] = {"ss_b_per_mm", V_REAL, F(chan[2].ss_per_mm), 0, 1, 0, "a scattering coefficient in 1/mm, 0 to 1", 0},
    [K_ST_R] = {"st_r_per_mm", V_REAL, F(chan[0].st_per_mm), PC_ST_PER_MM_MIN, PC_ST_PER_MM_MAX, 0, "an extinction coefficient in 1/mm, ss_r_per_mm to " STR(PC_ST_PER_MM_MAX), 0},
    [K_ST_G] = {"st_g_per_mm", V_REAL, F(chan[1].st_per_mm), PC_ST_PER_MM_MIN, PC_ST_PER_MM_MAX, 0, "an extinction coefficient in 1/mm, ss_g_per_mm to " STR(PC_ST_PER_MM_MAX), 0},
    [K_ST_B] = {"st_b_per_mm", V_REAL, F(chan[2].st_per_mm), PC_ST_PER_MM_MIN, PC_ST_PER_MM_MAX, 0, "an extinction coefficient in 1/mm, ss_b_per_mm to " STR(PC_ST_PER_MM_MAX), 0},
    [K_P_R] = {"beam_power_r_e_per_us", V_REAL, F(chan[0].beam_power_e_per_us), 0, 1e12, 0, "electrons per us, 0 to 1e12", 0},
    [K_P_G] = {"beam_power_g_e_per_us", V_REAL, F(chan[1].beam_power_e_per_us), 0, 1e12, 0, "electrons per us, 0 to 1e12", 0},
    [K_P_B] = {"beam_power_b_e_per_us", V_REAL, F(chan[2].beam_power_e_per_us), 0, 1e12, 0, "electrons per us, 0 to 1e12", 0},
    [K_TILT] = {"beam_tilt_deg", V_REAL, F(beam_tilt_deg), 0, 15, 0, "an angle in degrees, 0 to 15", 0},
    [K_TILT_AZ] = {"beam_tilt_azimuth_deg", V_REAL, F(beam_tilt_azimuth_deg), -360, 360, 0, "an angle in degrees, -360 to 360", 0},
    [K_GLASS_T] = {"glass_thickness_mm", V_REAL, F(glass_thickness_mm), 0, 100, 1, "a thickness in mm, above 0 and at most 100", 0},
    [K_GLASS_N] = {"glass_index", V_REAL, F(glass_index), 1, 3, 0, "a refractive index, medium_index to 3", 0},
    [K_MED_N] = {"medium_index", V_REAL, F(medium_index), 1, 3, 0, "a refractive index, 1 to glass_index", 0},
    [K_ROT] = {"camera_rotation_deg", V_REAL, F(camera_rotation_deg), -360, 360, 0, "an angle in degrees, -360 to 360", 0},
    [K_PROJ_BLACK] = {"projector_black", V_REAL, F(projector_black), 0, 0.1, 0, "a fraction of the lit power, 0 to 0.1", 0},
    [K_PROJ_LATENCY] = {"projector_latency_us", V_REAL, F(projector_latency_us), 0, 1e7, 0, "microseconds, 0 to 10000000", 0},
};
#undef F

/* A printable, bounded copy of untrusted text for an error message. */
static const char *quote(char *dst, size_t n, const char *src)
{
    if (n < 4) {
        if (n)
            dst[0] = '\0';
        return dst;
    }
    size_t i = 0, max = n - 4;
    for (; i < max && src[i]; i++)
        dst[i] = isprint((unsigned char)src[i]) ? src[i] : '?';
    if (src[i]) {
        memcpy(dst + i, "...", 3);
        i += 3;
    }
    dst[i] = '\0';
    return dst;
}

static char *trim(char *s)
{
    while (*s && isspace((unsigned char)*s))
        s++;
    size_t n = strlen(s);
    while (n > 0 && isspace((unsigned char)s[n - 1]))
        s[--n] = '\0';
    return s;
}

static int parse_real(const char *v, double *out)
{
    char *end;
    if (!*v || isspace((unsigned char)*v))
        return -1;
    double x = strtod(v, &end);
    if (end == v || *end != '\0' || !isfinite(x))
        return -1;
    *out = x;
    return 0;
}

static int parse_u64(const char *v, uint64_t *out)
{
    size_t n = strlen(v);
    if (n == 0 || n > 20)
        return -1;
    for (size_t i = 0; i < n; i++)
        if (!isdigit((unsigned char)v[i]))
            return -1;
    errno = 0;
    unsigned long long x = strtoull(v, NULL, 10);
    if (errno == ERANGE)
        return -1;
    *out = (uint64_t)x;
    return 0;
}

static int in_range(const struct key_def *k, double v)
{
    return isfinite(v) && (k->lo_open ? v > k->lo : v >= k->lo) && v <= k->hi;
}

/* ---- checks on a scene however it was made ---- */
static int check_phase(const pc_phase *ph, const char **what)
{
    switch (ph->kind) {
    case PC_PHASE_HG:
        if (!(fabs(ph->g) <= SIM_G_MAX)) {
            *what = "hg: |G| at most 0.9999";
            return -1;
        }
        return 0;
    case PC_PHASE_TTHG:
        if (!(fabs(ph->g) <= SIM_G_MAX) || !(fabs(ph->g2) <= SIM_G_MAX) || !(ph->w >= 0.0 && ph->w <= 1.0)) {
            *what = "tthg: |G1|, |G2| at most 0.9999 and W in 0..1";
            return -1;
        }
        return 0;
    case PC_PHASE_TABLE:
        if (!ph->table_theta_rad || !ph->table_p || ph->table_n < 2 || ph->table_n > SIM_TABLE_MAX) {
            *what = "table: 2 to 4096 points expected";
            return -1;
        }
        for (uint32_t i = 0; i < ph->table_n; i++) {
            double t = ph->table_theta_rad[i], p = ph->table_p[i];
            if (!isfinite(t) || !isfinite(p) || !(p > 0.0) || t < 0.0 || t > M_PI ||
                (i > 0 && !(t > ph->table_theta_rad[i - 1]))) {
                *what = "table: theta ascending in 0..pi and p positive and finite";
                return -1;
            }
        }
        return 0;
    }
    *what = "unknown phase-function kind";
    return -1;
}

static const char *const chan_suffix[SIM_CHANNELS] = {"_r", "_g", "_b"};

int sim_scene_check(const struct sim_scene *s, char *err, size_t err_len)
{
    if (!s) {
        (void)hal_errf(0, err, err_len, "scene: NULL, expected a scene");
        return -EINVAL;
    }
    for (int k = 0; k < K_COUNT; k++) {
        const struct key_def *d = &keys[k];
        const char *base = (const char *)s + d->off;
        double v;
        if (d->type == V_REAL)
            memcpy(&v, base, sizeof v);
        else if (d->type == V_U32) {
            uint32_t u;
            memcpy(&u, base, sizeof u);
            v = u;
        } else if (d->type == V_U64 && d->hi > 0) {
            uint64_t u;
            memcpy(&u, base, sizeof u);
            v = (double)u;
        } else
            continue;
        if (!in_range(d, v)) {
            (void)hal_errf(0, err, err_len, "scene: %s = %g is out of range, expected %s", d->name, v, d->expect);
            return -EINVAL;
        }
    }
    const char *what = NULL;
    if (check_phase(&s->phase, &what) != 0) {
        (void)hal_errf(0, err, err_len, "scene: medium is invalid, expected %s", what);
        return -EINVAL;
    }
    if (s->st_per_mm < s->ss_per_mm) {
        (void)hal_errf(0, err, err_len, "scene: st_per_mm %g is below ss_per_mm %g, expected st_per_mm >= ss_per_mm",
                s->st_per_mm, s->ss_per_mm);
        return -EINVAL;
    }
    if (s->medium_none && s->ss_per_mm != 0.0) {
        (void)hal_errf(0, err, err_len, "scene: medium none with ss_per_mm %g, expected ss_per_mm = 0", s->ss_per_mm);
        return -EINVAL;
    }
    for (int ch = 0; ch < SIM_CHANNELS; ch++) {
        const struct sim_channel *c = &s->chan[ch];
        if (check_phase(&c->phase, &what) != 0) {
            (void)hal_errf(0, err, err_len, "scene: medium%s is invalid, expected %s", chan_suffix[ch], what);
            return -EINVAL;
        }
        if (c->st_per_mm < c->ss_per_mm) {
            (void)hal_errf(0, err, err_len, "scene: st%s_per_mm %g is below ss%s_per_mm %g, expected st >= ss",
                    chan_suffix[ch], c->st_per_mm, chan_suffix[ch], c->ss_per_mm);
            return -EINVAL;
        }
        if (c->medium_none && c->ss_per_mm != 0.0) {
            (void)hal_errf(0, err, err_len, "scene: medium%s none with ss%s_per_mm %g, expected 0", chan_suffix[ch],
                    chan_suffix[ch], c->ss_per_mm);
            return -EINVAL;
        }
    }
    /* a misaligned beam may miss the sensor: up to one sensor size beyond each edge */
    if (s->beam_x_px > 2.0 * s->width_px || s->beam_x_px < -(double)s->width_px ||
        s->beam_y_px > 2.0 * s->height_px || s->beam_y_px < -(double)s->height_px) {
        (void)hal_errf(0, err, err_len, "scene: beam (%g, %g) is too far off the %ux%u sensor, expected -%u..%u, -%u..%u",
                s->beam_x_px, s->beam_y_px, s->width_px, s->height_px, s->width_px, 2 * s->width_px,
                s->height_px, 2 * s->height_px);
        return -EINVAL;
    }
    double max_dn = ldexp(1.0, (int)s->bit_depth) - 1.0;
    if (s->black_level_dn > max_dn) {
        (void)hal_errf(0, err, err_len, "scene: black_level_dn %g does not fit bit_depth %u, expected at most %g",
                s->black_level_dn, s->bit_depth, max_dn);
        return -EINVAL;
    }
    if ((uint64_t)s->width_px * s->height_px > SIM_MAX_PIXELS) {
        (void)hal_errf(0, err, err_len, "scene: sensor %ux%u is too large, expected at most %u pixels", s->width_px,
                s->height_px, SIM_MAX_PIXELS);
        return -EINVAL;
    }
    if (s->effects >> SIM_FX_COUNT) {
        (void)hal_errf(0, err, err_len, "scene: effects 0x%x has unknown bits, expected bits below 0x%x", s->effects,
                1u << SIM_FX_COUNT);
        return -EINVAL;
    }
    if (sim_scene_has(s, SIM_FX_BEAM_TILT) && sim_scene_has(s, SIM_FX_GLASS_BOTTOM)) {
        (void)hal_errf(0, err, err_len, "scene: beam_tilt with glass_bottom is not modelled, expected at most one of them");
        return -EINVAL;
    }
    if (s->ms_min_order > s->ms_max_order) {
        (void)hal_errf(0, err, err_len, "scene: ms_min_order %u above ms_max_order %u, expected min <= max", s->ms_min_order,
                s->ms_max_order);
        return -EINVAL;
    }
    if (s->glass_index < s->medium_index) {
        (void)hal_errf(0, err, err_len, "scene: glass_index %g below medium_index %g, expected glass_index >= medium_index",
                s->glass_index, s->medium_index);
        return -EINVAL;
    }
    if (s->bayer_order > SIM_BAYER_GBRG) {
        (void)hal_errf(0, err, err_len, "scene: bayer_order %u, expected 0 to 3 (RGGB BGGR GRBG GBRG)", s->bayer_order);
        return -EINVAL;
    }
    if (s->flat_n > SIM_TABLE_MAX || s->flat_n == 1) {
        (void)hal_errf(0, err, err_len, "scene: vignetting table of %u rows, expected 0 (cos^4) or 2 to 4096", s->flat_n);
        return -EINVAL;
    }
    for (uint32_t i = 0; i < s->flat_n; i++)
        if (!isfinite(s->flat_r_mm[i]) || !(s->flat_gain[i] > 0.0) || !isfinite(s->flat_gain[i]) ||
            (i == 0 ? s->flat_r_mm[0] != 0.0 : !(s->flat_r_mm[i] > s->flat_r_mm[i - 1]))) {
            (void)hal_errf(0, err, err_len, "scene: vignetting table row %u, expected r_mm ascending from 0 and gain > 0", i);
            return -EINVAL;
        }
    return 0;
}

/* ---- two-column CSV tables: the phase function and the flat field ---- */
struct where {
    const char *path;
    unsigned line;
    char *err;
    size_t err_len;
};

struct csv_spec {
    const char *col_a, *col_b, *what_a; /* header names; what column a holds, for messages */
    double a_lo, a_hi;                 /* column a in [a_lo, a_hi], from a_lo exactly, ascending */
    int must_end;                      /* column a ends at a_hi exactly */
};

/* Reads "a,b" rows (header first) into xa, xb; returns the row count or -errno. */
static int load_csv2(const char *tpath, const struct csv_spec *sp, double *xa, double *xb, const struct where *at)
{
    char q[64];
    FILE *f = fopen(tpath, "r");
    if (!f) {
        int e = errno;
        (void)hal_errf(0, at->err, at->err_len, "%s:%u: cannot open table '%s': %s, expected a readable CSV file",
                at->path, at->line, quote(q, sizeof q, tpath), strerror(e));
        return -e;
    }
    char *buf = NULL;
    size_t cap = 0;
    ssize_t len;
    unsigned line = 0, first_line = 0, last_line = 0;
    int header = 0, rc = 0;
    uint32_t n = 0;
    while ((len = getline(&buf, &cap, f)) >= 0) {
        line++;
        if (memchr(buf, '\0', (size_t)len)) {
            (void)hal_errf(0, at->err, at->err_len, "%s:%u: NUL byte in the line, expected text", tpath, line);
            rc = -EINVAL;
            break;
        }
        char *hash = strchr(buf, '#');
        if (hash)
            *hash = '\0';
        char *t = trim(buf);
        if (!*t)
            continue;
        char *comma = strchr(t, ',');
        if (!comma || strchr(comma + 1, ',')) {
            (void)hal_errf(0, at->err, at->err_len, "%s:%u: '%s' is not two fields, expected %s,%s", tpath, line,
                    quote(q, sizeof q, t), sp->col_a, sp->col_b);
            rc = -EINVAL;
            break;
        }
        *comma = '\0';
        char *a = trim(t), *b = trim(comma + 1);
        if (!header) {
            if (strcmp(a, sp->col_a) != 0 || strcmp(b, sp->col_b) != 0) {
                (void)hal_errf(0, at->err, at->err_len, "%s:%u: header '%s,%s', expected %s,%s", tpath, line,
                        quote(q, 24, a), quote(q + 32, 24, b), sp->col_a, sp->col_b);
                rc = -EINVAL;
                break;
            }
            header = 1;
            continue;
        }
        double va, vb;
        if (parse_real(a, &va) != 0 || parse_real(b, &vb) != 0) {
            (void)hal_errf(0, at->err, at->err_len, "%s:%u: '%s,%s' is not two numbers, expected %s,%s", tpath, line,
                    quote(q, 24, a), quote(q + 32, 24, b), sp->col_a, sp->col_b);
            rc = -EINVAL;
            break;
        }
        if (n >= SIM_TABLE_MAX) {
            (void)hal_errf(0, at->err, at->err_len, "%s:%u: more than %d rows, expected at most %d", tpath, line,
                    SIM_TABLE_MAX, SIM_TABLE_MAX);
            rc = -EINVAL;
            break;
        }
        if (va < sp->a_lo || va > sp->a_hi || (n > 0 && !(va > xa[n - 1]))) {
            (void)hal_errf(0, at->err, at->err_len, "%s:%u: %s %g, expected %s in %g..%g, above the row before", tpath,
                    line, sp->col_a, va, sp->what_a, sp->a_lo, sp->a_hi);
            rc = -EINVAL;
            break;
        }
        if (!(vb > 0.0)) {
            (void)hal_errf(0, at->err, at->err_len, "%s:%u: %s = %g, expected a positive value", tpath, line, sp->col_b, vb);
            rc = -EINVAL;
            break;
        }
        if (n == 0)
            first_line = line;
        last_line = line;
        xa[n] = va;
        xb[n] = vb;
        n++;
    }
    if (rc == 0 && ferror(f)) {
        int e = errno ? errno : EIO;
        (void)hal_errf(0, at->err, at->err_len, "%s:%u: cannot read table '%s': %s, expected a readable CSV file",
                at->path, at->line, quote(q, sizeof q, tpath), strerror(e));
        rc = -e;
    }
    free(buf);
    fclose(f);
    if (rc != 0)
        return rc;
    if (!header || n < 2) {
        (void)hal_errf(0, at->err, at->err_len, "%s:%u: %u rows, expected a header %s,%s and at least 2 rows", tpath,
                line, n, sp->col_a, sp->col_b);
        return -EINVAL;
    }
    if (xa[0] != sp->a_lo) {
        (void)hal_errf(0, at->err, at->err_len, "%s:%u: table starts at %g %s, expected it to start at %g", tpath,
                first_line, xa[0], sp->what_a, sp->a_lo);
        return -EINVAL;
    }
    if (sp->must_end && xa[n - 1] != sp->a_hi) {
        (void)hal_errf(0, at->err, at->err_len, "%s:%u: table ends at %g %s, expected it to end at %g", tpath, last_line,
                xa[n - 1], sp->what_a, sp->a_hi);
        return -EINVAL;
    }
    return (int)n;
}

/* A path relative to the scene file's folder. */
static int resolve_path(const char *rest, char *out, const struct where *at)
{
    const char *slash = strrchr(at->path, '/');
    int dir_len = (rest[0] == '/' || !slash) ? 0 : (int)(slash - at->path + 1);
    int n = snprintf(out, SIM_PATH_MAX, "%.*s%s", dir_len, at->path, rest);
    if (n < 0 || n >= SIM_PATH_MAX) {
        (void)hal_errf(0, at->err, at->err_len, "%s:%u: table path is too long, expected at most %d characters", at->path,
                at->line, SIM_PATH_MAX - 1);
        return -EINVAL;
    }
    return 0;
}

/* The medium a key writes: the main one or a channel's. */
struct medium_slot {
    pc_phase *phase;
    int *none;
    double *theta, *p;
    char *path;
};

static struct medium_slot slot_of(struct sim_scene *s, int ch)
{
    struct medium_slot m;
    if (ch < 0) {
        m = (struct medium_slot){&s->phase, &s->medium_none, s->table_theta_rad, s->table_p, s->table_path};
    } else {
        struct sim_channel *c = &s->chan[ch];
        m = (struct medium_slot){&c->phase, &c->medium_none, c->table_theta_rad, c->table_p, c->table_path};
    }
    return m;
}

/* CSV "theta_deg,p" (header first), theta from 0 to 180 ascending, p > 0; normalised to 4 pi. */
static int load_table(const char *tpath, const struct medium_slot *m, const struct where *at)
{
    static const struct csv_spec spec = {"theta_deg", "p", "degrees", 0.0, 180.0, 1};
    int n = load_csv2(tpath, &spec, m->theta, m->p, at);
    if (n < 0)
        return n;
    for (int i = 0; i < n; i++)
        m->theta[i] *= M_PI / 180.0;
    m->theta[n - 1] = M_PI;
    pc_phase ph = {0};
    ph.kind = PC_PHASE_TABLE;
    ph.table_theta_rad = m->theta;
    ph.table_p = m->p;
    ph.table_n = (uint32_t)n;
    double integral = pc_phase_sphere_integral(&ph);
    if (!(integral > 0.0) || !isfinite(integral)) {
        (void)hal_errf(0, at->err, at->err_len, "%s:%u: integral over the sphere is %g, expected a positive number",
                tpath, at->line, integral);
        return -EINVAL;
    }
    for (int i = 0; i < n; i++)
        m->p[i] *= 4.0 * M_PI / integral;
    *m->phase = ph;
    *m->none = 0;
    return 0;
}

static int parse_medium(char *v, struct sim_scene *s, int ch, const char *key, const struct where *at)
{
    char q[64];
    struct medium_slot m = slot_of(s, ch);
    char *kind = v, *rest = v;
    while (*rest && !isspace((unsigned char)*rest))
        rest++;
    if (*rest)
        *rest++ = '\0';
    rest = trim(rest);
    if (strcmp(kind, "none") == 0) {
        if (*rest)
            goto bad;
        /* clear water: no scatterer; the phase stays a valid placeholder */
        pc_phase ph = {0};
        ph.kind = PC_PHASE_HG;
        ph.w = 1.0;
        *m.phase = ph;
        *m.none = 1;
        m.path[0] = '\0';
        return 0;
    }
    if (strcmp(kind, "table") == 0) {
        if (!*rest)
            goto bad;
        char tpath[SIM_PATH_MAX];
        if (resolve_path(rest, tpath, at) != 0)
            return -EINVAL;
        memcpy(m.path, tpath, strlen(tpath) + 1);
        return load_table(tpath, &m, at);
    }
    double x[3];
    int want = strcmp(kind, "hg") == 0 ? 1 : strcmp(kind, "tthg") == 0 ? 3 : 0;
    if (want == 0)
        goto bad;
    int got = 0;
    char *tok = rest;
    while (*tok) {
        char *end = tok;
        while (*end && !isspace((unsigned char)*end))
            end++;
        char c = *end;
        *end = '\0';
        if (got >= want || parse_real(tok, &x[got]) != 0)
            goto bad;
        got++;
        if (!c)
            break;
        tok = trim(end + 1);
    }
    if (got != want)
        goto bad;
    pc_phase ph = {0};
    ph.kind = want == 1 ? PC_PHASE_HG : PC_PHASE_TTHG;
    ph.g = x[0];
    ph.g2 = want == 3 ? x[1] : 0.0;
    ph.w = want == 3 ? x[2] : 1.0;
    const char *what;
    if (check_phase(&ph, &what) != 0) {
        (void)hal_errf(0, at->err, at->err_len, "%s:%u: %s out of range (%s), expected %s", at->path, at->line, key, what,
                MEDIUM_EXPECT);
        return -EINVAL;
    }
    *m.phase = ph;
    *m.none = 0;
    m.path[0] = '\0';
    return 0;
bad:
    (void)hal_errf(0, at->err, at->err_len, "%s:%u: bad %s '%s', expected %s", at->path, at->line, key,
            quote(q, sizeof q, kind), MEDIUM_EXPECT);
    return -EINVAL;
}

/* vignetting_table = FILE.csv: rows r_mm,gain, r from 0 ascending (the distance on the screen
 * from the lens axis), gain > 0; linear between rows, the last gain beyond. */
static int parse_flat(char *v, struct sim_scene *s, const struct where *at)
{
    static const struct csv_spec spec = {"r_mm", "gain", "mm", 0.0, 1e6, 0};
    char tpath[SIM_PATH_MAX];
    if (resolve_path(v, tpath, at) != 0)
        return -EINVAL;
    int n = load_csv2(tpath, &spec, s->flat_r_mm, s->flat_gain, at);
    if (n < 0)
        return n;
    s->flat_n = (uint32_t)n;
    memcpy(s->flat_path, tpath, strlen(tpath) + 1);
    return 0;
}

static int parse_effects(char *v, uint32_t *out, const struct where *at)
{
    char q[64];
    uint32_t mask = 0;
    int count = 0, none = 0;
    char *tok = v;
    while (*tok) {
        char *end = tok;
        while (*end && !isspace((unsigned char)*end))
            end++;
        char c = *end;
        *end = '\0';
        int fx = -1;
        for (int i = 0; i < SIM_FX_COUNT; i++)
            if (strcmp(tok, fx_names[i]) == 0)
                fx = i;
        if (strcmp(tok, "none") == 0)
            none = 1;
        else if (fx < 0) {
            (void)hal_errf(0, at->err, at->err_len, "%s:%u: unknown effect '%s', expected %s", at->path, at->line,
                    quote(q, sizeof q, tok), keys[K_EFFECTS].expect);
            return -EINVAL;
        } else if (mask & (1u << fx)) {
            (void)hal_errf(0, at->err, at->err_len, "%s:%u: effect %s listed twice, expected each effect once",
                    at->path, at->line, tok);
            return -EINVAL;
        } else
            mask |= 1u << fx;
        count++;
        if (!c)
            break;
        tok = trim(end + 1);
    }
    if (none && count != 1) {
        (void)hal_errf(0, at->err, at->err_len, "%s:%u: 'none' with other effects, expected none alone or a list",
                at->path, at->line);
        return -EINVAL;
    }
    *out = mask;
    return 0;
}

static int parse_value(int k, char *v, struct sim_scene *s, const struct where *at)
{
    const struct key_def *d = &keys[k];
    char *base = (char *)s + d->off;
    char q[64];
    switch (d->type) {
    case V_MEDIUM:
        return parse_medium(v, s, d->ch, d->name, at);
    case V_EFFECTS:
        return parse_effects(v, &s->effects, at);
    case V_FLAT:
        return parse_flat(v, s, at);
    case V_BAYER:
        for (uint32_t i = 0; i < 4; i++)
            if (strcmp(v, bayer_names[i]) == 0) {
                s->bayer_order = i;
                return 0;
            }
        break;
    case V_REAL: {
        double x;
        if (parse_real(v, &x) != 0)
            break;
        if (!in_range(d, x))
            goto range;
        memcpy(base, &x, sizeof x);
        return 0;
    }
    case V_U32:
    case V_U64: {
        uint64_t x;
        if (parse_u64(v, &x) != 0)
            break;
        if (d->type == V_U64) {
            if (d->hi > 0 && !in_range(d, (double)x))
                goto range;
            memcpy(base, &x, sizeof x);
            return 0;
        }
        if (!in_range(d, (double)x))
            goto range;
        uint32_t u = (uint32_t)x;
        memcpy(base, &u, sizeof u);
        return 0;
    }
    }
    (void)hal_errf(0, at->err, at->err_len, "%s:%u: bad value '%s' for %s, expected %s", at->path, at->line,
            quote(q, sizeof q, v), d->name, d->expect);
    return -EINVAL;
range:
    (void)hal_errf(0, at->err, at->err_len, "%s:%u: %s = %s is out of range, expected %s", at->path, at->line, d->name,
            quote(q, sizeof q, v), d->expect);
    return -EINVAL;
}

/* Cross-key rules and defaults that follow other keys, reported at the line of the key that
 * broke them. */
static int check_across(struct sim_scene *s, const unsigned *seen, const char *path, char *err, size_t len)
{
    if (s->medium_none) {
        if (seen[K_SS] && s->ss_per_mm != 0.0) {
            (void)hal_errf(0, err, len, "%s:%u: ss_per_mm %g with medium none, expected 0 (clear water has no scatterer)",
                    path, seen[K_SS], s->ss_per_mm);
            return -EINVAL;
        }
        s->ss_per_mm = 0.0;
    }
    if (!seen[K_ST])
        s->st_per_mm = s->ss_per_mm;
    else if (s->st_per_mm < s->ss_per_mm) {
        (void)hal_errf(0, err, len, "%s:%u: st_per_mm %g is below ss_per_mm %g, expected st_per_mm >= ss_per_mm", path,
                seen[K_ST], s->st_per_mm, s->ss_per_mm);
        return -EINVAL;
    }
    /* each channel follows the main medium unless its own keys say otherwise; its absorption
     * st - ss too */
    for (int ch = 0; ch < SIM_CHANNELS; ch++) {
        struct sim_channel *c = &s->chan[ch];
        int k_med = K_MED_R + ch, k_ss = K_SS_R + ch, k_st = K_ST_R + ch, k_p = K_P_R + ch;
        if (!seen[k_med])
            channel_from_main(s, ch);
        if (c->medium_none) {
            if (seen[k_ss] && c->ss_per_mm != 0.0) {
                (void)hal_errf(0, err, len, "%s:%u: %s %g with %s none, expected 0 (clear water has no scatterer)", path,
                        seen[k_ss], keys[k_ss].name, c->ss_per_mm, keys[k_med].name);
                return -EINVAL;
            }
            c->ss_per_mm = 0.0;
        } else if (!seen[k_ss])
            c->ss_per_mm = s->ss_per_mm;
        if (!seen[k_st])
            c->st_per_mm = s->st_per_mm - s->ss_per_mm + c->ss_per_mm;
        if (c->st_per_mm < c->ss_per_mm) {
            unsigned line = seen[k_st] ? seen[k_st] : seen[k_ss];
            (void)hal_errf(0, err, len, "%s:%u: %s %g is below %s %g, expected %s >= %s", path, line, keys[k_st].name,
                    c->st_per_mm, keys[k_ss].name, c->ss_per_mm, keys[k_st].name, keys[k_ss].name);
            return -EINVAL;
        }
        if (!(c->st_per_mm <= PC_ST_PER_MM_MAX)) {
            (void)hal_errf(0, err, len, "%s:%u: %s %g is out of range, expected at most " STR(PC_ST_PER_MM_MAX), path,
                    seen[k_ss] ? seen[k_ss] : seen[K_SS], keys[k_st].name, c->st_per_mm);
            return -EINVAL;
        }
        if (!seen[k_p])
            c->beam_power_e_per_us = s->beam_power_e_per_us;
        if (seen[k_med] || seen[k_ss] || seen[k_st] || seen[k_p])
            s->channel_media = 1;
    }
    if (!seen[K_BEAM_X])
        s->beam_x_px = 0.5 * s->width_px;
    if (!seen[K_BEAM_Y])
        s->beam_y_px = 0.5 * s->height_px;
    if (s->beam_x_px > 2.0 * s->width_px || s->beam_x_px < -(double)s->width_px) {
        (void)hal_errf(0, err, len, "%s:%u: beam_x_px %g is too far off the sensor, expected -%u to %u", path,
                seen[K_BEAM_X], s->beam_x_px, s->width_px, 2 * s->width_px);
        return -EINVAL;
    }
    if (s->beam_y_px > 2.0 * s->height_px || s->beam_y_px < -(double)s->height_px) {
        (void)hal_errf(0, err, len, "%s:%u: beam_y_px %g is too far off the sensor, expected -%u to %u", path,
                seen[K_BEAM_Y], s->beam_y_px, s->height_px, 2 * s->height_px);
        return -EINVAL;
    }
    double max_dn = ldexp(1.0, (int)s->bit_depth) - 1.0;
    if (s->black_level_dn > max_dn) {
        (void)hal_errf(0, err, len, "%s:%u: black_level_dn %g does not fit bit_depth %u, expected at most %g", path,
                seen[K_BLACK] ? seen[K_BLACK] : seen[K_BITS], s->black_level_dn, s->bit_depth, max_dn);
        return -EINVAL;
    }
    if ((uint64_t)s->width_px * s->height_px > SIM_MAX_PIXELS) {
        unsigned line = seen[K_WIDTH] > seen[K_HEIGHT] ? seen[K_WIDTH] : seen[K_HEIGHT];
        (void)hal_errf(0, err, len, "%s:%u: sensor %ux%u is too large, expected at most %u pixels", path, line,
                s->width_px, s->height_px, SIM_MAX_PIXELS);
        return -EINVAL;
    }
    if (sim_scene_has(s, SIM_FX_BEAM_TILT) && sim_scene_has(s, SIM_FX_GLASS_BOTTOM)) {
        (void)hal_errf(0, err, len, "%s:%u: beam_tilt with glass_bottom is not modelled, expected at most one of them",
                path, seen[K_EFFECTS]);
        return -EINVAL;
    }
    if (s->ms_min_order > s->ms_max_order) {
        unsigned line = seen[K_MS_MIN] > seen[K_MS_MAX] ? seen[K_MS_MIN] : seen[K_MS_MAX];
        (void)hal_errf(0, err, len, "%s:%u: ms_min_order %u above ms_max_order %u, expected ms_min_order <= ms_max_order",
                path, line, s->ms_min_order, s->ms_max_order);
        return -EINVAL;
    }
    if (s->glass_index < s->medium_index) {
        unsigned line = seen[K_GLASS_N] > seen[K_MED_N] ? seen[K_GLASS_N] : seen[K_MED_N];
        (void)hal_errf(0, err, len, "%s:%u: glass_index %g below medium_index %g, expected glass_index >= medium_index "
                          "(no total internal reflection at the medium/glass face)",
                path, line, s->glass_index, s->medium_index);
        return -EINVAL;
    }
    return 0;
}

/* ---- fault keys (tests/scenes/README.md "Faults"): `fault_NAME_after = N`, the fault strikes
 * once at the first capture (light switch, light read) after N captures ---- */
static const char *const fault_keys[SIM_FAULT_COUNT] = {
    [SIM_FAULT_CAMERA_TIMEOUT] = "fault_camera_timeout_after",
    [SIM_FAULT_SHORT_FRAME] = "fault_short_frame_after",
    [SIM_FAULT_CORRUPT_FRAME] = "fault_corrupt_frame_after",
    [SIM_FAULT_CAMERA_VANISH] = "fault_camera_vanish_after",
    [SIM_FAULT_LIGHT_SWITCH] = "fault_light_switch_after",
    [SIM_FAULT_LIGHT_READBACK] = "fault_light_readback_after",
};
#define FAULT_AFTER_MAX 1000000u

/* 1 if key is a fault key (then 0 in *rc or -EINVAL with err set), 0 if it is not one. */
static int parse_fault_key(const char *key, const char *val, struct sim_scene *s,
                           unsigned *seen_line, const struct where *at, int *rc)
{
    char q[64];
    for (int f = 0; f < SIM_FAULT_COUNT; f++) {
        if (strcmp(key, fault_keys[f]))
            continue;
        uint64_t n;
        *rc = 0;
        if (seen_line[f]) {
            (void)hal_errf(0, at->err, at->err_len, "%s:%u: %s repeated (first on line %u), expected "
                           "each key once", at->path, at->line, key, seen_line[f]);
            *rc = -EINVAL;
        } else if (parse_u64(val, &n) || n > FAULT_AFTER_MAX) {
            (void)hal_errf(0, at->err, at->err_len, "%s:%u: %s = %s, expected a whole number of "
                           "captures, 0 to %u", at->path, at->line, key, quote(q, sizeof q, val),
                           FAULT_AFTER_MAX);
            *rc = -EINVAL;
        } else {
            seen_line[f] = at->line;
            s->faults |= 1u << f;
            s->fault_after[f] = (uint32_t)n;
        }
        return 1;
    }
    return 0;
}

static void fault_key_list(char *dst, size_t n)
{
    size_t at = strlen(dst);
    for (int f = 0; f < SIM_FAULT_COUNT && at + 1 < n; f++) {
        int w = snprintf(dst + at, n - at, " %s", fault_keys[f]);
        if (w < 0)
            break;
        at += (size_t)w;
    }
}
/* ---- end of the fault keys ---- */

/* "expected one of ..." for an unknown key, made from the table. */
static void key_list(char *dst, size_t n)
{
    size_t at = 0;
    dst[0] = '\0';
    for (int k = 0; k < K_COUNT && at + 1 < n; k++) {
        int w = snprintf(dst + at, n - at, "%s%s", k ? " " : "", keys[k].name);
        if (w < 0)
            break;
        at += (size_t)w;
    }
    fault_key_list(dst, n);
}

int sim_scene_load(const char *path, struct sim_scene *out, char *err, size_t err_len)
{
    if (err && err_len)
        err[0] = '\0';
    if (!path || !out) {
        (void)hal_errf(0, err, err_len, "scene: NULL argument, expected a path and a scene");
        return -EINVAL;
    }
    char q[64];
    FILE *f = fopen(path, "r");
    if (!f) {
        int e = errno;
        (void)hal_errf(0, err, err_len, "%s:0: cannot open: %s, expected a readable scene file", path, strerror(e));
        return -e;
    }
    struct sim_scene *s = malloc(sizeof *s);
    if (!s) {
        fclose(f);
        (void)hal_errf(0, err, err_len, "%s:0: out of memory, expected %zu bytes", path, sizeof *s);
        return -ENOMEM;
    }
    sim_scene_default(s);
    unsigned seen[K_COUNT] = {0}; /* line of each key, 0: not given */
    unsigned seen_fault[SIM_FAULT_COUNT] = {0};
    struct where at = {path, 0, err, err_len};
    char *buf = NULL;
    size_t cap = 0;
    ssize_t len;
    int rc = 0;
    while (rc == 0 && (len = getline(&buf, &cap, f)) >= 0) {
        at.line++;
        if (memchr(buf, '\0', (size_t)len)) {
            (void)hal_errf(0, err, err_len, "%s:%u: NUL byte in the line, expected text", path, at.line);
            rc = -EINVAL;
            break;
        }
        char *hash = strchr(buf, '#');
        if (hash)
            *hash = '\0';
        char *line = trim(buf);
        if (!*line)
            continue;
        char *eq = strchr(line, '=');
        if (!eq) {
            (void)hal_errf(0, err, err_len, "%s:%u: no '=' in '%s', expected key = value", path, at.line,
                    quote(q, sizeof q, line));
            rc = -EINVAL;
            break;
        }
        *eq = '\0';
        char *key = trim(line), *val = trim(eq + 1);
        if (!*key) {
            (void)hal_errf(0, err, err_len, "%s:%u: no key before '=', expected key = value", path, at.line);
            rc = -EINVAL;
            break;
        }
        if (parse_fault_key(key, val, s, seen_fault, &at, &rc))
            continue;
        int k = -1;
        for (int i = 0; i < K_COUNT; i++)
            if (strcmp(key, keys[i].name) == 0)
                k = i;
        if (k < 0) {
            char list[1400];
            key_list(list, sizeof list);
            (void)hal_errf(0, err, err_len, "%s:%u: unknown key '%s', expected one of %s", path, at.line,
                    quote(q, sizeof q, key), list);
            rc = -EINVAL;
            break;
        }
        if (seen[k]) {
            (void)hal_errf(0, err, err_len, "%s:%u: %s repeated (first on line %u), expected each key once", path, at.line,
                    keys[k].name, seen[k]);
            rc = -EINVAL;
            break;
        }
        seen[k] = at.line;
        if (!*val) {
            (void)hal_errf(0, err, err_len, "%s:%u: %s has no value, expected %s", path, at.line, keys[k].name,
                    keys[k].expect);
            rc = -EINVAL;
            break;
        }
        rc = parse_value(k, val, s, &at);
    }
    if (rc == 0 && ferror(f)) {
        int e = errno ? errno : EIO;
        (void)hal_errf(0, err, err_len, "%s:%u: read error: %s, expected a readable scene file", path, at.line, strerror(e));
        rc = -e;
    }
    free(buf);
    fclose(f);
    if (rc == 0)
        rc = check_across(s, seen, path, err, err_len);
    if (rc == 0 && sim_scene_check(s, err, err_len) != 0)
        rc = -EINVAL; /* every rule above has a line; this only guards their agreement */
    if (rc == 0) {
        memcpy(out, s, sizeof *s);
        if (out->phase.kind == PC_PHASE_TABLE) {
            out->phase.table_theta_rad = out->table_theta_rad;
            out->phase.table_p = out->table_p;
        }
        for (int ch = 0; ch < SIM_CHANNELS; ch++)
            if (out->chan[ch].phase.kind == PC_PHASE_TABLE) {
                out->chan[ch].phase.table_theta_rad = out->chan[ch].table_theta_rad;
                out->chan[ch].phase.table_p = out->chan[ch].table_p;
            }
    }
    free(s);
    return rc;
}
