/* The simulated bench and its HAL devices: a camera that renders the scene through the sensor
 * stages in order (tests/scenes/README.md "What is rendered"), the light it sees, and a
 * virtual clock. Allocation in sim_bench_create only. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "pc_limits.h"
#include "sim_internal.h"
#include "drm/light_pattern.h"

/* The channel of each cell of the 2x2 mosaic, (col & 1) + 2 (row & 1); R 0, G 1, B 2. */
static void cfa_of(uint32_t order, uint8_t cfa[4])
{
    static const uint8_t pat[4][4] = {{0, 1, 1, 2}, {2, 1, 1, 0}, {1, 0, 2, 1}, {1, 2, 0, 1}};
    memcpy(cfa, pat[order < 4 ? order : 0], 4);
}

/* Seed tags of the streams drawn from seed / sensor_seed (sim_rng_derive). */
enum { TAG_FPN = 1, TAG_PRNU = 2, TAG_DEFECT = 3, TAG_MS = 0x4d53 };

static int sensor_patterns(struct sim_bench *b)
{
    const struct sim_scene *s = &b->scene;
    size_t npx = (size_t)s->width_px * s->height_px;
    struct sim_rng r;
    if (sim_scene_has(s, SIM_FX_FIXED_PATTERN)) {
        if (!(b->fpn_dn = malloc(npx * sizeof *b->fpn_dn)))
            return -ENOMEM;
        sim_rng_seed(&r, sim_rng_derive(s->sensor_seed, TAG_FPN));
        for (size_t i = 0; i < npx; i++)
            b->fpn_dn[i] = (float)(s->fpn_dn * sim_rng_normal(&r));
    }
    if (sim_scene_has(s, SIM_FX_PRNU)) {
        if (!(b->prnu = malloc(npx * sizeof *b->prnu)))
            return -ENOMEM;
        sim_rng_seed(&r, sim_rng_derive(s->sensor_seed, TAG_PRNU));
        for (size_t i = 0; i < npx; i++) {
            double g = 1.0 + s->prnu_sigma * sim_rng_normal(&r);
            b->prnu[i] = (float)(g > 0.0 ? g : 0.0);
        }
    }
    int hot = sim_scene_has(s, SIM_FX_HOT_PIXELS), dead = sim_scene_has(s, SIM_FX_DEAD_PIXELS);
    if (hot || dead) {
        if (!(b->defect = malloc(npx)))
            return -ENOMEM;
        /* one uniform per pixel: hot below hot_fraction, dead above 1 - dead_fraction, so that
         * each kind keeps its places whether or not the other is listed */
        sim_rng_seed(&r, sim_rng_derive(s->sensor_seed, TAG_DEFECT));
        for (size_t i = 0; i < npx; i++) {
            double u = sim_rng_uniform(&r);
            b->defect[i] = hot && u < s->hot_fraction          ? SIM_DEFECT_HOT
                           : dead && u >= 1.0 - s->dead_fraction ? SIM_DEFECT_DEAD
                                                                 : SIM_DEFECT_NONE;
        }
    }
    return 0;
}

int sim_bench_create(const struct sim_scene *scene, struct sim_bench **out, char *err, size_t err_len)
{
    if (err && err_len)
        err[0] = '\0';
    if (!out) {
        (void)hal_errf(0, err, err_len, "bench: NULL output, expected a place for the bench");
        return -EINVAL;
    }
    *out = NULL;
    int rc = sim_scene_check(scene, err, err_len);
    if (rc != 0)
        return rc;
    struct sim_bench *b = calloc(1, sizeof *b);
    if (!b) {
        (void)hal_errf(0, err, err_len, "bench: out of memory, expected %zu bytes", sizeof *b);
        return -ENOMEM;
    }
    /* own copy of the scene; every table is copied into it wherever the caller kept it */
    b->scene = *scene;
    if (scene->phase.kind == PC_PHASE_TABLE) {
        memmove(b->scene.table_theta_rad, scene->phase.table_theta_rad,
                scene->phase.table_n * sizeof(double));
        memmove(b->scene.table_p, scene->phase.table_p, scene->phase.table_n * sizeof(double));
        b->scene.phase.table_theta_rad = b->scene.table_theta_rad;
        b->scene.phase.table_p = b->scene.table_p;
    }
    for (int ch = 0; ch < SIM_CHANNELS; ch++) {
        struct sim_channel *c = &b->scene.chan[ch];
        const pc_phase *src = &scene->chan[ch].phase;
        if (src->kind == PC_PHASE_TABLE) {
            memmove(c->table_theta_rad, src->table_theta_rad, src->table_n * sizeof(double));
            memmove(c->table_p, src->table_p, src->table_n * sizeof(double));
            c->phase.table_theta_rad = c->table_theta_rad;
            c->phase.table_p = c->table_p;
        }
    }
    const struct sim_scene *s = &b->scene;
    sim_gl_init(&b->gl);

    /* camera rotation turns the image about the sensor's middle: the spot moves there and the
     * tilt's azimuth turns with it (radial profiles are unchanged by a rotation) */
    double rot = sim_scene_has(s, SIM_FX_CAMERA_ROTATION) ? s->camera_rotation_deg * (M_PI / 180.0) : 0.0;
    double az = s->beam_tilt_azimuth_deg * (M_PI / 180.0);
    double mx = 0.5 * s->width_px, my = 0.5 * s->height_px, cr = cos(rot), sr = sin(rot);
    double bx = s->beam_x_px - mx, by = s->beam_y_px - my;
    b->spot_x_px = rot != 0.0 ? mx + cr * bx - sr * by : s->beam_x_px;
    b->spot_y_px = rot != 0.0 ? my + sr * bx + cr * by : s->beam_y_px;
    b->axis_x = cos(az + rot);
    b->axis_y = sin(az + rot);

    /* the grid reaches the farthest pixel corner, plus two pixels */
    double fx = fmax(b->spot_x_px, s->width_px - b->spot_x_px), fy = fmax(b->spot_y_px, s->height_px - b->spot_y_px);
    double r_max_mm = (sqrt(fx * fx + fy * fy) + 2.0) * s->pixel_mm;
    size_t npx = (size_t)s->width_px * s->height_px;
    int bayer = sim_scene_has(s, SIM_FX_BAYER);
    int extra = sim_scene_has(s, SIM_FX_MULTIPLE_SCATTERING) || sim_scene_has(s, SIM_FX_GLARE);
    b->n_ch = bayer ? SIM_CHANNELS : 1;
    b->n_opt = bayer || s->channel_media ? SIM_CHANNELS : 1;
    for (int ch = 0; ch < SIM_CHANNELS; ch++)
        b->light_w[ch] = 1.0;
    b->mono_scale = 1.0;
    for (uint32_t ch = 0; ch < b->n_opt && rc == 0; ch++) {
        struct sim_optics *o = &b->opt[ch];
        sim_scene_medium(s, b->n_opt > 1 ? (int)ch : -1, &o->med);
        rc = sim_halo_alloc(&o->halo, &o->med, s, &b->gl, r_max_mm);
        if (rc == 0)
            rc = sim_halo_tabulate(&o->halo);
        if (rc == 0 && extra)
            rc = sim_grid_alloc_like(&o->render, &o->halo.grid, o->halo.grid.n_k);
        if (rc == 0 && sim_scene_has(s, SIM_FX_MULTIPLE_SCATTERING)) {
            rc = sim_ms_alloc(&o->ms, s, o->med.phase, r_max_mm);
            o->ms.seed = sim_rng_derive(s->seed, TAG_MS + ch);
        }
        if (rc == 0 && !(o->map_e_per_us = malloc(npx * sizeof *o->map_e_per_us)))
            rc = -ENOMEM;
    }
    if (rc == 0 && b->n_ch == 1 && b->n_opt > 1 &&
        (!(b->mix_e_per_us = malloc(npx * sizeof(double))) || !(b->sum_e_per_us = malloc(npx * sizeof(double)))))
        rc = -ENOMEM;
    if (rc == 0)
        rc = sensor_patterns(b);
    if (rc != 0) {
        (void)hal_errf(0, err, err_len, "bench: out of memory for a %ux%u frame, expected %zu bytes free per map",
                s->width_px, s->height_px, npx * sizeof(double));
        sim_bench_destroy(b);
        return rc;
    }
    cfa_of(s->bayer_order, b->cfa);
    b->exposure_us = s->exposure_us;
    b->analogue_gain = s->analogue_gain;
    b->format = HAL_PIXFMT_MONO16;
    sim_rng_seed(&b->rng, s->seed);
    *out = b;
    return 0;
}

void sim_bench_destroy(struct sim_bench *b)
{
    if (!b)
        return;
    for (int ch = 0; ch < SIM_CHANNELS; ch++) {
        struct sim_optics *o = &b->opt[ch];
        sim_halo_free(&o->halo);
        sim_grid_free(&o->render);
        sim_ms_free(&o->ms);
        free(o->map_e_per_us);
    }
    free(b->mix_e_per_us);
    free(b->sum_e_per_us);
    free(b->fpn_dn);
    free(b->prnu);
    free(b->defect);
    free(b);
}

const struct sim_scene *sim_bench_scene(const struct sim_bench *b) { return b ? &b->scene : NULL; }

/* Path of the beam in the medium: Z, or Z / cos(tilt) for a tilted beam. */
static double beam_path_mm(const struct sim_scene *s)
{
    return sim_scene_has(s, SIM_FX_BEAM_TILT) ? s->depth_mm / cos(s->beam_tilt_deg * (M_PI / 180.0)) : s->depth_mm;
}

static void ms_geometry(const struct sim_bench *b, const struct sim_optics *o, struct sim_ms_geometry *g)
{
    const struct sim_scene *s = &b->scene;
    double az = s->beam_tilt_azimuth_deg * (M_PI / 180.0);
    memset(g, 0, sizeof *g);
    g->depth_mm = s->depth_mm;
    g->ss_per_mm = o->med.ss_per_mm;
    g->st_per_mm = o->med.st_per_mm;
    g->tilt_rad = sim_scene_has(s, SIM_FX_BEAM_TILT) ? s->beam_tilt_deg * (M_PI / 180.0) : 0.0;
    g->az_x = cos(az);
    g->az_y = sin(az);
    if (sim_scene_has(s, SIM_FX_GLASS_BOTTOM)) {
        g->glass_mm = s->glass_thickness_mm;
        g->n_ratio = s->medium_index / s->glass_index;
    }
    g->power_e_per_us = o->med.beam_power_e_per_us;
}

/* Gain of the lens at pixel (i, j): cos^4 of the field angle for a camera camera_distance_mm
 * under the screen on the axis through the sensor's middle, or the flat-field table. */
static double vignetting_gain(const struct sim_scene *s, uint32_t i, uint32_t j)
{
    double x = (i + 0.5 - 0.5 * s->width_px) * s->pixel_mm, y = (j + 0.5 - 0.5 * s->height_px) * s->pixel_mm;
    double r2 = x * x + y * y;
    if (s->flat_n == 0) {
        double d2 = s->camera_distance_mm * s->camera_distance_mm, c2 = d2 / (d2 + r2);
        return c2 * c2;
    }
    double r = sqrt(r2);
    const double *t = s->flat_r_mm, *g = s->flat_gain;
    uint32_t n = s->flat_n;
    if (r >= t[n - 1])
        return g[n - 1];
    uint32_t lo = 0, hi = n - 1;
    while (hi - lo > 1) {
        uint32_t mid = lo + (hi - lo) / 2;
        if (t[mid] <= r)
            lo = mid;
        else
            hi = mid;
    }
    return g[lo] + (g[hi] - g[lo]) * (r - t[lo]) / (t[hi] - t[lo]);
}

/* What a projector's primary c gives when lit, as a share of white: its black plus the rest
 * in proportion to the colour's level; white is 1 whatever the black. */
static double lit_level(const struct sim_bench *b, int c)
{
    double black = b->scene.projector_black;
    return black + (1.0 - black) * b->light_w[c];
}

/* A mono sensor under the three primaries (per-channel media): the lit colour's mix of the
 * channels' maps, and the sum the black shows; again at each colour change once the maps exist. */
static void mono_mix(struct sim_bench *b)
{
    if (!b->map_ready || !b->mix_e_per_us)
        return;
    const size_t npx = (size_t)b->scene.width_px * b->scene.height_px;
    const double *m0 = b->opt[0].map_e_per_us, *m1 = b->opt[1].map_e_per_us, *m2 = b->opt[2].map_e_per_us;
    const double l0 = lit_level(b, 0), l1 = lit_level(b, 1), l2 = lit_level(b, 2);
    for (size_t i = 0; i < npx; i++) {
        b->mix_e_per_us[i] = l0 * m0[i] + l1 * m1[i] + l2 * m2[i];
        b->sum_e_per_us[i] = m0[i] + m1[i] + m2[i];
    }
}

/* Light-on electrons per us per pixel; the optics do not depend on exposure or gain, so this
 * is computed once, at the first frame that needs it (the Monte Carlo runs then). */
static void ensure_map(struct sim_bench *b)
{
    if (b->map_ready)
        return;
    const struct sim_scene *s = &b->scene;
    const size_t npx = (size_t)s->width_px * s->height_px;
    const int ss = sim_scene_has(s, SIM_FX_SINGLE_SCATTERING), ms = sim_scene_has(s, SIM_FX_MULTIPLE_SCATTERING);
    const int glare = sim_scene_has(s, SIM_FX_GLARE), spot = sim_scene_has(s, SIM_FX_DIRECT_SPOT);
    for (uint32_t ch = 0; ch < b->n_opt; ch++) {
        struct sim_optics *o = &b->opt[ch];
        memset(o->map_e_per_us, 0, npx * sizeof *o->map_e_per_us);
        /* direct power D = P exp(-st L) (docs/PHYSICS.md "Absolute scattering") */
        double d = o->med.beam_power_e_per_us * exp(-o->med.st_per_mm * beam_path_mm(s));
        const struct sim_grid *g = &o->halo.grid;
        if (ms || glare) {
            if (ss)
                sim_grid_add_grid(&o->render, &o->halo.grid, 1.0);
            if (ms) {
                struct sim_ms_geometry geo;
                ms_geometry(b, o, &geo);
                sim_ms_run(&o->ms, &geo);
                sim_grid_add_fn(&o->render, 0, sim_ms_phi, &o->ms, 1.0);
            }
            if (glare && s->glare_fraction > 0.0) {
                struct sim_glare gl = {s->glare_core_px, s->glare_tail_px, s->glare_tail_power, s->glare_tail_weight,
                                       s->beam_radius_mm / s->pixel_mm, s->pixel_mm, &b->gl};
                sim_grid_add_fn(&o->render, 0, sim_glare_phi, &gl, s->glare_fraction * d);
            }
            g = &o->render;
        }
        if (ss || ms || glare)
            sim_grid_render(g, s->pixel_mm, s->width_px, s->height_px, b->spot_x_px, b->spot_y_px, b->axis_x,
                            b->axis_y, o->map_e_per_us);
        if (spot)
            sim_spot_render(glare ? (1.0 - s->glare_fraction) * d : d, s->beam_radius_mm / s->pixel_mm, s->width_px,
                            s->height_px, b->spot_x_px, b->spot_y_px, o->map_e_per_us);
        if (sim_scene_has(s, SIM_FX_VIGNETTING))
            for (uint32_t j = 0; j < s->height_px; j++)
                for (uint32_t i = 0; i < s->width_px; i++)
                    o->map_e_per_us[(size_t)j * s->width_px + i] *= vignetting_gain(s, i, j);
    }
    b->map_ready = 1;
    mono_mix(b);
}

#define OPTICS_MASK                                                                                              \
    ((1u << SIM_FX_SINGLE_SCATTERING) | (1u << SIM_FX_DIRECT_SPOT) | (1u << SIM_FX_MULTIPLE_SCATTERING) |     \
     (1u << SIM_FX_GLARE))
#define LIGHT_STAGES                                                                                             \
    (OPTICS_MASK | (1u << SIM_FX_VIGNETTING) | (1u << SIM_FX_BEAM_TILT) | (1u << SIM_FX_GLASS_BOTTOM) |         \
     (1u << SIM_FX_CAMERA_ROTATION) | (1u << SIM_FX_PRNU) | (1u << SIM_FX_BAYER))
#define ALWAYS_STAGES                                                                                            \
    ((1u << SIM_FX_BLACK_LEVEL) | (1u << SIM_FX_SHOT_NOISE) | (1u << SIM_FX_READ_NOISE) |                       \
     (1u << SIM_FX_QUANTISATION) | (1u << SIM_FX_CLIPPING) | (1u << SIM_FX_FIXED_PATTERN) |                     \
     (1u << SIM_FX_HOT_PIXELS) | (1u << SIM_FX_DEAD_PIXELS) | (1u << SIM_FX_DARK_CURRENT))

static void count_stages(struct sim_bench *b, uint32_t mask)
{
    uint32_t m = b->scene.effects & mask;
    for (int fx = 0; fx < SIM_FX_COUNT; fx++)
        b->stage_runs[fx] += (m >> fx) & 1u;
}

/* Whether the optics contribute to a frame taken with the light in this state; counts the
 * stages that act only on light. */
static int optics_on(struct sim_bench *b, int light_on)
{
    if ((!light_on && !(b->scene.projector_black > 0.0)) || !(b->scene.effects & OPTICS_MASK))
        return 0;
    ensure_map(b);
    count_stages(b, LIGHT_STAGES);
    return 1;
}

/* What the electron stages make of pixel idx (channel ch) before noise: optics times PRNU,
 * plus dark current and a hot pixel's own; nothing at all from a dead pixel. */
struct e_stages {
    int optics, prnu, dark, defects;
    double t_us, dark_e, hot_e;
    const double *map[SIM_CHANNELS]; /* per sensor channel: the optics' electrons per us */
    double light[SIM_CHANNELS];      /* and what the light makes of them (colour, black) */
};

static inline double mean_e(const struct sim_bench *b, const struct e_stages *k, size_t idx, uint32_t ch)
{
    double e = k->optics ? k->t_us * k->light[ch] * k->map[ch][idx] : 0.0;
    if (k->prnu && k->optics)
        e *= b->prnu[idx];
    if (k->dark)
        e += k->dark_e;
    if (k->defects && b->defect[idx] != SIM_DEFECT_NONE)
        e = b->defect[idx] == SIM_DEFECT_HOT ? e + k->hot_e : 0.0;
    return e;
}

/* The state of the light seen at at_ns: a switch shows projector_latency_us after it. */
static int light_seen_at(const struct sim_bench *b, uint64_t at_ns)
{
    double late_ns = b->scene.projector_latency_us * 1e3;
    if (b->light_on != b->light_prev && at_ns >= b->light_switch_ns &&
        (double)(at_ns - b->light_switch_ns) < late_ns)
        return b->light_prev;
    return b->light_on;
}
static int light_seen(const struct sim_bench *b) { return light_seen_at(b, b->clock_ns); }

static void e_stages_of(const struct sim_bench *b, int optics, int light_on, struct e_stages *k)
{
    const struct sim_scene *s = &b->scene;
    k->optics = optics;
    const double black = s->projector_black;
    for (uint32_t c = 0; c < SIM_CHANNELS; c++) {
        if (b->n_ch > 1) { /* bayer: channel c sees primary c */
            k->map[c] = b->opt[c].map_e_per_us;
            k->light[c] = light_on ? lit_level(b, (int)c) : black;
        } else if (b->n_opt > 1) { /* mono, per-channel media: the mixes ensure_map made */
            k->map[c] = light_on ? b->mix_e_per_us : b->sum_e_per_us;
            k->light[c] = light_on ? 1.0 : black;
        } else {
            k->map[c] = b->opt[0].map_e_per_us;
            k->light[c] = light_on ? black + (1.0 - black) * b->mono_scale : black;
        }
    }
    k->prnu = b->prnu != NULL;
    k->dark = sim_scene_has(s, SIM_FX_DARK_CURRENT);
    k->defects = b->defect != NULL;
    k->t_us = b->exposure_us;
    /* dark current and hot pixels grow linearly with the exposure */
    k->dark_e = s->dark_current_e_per_s * 1e-6 * b->exposure_us;
    k->hot_e = s->hot_pixel_e_per_s * 1e-6 * b->exposure_us;
}

static inline uint32_t mosaic_ch(const struct sim_bench *b, uint32_t i, uint32_t j)
{
    return b->n_ch > 1 ? b->cfa[(i & 1u) + 2u * (j & 1u)] : 0u;
}

int sim_bench_expected_e(struct sim_bench *b, int light_on, double *out, size_t n)
{
    if (!b || !out)
        return -EINVAL;
    const struct sim_scene *s = &b->scene;
    size_t npx = (size_t)s->width_px * s->height_px;
    if (n < npx)
        return -ENOSPC;
    struct e_stages k;
    e_stages_of(b, optics_on(b, light_on), light_on, &k);
    count_stages(b, (1u << SIM_FX_DARK_CURRENT) | (1u << SIM_FX_HOT_PIXELS) | (1u << SIM_FX_DEAD_PIXELS));
    if (!k.optics && !k.dark && !k.defects) {
        memset(out, 0, npx * sizeof *out);
        return 0;
    }
    for (uint32_t j = 0; j < s->height_px; j++)
        for (uint32_t i = 0; i < s->width_px; i++) {
            size_t idx = (size_t)j * s->width_px + i;
            out[idx] = mean_e(b, &k, idx, mosaic_ch(b, i, j));
        }
    return 0;
}

/* The sensor stages in their order: electrons (optics with vignetting and mosaic, PRNU, dark
 * current, hot and dead pixels, shot noise, read noise), DN (gain, black level, fixed
 * pattern), quantisation, clipping. Each runs only when the scene lists it. */
static void render(struct sim_bench *b, void *buf, hal_pixfmt fmt)
{
    const struct sim_scene *s = &b->scene;
    const size_t npx = (size_t)s->width_px * s->height_px;
    /* a frame sees the light as it is at the middle of its exposure */
    const int seen = light_seen_at(b, b->clock_ns + (uint64_t)b->exposure_us * 500u);
    const int optics = optics_on(b, seen);
    const int shot = sim_scene_has(s, SIM_FX_SHOT_NOISE), read = sim_scene_has(s, SIM_FX_READ_NOISE);
    const int black = sim_scene_has(s, SIM_FX_BLACK_LEVEL), quant = sim_scene_has(s, SIM_FX_QUANTISATION);
    const int clip = sim_scene_has(s, SIM_FX_CLIPPING);
    const double sigma_e = s->read_noise_e;
    const double dn_per_e = s->gain_dn_per_e * b->analogue_gain; /* analogue gain scales DN per e- */
    const double offset_dn = black ? s->black_level_dn : 0.0;
    const double max_dn = ldexp(1.0, (int)s->bit_depth) - 1.0;
    struct e_stages k;
    e_stages_of(b, optics, seen, &k);
    const int simple = !k.prnu && !k.dark && !k.defects && b->n_ch == 1;
    const float *fpn = b->fpn_dn;
    const uint32_t planes = fmt == HAL_PIXFMT_RGB16_PLANAR ? 3u : 1u;
    for (uint32_t p = 0; p < planes; p++) {
        uint16_t *out16 = (uint16_t *)buf + p * npx;
        float *out32 = buf;
        for (uint32_t j = 0; j < s->height_px; j++)
            for (uint32_t i = 0; i < s->width_px; i++) {
                size_t idx = (size_t)j * s->width_px + i;
                double e;
                if (simple)
                    e = optics ? k.t_us * k.light[0] * k.map[0][idx] : 0.0;
                else
                    e = mean_e(b, &k, idx, planes == 3 ? p : mosaic_ch(b, i, j));
                if (shot)
                    e = sim_rng_poisson(&b->rng, e);
                if (read)
                    e += sigma_e * sim_rng_normal(&b->rng);
                double dn = e * dn_per_e + offset_dn;
                if (fpn)
                    dn += fpn[idx]; /* a dark offset in DN, the same in every frame */
                if (quant)
                    dn = floor(dn + 0.5);
                if (clip)
                    dn = dn < 0.0 ? 0.0 : (dn > max_dn ? max_dn : dn);
                if (fmt == HAL_PIXFMT_F32)
                    out32[idx] = (float)dn;
                else
                    out16[idx] = (uint16_t)dn; /* MONO16 needs quantisation and clipping: dn is a valid sample */
            }
    }
    count_stages(b, ALWAYS_STAGES);
}

/* ---- camera ---- */
static struct sim_bench *bench_of(const void *dev_data) { return (struct sim_bench *)dev_data; }

static int cam_get_info(const struct hal_camera *cam, struct hal_camera_info *info)
{
    struct sim_bench *b = bench_of(cam->data);
    if (!b || !info)
        return -EINVAL;
    memset(info, 0, sizeof *info);
    snprintf(info->name, sizeof info->name, "phasecam simulated camera");
    info->max_width = b->scene.width_px;
    info->max_height = b->scene.height_px;
    info->bit_depth = b->scene.bit_depth;
    info->black_level_dn = sim_scene_has(&b->scene, SIM_FX_BLACK_LEVEL) ? b->scene.black_level_dn : 0.0;
    return 0;
}

/* Fault f of the scene strikes now (once): it is given and its capture count has passed. */
static int fault_strikes(struct sim_bench *b, sim_fault f)
{
    uint32_t bit = 1u << f;
    if (!(b->scene.faults & bit) || (b->faults_struck & bit) || b->sequence < b->scene.fault_after[f])
        return 0;
    b->faults_struck |= bit;
    return 1;
}

static int cam_configure(const struct hal_camera *cam, uint32_t width, uint32_t height, hal_pixfmt fmt)
{
    struct sim_bench *b = bench_of(cam->data);
    if (!b)
        return -EINVAL;
    b->camera_gone = 0; /* a vanished camera is back once configured again (re-plugged) */
    const struct sim_scene *s = &b->scene;
    if (width != s->width_px || height != s->height_px)
        return -EINVAL;
    if (fmt == HAL_PIXFMT_MONO16 || fmt == HAL_PIXFMT_RGB16_PLANAR) {
        if (!sim_scene_has(s, SIM_FX_QUANTISATION) || !sim_scene_has(s, SIM_FX_CLIPPING))
            return -EINVAL; /* a uint16 sample must be whole and in range */
        if (fmt == HAL_PIXFMT_RGB16_PLANAR && !sim_scene_has(s, SIM_FX_BAYER))
            return -EINVAL; /* three planes need three channels */
    } else if (fmt != HAL_PIXFMT_F32)
        return -EINVAL;
    b->format = fmt;
    b->configured = 1;
    return 0;
}

static int cam_set_exposure(const struct hal_camera *cam, uint32_t exposure_us)
{
    struct sim_bench *b = bench_of(cam->data);
    if (!b || exposure_us < PC_EXPOSURE_US_MIN || exposure_us > PC_EXPOSURE_US_MAX)
        return -EINVAL;
    b->exposure_us = exposure_us;
    return 0;
}

static int cam_set_gain(const struct hal_camera *cam, double analogue_gain)
{
    struct sim_bench *b = bench_of(cam->data);
    if (!b || !(analogue_gain >= PC_ANALOGUE_GAIN_MIN && analogue_gain <= PC_ANALOGUE_GAIN_MAX))
        return -EINVAL;
    b->analogue_gain = analogue_gain;
    return 0;
}

/* SIM_FAULT_CORRUPT_FRAME: every 16th row of the first plane garbled, bits above the depth */
static void corrupt(struct sim_bench *b, void *buf)
{
    const struct sim_scene *s = &b->scene;
    for (uint32_t y = 0; y < s->height_px; y += 16)
        for (uint32_t x = 0; x < s->width_px; x++) {
            size_t i = (size_t)y * s->width_px + x;
            if (b->format == HAL_PIXFMT_F32)
                ((float *)buf)[i] = NAN;
            else if (s->bit_depth < 16)
                ((uint16_t *)buf)[i] |= (uint16_t)(0xFFFFu << s->bit_depth);
            else
                ((uint16_t *)buf)[i] = (uint16_t)(x * 2654435761u >> 16); /* noise */
        }
}

static int cam_capture(const struct hal_camera *cam, void *buf, size_t buf_bytes, uint32_t timeout_ms,
                       struct hal_frame_info *info)
{
    struct sim_bench *b = bench_of(cam->data);
    if (!b || !buf)
        return -EINVAL;
    if (b->fail_next) {
        int e = b->fail_next;
        b->fail_next = 0;
        return e;
    }
    if (b->camera_gone)
        return -ENODEV;
    if (fault_strikes(b, SIM_FAULT_CAMERA_VANISH)) {
        b->camera_gone = 1;
        return -ENODEV;
    }
    if (!b->configured)
        return -EINVAL;
    const struct sim_scene *s = &b->scene;
    if (fault_strikes(b, SIM_FAULT_CAMERA_TIMEOUT)) {
        b->clock_ns += (uint64_t)timeout_ms * 1000000u; /* the frame never came */
        return -ETIMEDOUT;
    }
    size_t need = (size_t)s->width_px * s->height_px * hal_pixfmt_bytes(b->format);
    if (buf_bytes < need)
        return -ENOSPC;
    if (timeout_ms != 0 && (uint64_t)b->exposure_us > (uint64_t)timeout_ms * 1000u) {
        b->clock_ns += (uint64_t)timeout_ms * 1000000u; /* the frame never came */
        return -ETIMEDOUT;
    }
    uint64_t start_ns = b->clock_ns;
    render(b, buf, b->format);
    b->clock_ns += (uint64_t)b->exposure_us * 1000u;
    int short_frame = fault_strikes(b, SIM_FAULT_SHORT_FRAME);
    if (fault_strikes(b, SIM_FAULT_CORRUPT_FRAME))
        corrupt(b, buf);
    if (info) {
        memset(info, 0, sizeof *info);
        info->timestamp_ns = start_ns;
        info->sequence = b->sequence;
        info->width = s->width_px;
        info->height = s->height_px;
        info->stride = s->width_px;
        info->format = b->format;
        info->exposure_us = b->exposure_us;
        info->analogue_gain = b->analogue_gain;
        info->saturation_dn = sim_scene_has(s, SIM_FX_CLIPPING) ? ldexp(1.0, (int)s->bit_depth) - 1.0 : 1e30;
        info->black_level_dn = sim_scene_has(s, SIM_FX_BLACK_LEVEL) ? s->black_level_dn : 0.0;
        /* the mosaic: sim_bayer's orders are HAL_CFA_*'s less one */
        info->cfa = sim_scene_has(s, SIM_FX_BAYER) && b->format == HAL_PIXFMT_MONO16
                        ? HAL_CFA_RGGB + s->bayer_order : HAL_CFA_NONE;
        if (short_frame)
            info->height = s->height_px / 2; /* the transfer ended halfway */
    }
    b->sequence++;
    return 0;
}

static void cam_close(const struct hal_camera *cam)
{
    struct sim_bench *b = bench_of(cam->data);
    if (b)
        b->configured = 0;
}

static const struct hal_camera_api sim_camera_api = {
    .get_info = cam_get_info,
    .configure = cam_configure,
    .set_exposure_us = cam_set_exposure,
    .set_gain = cam_set_gain,
    .capture = cam_capture,
    .close = cam_close,
};

int sim_camera_init(struct hal_camera *cam, struct sim_bench *b)
{
    if (!cam || !b)
        return -EINVAL;
    cam->name = "sim";
    cam->api = &sim_camera_api;
    cam->data = b;
    return 0;
}

/* ---- light ---- */
static int light_set(const struct hal_light *light, int on)
{
    struct sim_bench *b = bench_of(light->data);
    if (!b)
        return -EINVAL;
    if (fault_strikes(b, SIM_FAULT_LIGHT_SWITCH))
        return -EIO;
    if ((on != 0) != b->light_on) {
        b->light_prev = light_seen(b);
        b->light_switch_ns = b->clock_ns;
    }
    b->light_on = on != 0;
    return 0;
}

static int light_get(const struct hal_light *light, int *on)
{
    struct sim_bench *b = bench_of(light->data);
    if (!b || !on)
        return -EINVAL;
    *on = fault_strikes(b, SIM_FAULT_LIGHT_READBACK) ? !b->light_on : b->light_on;
    return 0;
}

static void light_close(const struct hal_light *light)
{
    struct sim_bench *b = bench_of(light->data);
    if (b)
        b->light_on = b->light_prev = 0;
}

/* The lit colour per primary; the mono mix made again if the maps exist already. */
static void set_rgb(struct sim_bench *b, const uint8_t rgb[3])
{
    for (int c = 0; c < SIM_CHANNELS; c++)
        b->light_w[c] = rgb[c] / 255.0;
    b->mono_scale = (b->light_w[0] + b->light_w[1] + b->light_w[2]) / 3.0;
    mono_mix(b);
}

static int light_set_color(const struct hal_light *light, const uint8_t rgb[3])
{
    struct sim_bench *b = bench_of(light->data);
    if (!b || !rgb || (!rgb[0] && !rgb[1] && !rgb[2]))
        return -EINVAL;
    if (b->light_on)
        return -EBUSY;
    set_rgb(b, rgb);
    return 0;
}

static const struct hal_light_api sim_light_api = {.set = light_set, .get = light_get, .close = light_close,
                                                   .set_color = light_set_color};

int sim_light_init(struct hal_light *light, struct sim_bench *b)
{
    if (!light || !b)
        return -EINVAL;
    light->name = "sim";
    light->api = &sim_light_api;
    light->data = b;
    return 0;
}

int sim_light_set_pattern(struct hal_light *light, const struct hal_light_pattern *p)
{
    struct sim_bench *b = light && light->api == &sim_light_api ? bench_of(light->data) : NULL;
    if (!b || !p || b->map_ready)
        return -EINVAL;
    set_rgb(b, p->rgb);
    return 0;
}

/* ---- clock: virtual time, advanced by exposures and sleeps ---- */
static int clock_now(const struct hal_clock *clk, uint64_t *ns)
{
    struct sim_bench *b = bench_of(clk->data);
    if (!b || !ns)
        return -EINVAL;
    *ns = b->clock_ns;
    return 0;
}

static int clock_sleep(const struct hal_clock *clk, uint64_t us)
{
    struct sim_bench *b = bench_of(clk->data);
    if (!b || us > (UINT64_MAX - b->clock_ns) / 1000u)
        return -EINVAL;
    b->clock_ns += us * 1000u;
    return 0;
}

static const struct hal_clock_api sim_clock_api = {.now_ns = clock_now, .sleep_us = clock_sleep};

int sim_clock_init(struct hal_clock *clk, struct sim_bench *b)
{
    if (!clk || !b)
        return -EINVAL;
    clk->name = "sim";
    clk->api = &sim_clock_api;
    clk->data = b;
    return 0;
}

/* ---- test-only knobs ---- */
uint64_t sim_bench_stage_runs(const struct sim_bench *b, sim_effect fx)
{
    return b && (unsigned)fx < SIM_FX_COUNT ? b->stage_runs[fx] : 0;
}

void sim_bench_set_seed(struct sim_bench *b, uint64_t seed)
{
    if (!b)
        return;
    b->scene.seed = seed;
    sim_rng_seed(&b->rng, seed);
}

void sim_bench_fail_next_capture(struct sim_bench *b, int neg_errno)
{
    if (b)
        b->fail_next = neg_errno > 0 ? -neg_errno : neg_errno;
}

double sim_bench_phi_e_per_mm_us(const struct sim_bench *b, double r_mm)
{
    return b ? sim_halo_phi(&b->opt[0].halo, r_mm) : NAN;
}

double sim_bench_truth_p(const struct sim_bench *b, double theta_deg)
{
    if (!b)
        return NAN;
    return b->scene.medium_none ? 0.0 : pc_phase_eval(&b->scene.phase, theta_deg * (M_PI / 180.0));
}

double sim_bench_halo_e_per_mm2_us(const struct sim_bench *b, int ch, double dx_mm, double dy_mm)
{
    if (!b || ch < 0 || (uint32_t)ch >= b->n_ch)
        return NAN;
    const struct sim_halo *h = &b->opt[ch].halo;
    double r = sqrt(dx_mm * dx_mm + dy_mm * dy_mm);
    if (!(r > 0.0))
        return NAN;
    double az = b->scene.beam_tilt_azimuth_deg * (M_PI / 180.0);
    double c = (dx_mm * cos(az) + dy_mm * sin(az)) / r;
    return sim_grid_phi(&h->grid, r, c) / (2.0 * M_PI * r);
}

void sim_bench_spot_px(const struct sim_bench *b, double *x_px, double *y_px)
{
    if (!b)
        return;
    if (x_px)
        *x_px = b->spot_x_px;
    if (y_px)
        *y_px = b->spot_y_px;
}

int sim_bench_ms_stats(struct sim_bench *b, int ch, struct sim_ms_stats *out)
{
    if (!b || !out || ch < 0 || (uint32_t)ch >= b->n_ch)
        return -EINVAL;
    if (!sim_scene_has(&b->scene, SIM_FX_MULTIPLE_SCATTERING))
        return -ENOSYS;
    struct sim_optics *o = &b->opt[ch];
    struct sim_ms_geometry geo;
    ms_geometry(b, o, &geo);
    sim_ms_run(&o->ms, &geo); /* once: a later frame reuses the same tally */
    memset(out, 0, sizeof *out);
    out->photons = o->ms.photons;
    out->n_bins = o->ms.n_bins;
    out->bin_mm = o->ms.bin_mm;
    out->bin_e_per_us = o->ms.bin_e;
    out->bin_err_e_per_us = o->ms.bin_err;
    double n = (double)o->ms.photons, p0 = o->med.beam_power_e_per_us;
    for (int k = 0; k < SIM_MS_ORDERS; k++) {
        double mean = o->ms.order_w[k] / n, var = o->ms.order_w2[k] / n - mean * mean;
        out->order_e_per_us[k] = p0 * mean;
        out->order_err_e_per_us[k] = n > 1.0 && var > 0.0 ? p0 * sqrt(var / (n - 1.0)) : 0.0;
    }
    return 0;
}
