/* The simulated bench: a scene (medium, geometry, sensor, effects) rendered by a simulated
 * camera whose light is a simulated light source. Allocations happen in sim_bench_create only
 * (the Monte Carlo runs at the first light-on frame, in memory allocated there). */
#ifndef SIM_H
#define SIM_H

#include <stddef.h>
#include <stdint.h>
#include "hal.h"
#include "pc_phase.h"

/* Effects a scene may list; an effect not listed is never computed (tests/scenes/README.md
 * gives each stage's model, keys and order). */
typedef enum {
    SIM_FX_SINGLE_SCATTERING = 0, /* exact single-scattering halo (docs/PHYSICS.md "Exact geometry") */
    SIM_FX_DIRECT_SPOT,           /* the attenuated beam as a uniform disc on the screen */
    SIM_FX_BLACK_LEVEL,           /* constant offset black_level_dn */
    SIM_FX_SHOT_NOISE,            /* Poisson noise on the electrons */
    SIM_FX_READ_NOISE,            /* Gaussian read noise, read_noise_e */
    SIM_FX_QUANTISATION,          /* round to whole DN (required for MONO16 frames) */
    SIM_FX_CLIPPING,              /* clip to [0, 2^bit_depth - 1] */
    SIM_FX_MULTIPLE_SCATTERING,   /* Monte Carlo transport, orders >= ms_min_order */
    SIM_FX_GLARE,                 /* the direct spot through the diffuser's long-tailed PSF */
    SIM_FX_VIGNETTING,            /* cos^4 falloff of the camera lens, or a flat-field table */
    SIM_FX_FIXED_PATTERN,         /* per-pixel dark offsets, fpn_dn rms */
    SIM_FX_HOT_PIXELS,            /* hot_fraction of pixels with a large dark current */
    SIM_FX_DEAD_PIXELS,           /* dead_fraction of pixels with no response */
    SIM_FX_PRNU,                  /* per-pixel response non-uniformity, prnu_sigma rms */
    SIM_FX_DARK_CURRENT,          /* dark_current_e_per_s, linear in the exposure */
    SIM_FX_BAYER,                 /* colour mosaic; a medium per channel */
    SIM_FX_BEAM_TILT,             /* beam tilted by beam_tilt_deg toward beam_tilt_azimuth_deg */
    SIM_FX_GLASS_BOTTOM,          /* a glass tank bottom between medium and screen (Snell) */
    SIM_FX_CAMERA_ROTATION,       /* camera turned by camera_rotation_deg about its axis */
    SIM_FX_COUNT
} sim_effect;

/* The effects of a scene that does not name them: the first seven, as before issue 3. */
#define SIM_FX_DEFAULT_MASK ((1u << SIM_FX_MULTIPLE_SCATTERING) - 1u)

const char *sim_effect_name(sim_effect fx);

#define SIM_PATH_MAX 512
#define SIM_TABLE_MAX 4096
#define SIM_CHANNELS 3 /* R, G, B */
#define SIM_MS_ORDERS 32 /* orders tallied one by one; the last holds this order and beyond */

/* Device faults a scene can inject (tests/scenes/README.md "Faults"), each once, after a
 * given number of captures. */
typedef enum {
    SIM_FAULT_CAMERA_TIMEOUT = 0, /* the capture times out (-ETIMEDOUT) */
    SIM_FAULT_SHORT_FRAME,        /* the capture delivers half the rows */
    SIM_FAULT_CORRUPT_FRAME,      /* the capture delivers samples above the bit depth's largest */
    SIM_FAULT_CAMERA_VANISH,      /* the camera is gone (-ENODEV) until configured again */
    SIM_FAULT_LIGHT_SWITCH,       /* the next switch of the light fails (-EIO), state unchanged */
    SIM_FAULT_LIGHT_READBACK,     /* the next read of the light answers the other state */
    SIM_FAULT_COUNT
} sim_fault;

typedef enum { SIM_BAYER_RGGB = 0, SIM_BAYER_BGGR, SIM_BAYER_GRBG, SIM_BAYER_GBRG } sim_bayer;

/* One colour channel's medium and light (bayer scenes). */
struct sim_channel {
    pc_phase phase;
    int medium_none;
    double ss_per_mm, st_per_mm;
    double beam_power_e_per_us;
    double table_theta_rad[SIM_TABLE_MAX], table_p[SIM_TABLE_MAX];
    char table_path[SIM_PATH_MAX];
};

struct sim_scene {
    pc_phase phase;                 /* medium's phase function; a table points into the arrays below */
    double table_theta_rad[SIM_TABLE_MAX], table_p[SIM_TABLE_MAX];
    char table_path[SIM_PATH_MAX];
    int medium_none;                /* medium = none: clear water, ss = 0 (phase unused) */
    double ss_per_mm, st_per_mm;    /* scattering and extinction */
    double depth_mm, pixel_mm;
    uint32_t width_px, height_px;   /* sensor size */
    double beam_x_px, beam_y_px;    /* where the beam meets the screen, pixel-corner frame */
    double beam_radius_mm;
    double beam_power_e_per_us;     /* electrons per microsecond the unattenuated beam would give */
    uint32_t exposure_us;
    double analogue_gain;
    double gain_dn_per_e;           /* at analogue gain 1 */
    double black_level_dn;
    double read_noise_e;
    uint32_t bit_depth;
    uint64_t seed;
    uint32_t effects;               /* bit (1u << sim_effect) per effect listed */

    /* multiple_scattering */
    uint64_t ms_photons;
    uint32_t ms_min_order, ms_max_order;
    double ms_bin_mm;               /* width of the radial tally bins */
    /* glare: PSF = (1 - w) Gaussian(core) + w (n-1)/(pi a^2) (1 + r^2/a^2)^-n, a share
     * glare_fraction of the direct power */
    double glare_fraction, glare_core_px, glare_tail_px, glare_tail_power, glare_tail_weight;
    /* vignetting: cos^4 of the field angle, or a radial flat-field table */
    double camera_distance_mm;
    uint32_t flat_n;                /* 0: cos^4 */
    double flat_r_mm[SIM_TABLE_MAX], flat_gain[SIM_TABLE_MAX];
    char flat_path[SIM_PATH_MAX];
    /* the sensor's fixed patterns, all drawn from sensor_seed */
    uint64_t sensor_seed;
    double fpn_dn, prnu_sigma;
    double hot_fraction, hot_pixel_e_per_s, dead_fraction;
    double dark_current_e_per_s;
    /* colour */
    uint32_t bayer_order;           /* sim_bayer */
    struct sim_channel chan[SIM_CHANNELS];
    /* geometry */
    double beam_tilt_deg, beam_tilt_azimuth_deg;
    double glass_thickness_mm, glass_index, medium_index;
    double camera_rotation_deg;
    /* the light as a projector (sim_light_set_pattern): its black's share of the lit power, the
     * delay from a switch to the frame showing it; channel_media: a per-channel key was given */
    double projector_black, projector_latency_us;
    int channel_media;
    /* faults: bit (1u << sim_fault) per fault key given; fault f strikes once, at the first
     * capture (light switch, light read) after fault_after[f] captures */
    uint32_t faults;
    uint32_t fault_after[SIM_FAULT_COUNT];
};

/* Reads a scene file (tests/scenes/README.md). On error returns -EINVAL (or -errno for I/O),
 * writes "path:line: what was wrong, expected what" into err and leaves *out untouched.
 * A table medium points into out's own arrays: copy a scene with memcpy, then re-aim them
 * (sim_bench_create copies every table wherever it lives). */
int sim_scene_load(const char *path, struct sim_scene *out, char *err, size_t err_len);
/* The standard bench; each channel a copy of the main medium. */
void sim_scene_default(struct sim_scene *s);
int sim_scene_has(const struct sim_scene *s, sim_effect fx);

struct sim_bench;
int sim_bench_create(const struct sim_scene *scene, struct sim_bench **out, char *err, size_t err_len);
void sim_bench_destroy(struct sim_bench *b);
const struct sim_scene *sim_bench_scene(const struct sim_bench *b);

/* HAL devices backed by one bench: the camera sees the light's state. The camera must be
 * configured to the exact sensor size first (else capture answers -EINVAL); MONO16 and
 * RGB16_PLANAR need a scene with quantisation and clipping, RGB16_PLANAR also bayer (it
 * delivers the three channels as full planes, R then G then B, each width x height).
 * capture: -ENOSPC if buf is too small; -ETIMEDOUT if the exposure is longer than timeout_ms
 * (0: no limit). Each capture advances the clock by the exposure and the noise stream by one
 * frame. */
int sim_camera_init(struct hal_camera *cam, struct sim_bench *b);
int sim_light_init(struct hal_light *light, struct sim_bench *b);
/* The light as a projector showing p when on (hal/drm/light_pattern.h; default white, whole
 * frame) and the scene's projector_black b when off, each switch seen projector_latency_us later
 * (light_get answers the state switched to at once). Colour: primary c lit at b + (1 - b)
 * rgb[c] / 255 of white; a bayer sensor's channel c sees primary c through channel c's medium; a mono sensor sees the sum of the
 * primaries through their channels' media when the scene gives per-channel media (white is
 * then the three channels' sum), else the main medium at (r + g + b) / 765 of its power. The
 * spot is checked (X, Y, R) and is otherwise the scene's beam (beam_radius_mm, beam_x/y_px
 * describe the beam the disc makes). Before the first frame only; -EINVAL otherwise. The colour
 * alone changes later through hal_light_set_color (with the light off: -EBUSY while on). */
struct hal_light_pattern;
int sim_light_set_pattern(struct hal_light *light, const struct hal_light_pattern *p);
int sim_clock_init(struct hal_clock *clk, struct sim_bench *b); /* virtual time, advanced by exposures */

/* ---- test-only knobs (the emulator's extra API) ---- */
/* Frames (captures and sim_bench_expected_e calls) each stage was applied to; the optics
 * and the response stages (prnu, bayer, vignetting, geometry) count only with the light on. */
uint64_t sim_bench_stage_runs(const struct sim_bench *b, sim_effect fx);
void sim_bench_set_seed(struct sim_bench *b, uint64_t seed); /* restarts the noise stream */
/* The next capture returns neg_errno (a positive value is negated; 0 cancels) and does nothing. */
void sim_bench_fail_next_capture(struct sim_bench *b, int neg_errno);
/* Phi(r) as the renderer uses it (electrons per mm of radius per microsecond at
 * beam_power_e_per_us, before exposure), and the truth p(theta). With a tilted beam, Phi is
 * the azimuthal mean, and 0 past the grid (the farthest pixel corner plus two pixels); with
 * bayer, Phi is channel 0's (R) and p the main medium's; medium none answers p = 0. */
double sim_bench_phi_e_per_mm_us(const struct sim_bench *b, double r_mm);
double sim_bench_truth_p(const struct sim_bench *b, double theta_deg);
/* Single-scattering irradiance, e-/(mm^2 us), at the screen point (dx, dy) mm from where the
 * beam meets the screen (unrotated screen frame), for channel ch (0 without bayer). */
double sim_bench_halo_e_per_mm2_us(const struct sim_bench *b, int ch, double dx_mm, double dy_mm);
/* Where the direct spot appears on the sensor (after camera rotation), px. */
void sim_bench_spot_px(const struct sim_bench *b, double *x_px, double *y_px);
/* Renders the noise-free expected electrons per pixel, at the camera's current exposure, with
 * the light on or off, into out (n >= width*height doubles, else -ENOSPC): what the stages
 * before noise produce (optics, mosaic, prnu, dark current, hot and dead pixels). */
int sim_bench_expected_e(struct sim_bench *b, int light_on, double *out, size_t n);

/* The Monte Carlo tally of channel ch (run now if it has not run yet). Power in e-/us at
 * beam_power_e_per_us; per bin k: what lands in [k, k+1) * bin_mm, orders >= ms_min_order. */
struct sim_ms_stats {
    uint64_t photons;
    uint32_t n_bins;
    double bin_mm;
    const double *bin_e_per_us;     /* n_bins */
    const double *bin_err_e_per_us; /* standard error of each bin, from the photons' spread */
    double order_e_per_us[SIM_MS_ORDERS];   /* reaching the screen at each order, any radius */
    double order_err_e_per_us[SIM_MS_ORDERS];
};
int sim_bench_ms_stats(struct sim_bench *b, int ch, struct sim_ms_stats *out);

/* Progress of the Monte Carlo (a terminal's progress line): fn(ctx, photons done, of total)
 * every 65536 photons and at the end of each run. One per process; fn NULL: none. */
typedef void (*sim_photon_progress_fn)(void *ctx, uint64_t done, uint64_t total);
void sim_set_photon_progress(sim_photon_progress_fn fn, void *ctx);

#endif
