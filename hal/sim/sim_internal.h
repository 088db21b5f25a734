/* Internals of the simulated bench, shared by the files of hal/sim/ only. */
#ifndef SIM_INTERNAL_H
#define SIM_INTERNAL_H

#include <stddef.h>
#include <stdint.h>
#include "sim.h"

/* ---- random numbers (sim_rng.c): xoshiro256** seeded by splitmix64 ---- */
struct sim_rng {
    uint64_t s[4];
    int have_spare; /* the polar method makes normals in pairs */
    double spare;
};

void sim_rng_seed(struct sim_rng *r, uint64_t seed);
uint64_t sim_rng_next(struct sim_rng *r);
double sim_rng_uniform(struct sim_rng *r); /* [0, 1) */
double sim_rng_normal(struct sim_rng *r);  /* mean 0, sd 1 */
double sim_rng_poisson(struct sim_rng *r, double mean);
/* A seed for one purpose (tag) derived from a scene seed, so that streams never overlap. */
uint64_t sim_rng_derive(uint64_t seed, uint64_t tag);

/* ---- Gauss-Legendre rules (sim_model.c) ---- */
#define SIM_GL_MAX 8 /* largest Gauss-Legendre order used */

struct sim_gl {
    double x[SIM_GL_MAX + 1][SIM_GL_MAX]; /* x[n][i]: node i of order n on [0, 1] */
    double w[SIM_GL_MAX + 1][SIM_GL_MAX]; /* weights, summing to 1 */
};

void sim_gl_init(struct sim_gl *gl);

/* ---- radial profiles and their pixel integrals (sim_grid.c) ----
 * Phi(r, psi) = sum_k Phi_k(r) cos(k psi), e-/(mm us) per mm of radius, psi the angle from an
 * axis given at render time; each Phi_k a cubic Hermite in u = sqrt(r_mm) on a common grid,
 * with its radial integral F_k(r) = Int_0^r Phi_k as a quintic. One harmonic: a radial profile. */
#define SIM_HARMONICS_MAX 33

struct sim_grid {
    const struct sim_gl *gl;
    uint32_t n_u; /* nodes; n_u - 1 intervals */
    double du, inv_du, r_grid_mm;
    uint32_t n_k_cap, n_k; /* harmonics allocated, harmonics in use (>= 1) */
    double *phi_c;         /* [(interval * n_k_cap + k) * 4]: Phi_k(t), t in [0, 1) */
    double *flux_c;        /* [(interval * n_k_cap + k) * 6]: F_k(t) */
    int nonzero;           /* 0: nothing was added, render nothing */
};

/* A grid of spacing du (in sqrt(mm)) reaching at least r_max_mm. */
int sim_grid_alloc(struct sim_grid *g, const struct sim_gl *gl, double du, double r_max_mm, uint32_t n_k_cap);
/* A zero grid on the nodes of another, with room for n_k_cap harmonics. */
int sim_grid_alloc_like(struct sim_grid *g, const struct sim_grid *like, uint32_t n_k_cap);
void sim_grid_free(struct sim_grid *g);
/* Phi(r) and dPhi/dr of one source, per unit of whatever scale is applied. */
typedef double (*sim_radial_fn)(const void *ctx, double r_mm, double *dphi_dr);
/* Adds scale * f to harmonic k (values and slopes sampled at the nodes). */
void sim_grid_add_fn(struct sim_grid *g, uint32_t k, sim_radial_fn f, const void *ctx, double scale);
/* Adds scale * (node values y, slopes dy/dr; n_u each) to harmonic k. */
void sim_grid_add_nodes(struct sim_grid *g, uint32_t k, const double *y, const double *dy_dr, double scale);
/* dst += scale * src; the two grids have the same nodes. */
void sim_grid_add_grid(struct sim_grid *dst, const struct sim_grid *src, double scale);
double sim_grid_phi(const struct sim_grid *g, double r_mm, double cos_psi); /* 0 past the grid */
double sim_grid_phi_k(const struct sim_grid *g, uint32_t k, double r_mm);
double sim_grid_flux_k(const struct sim_grid *g, uint32_t k, double r_mm); /* inside the grid */
/* Adds Int over each pixel of Psi = Phi / (2 pi r), e-/us, to map (w*h, row-major); the centre
 * at (cx, cy) px, psi measured from the unit axis (ax, ay) in the pixel frame. */
void sim_grid_render(const struct sim_grid *g, double pixel_mm, uint32_t w, uint32_t hgt, double cx_px,
                     double cy_px, double ax, double ay, double *map);

/* ---- the single-scattering halo (sim_model.c; docs/PHYSICS.md "Exact geometry") ---- */
struct sim_medium_view {
    const pc_phase *phase;
    int none;
    double ss_per_mm, st_per_mm, beam_power_e_per_us;
};

struct sim_halo {
    const pc_phase *phase;
    double depth_mm, ss_per_mm, st_per_mm;
    double scale_e_per_mm_us; /* P0 ss exp(-st Z) / 2, P0 in e-/us */
    const struct sim_gl *gl;
    /* geometry: a tilted beam (tilt_rad > 0) or a glass bottom (glass_mm > 0), not both */
    double tilt_rad, path_mm; /* path_mm = Z / cos(tilt) */
    double glass_mm, n_ratio; /* medium index / glass index */
    /* theta quadrature: panel edges brk[0..n_brk-1] from 0 to pi/2 (then on to theta_end for a
     * tilted beam), q_n nodes each; brk[k_half] = pi/2 */
    uint32_t n_brk, k_half;
    int q_n;
    double *brk;
    double *q_f; /* weight * p(theta) * cos(theta) */
    double *q_t; /* tan(theta / 2) */
    double *q_w, *q_p, *q_s, *q_c; /* tilted beam: weight, p, sin, cos at the same nodes */
    struct sim_grid grid;          /* one harmonic, or the tilted beam's harmonics */
};

/* Sizes the arrays for a medium whose farthest pixel corner is r_max_mm from the beam. */
int sim_halo_alloc(struct sim_halo *h, const struct sim_medium_view *m, const struct sim_scene *s,
                   const struct sim_gl *gl, double r_max_mm);
void sim_halo_free(struct sim_halo *h);
int sim_halo_tabulate(struct sim_halo *h); /* 0 or -ENOMEM (the tilted beam's scratch) */
/* Phi(r) e-/(mm us) and dPhi/dr by direct quadrature in theta (no grid): the untilted beam
 * without glass, with glass, and the tilted beam at azimuth psi (q, f below). */
double sim_halo_phi_direct(const struct sim_halo *h, double r_mm, double *dphi_dr);
double sim_halo_phi_glass(const struct sim_halo *h, double r_mm, double *dphi_dr);
double sim_halo_phi_tilt(const struct sim_halo *h, double r_mm, double cos_psi, double *dphi_dr);
double sim_halo_phi(const struct sim_halo *h, double r_mm);  /* azimuthal mean from the grid */
double sim_halo_flux(const struct sim_halo *h, double r_mm); /* Int_0^r Phi, r inside the grid */
/* Adds the halo, e-/us per pixel, to map (w*h, row-major); the beam at (cx, cy) px. */
void sim_halo_render(const struct sim_halo *h, double pixel_mm, uint32_t w, uint32_t hgt,
                     double cx_px, double cy_px, double *map);
/* Area of the disc of radius a (centre at the origin) inside [x0,x1] x [y0,y1]; exact. */
double sim_disc_rect_area(double a, double x0, double x1, double y0, double y1);
/* Adds the direct spot, total d_e_per_us spread uniformly over the disc of radius a_px. */
void sim_spot_render(double d_e_per_us, double a_px, uint32_t w, uint32_t hgt, double cx_px,
                     double cy_px, double *map);

/* ---- phase-function sampling and Monte Carlo transport (sim_ms.c) ---- */
struct sim_phase_sampler {
    pc_phase_kind kind;
    double g, g2, w;
    uint32_t n;              /* table: inverse CDF on n fine nodes */
    double *theta, *cdf;
};

int sim_sampler_init(struct sim_phase_sampler *s, const pc_phase *ph);
void sim_sampler_free(struct sim_phase_sampler *s);
double sim_sampler_cos(const struct sim_phase_sampler *s, struct sim_rng *r); /* cos(theta) */

struct sim_ms_geometry {
    double depth_mm, ss_per_mm, st_per_mm;
    double tilt_rad, az_x, az_y; /* beam tilt toward the unit direction (az_x, az_y) */
    double glass_mm, n_ratio;    /* glass bottom: thickness, medium index / glass index */
    double power_e_per_us;       /* the beam's power: the tally's unit */
};

struct sim_ms {
    uint64_t photons, seed;
    uint32_t min_order, max_order;
    uint32_t n_bins;
    double bin_mm;
    double *sum_w, *sum_w2;         /* per bin: sum over photons of weight, of weight^2 */
    double order_w[SIM_MS_ORDERS], order_w2[SIM_MS_ORDERS];
    uint32_t ev_cap, *ev_bin;       /* one photon's tallies before they are summed in */
    double *ev_w;
    double *bin_e, *bin_err;        /* results at unit power: fraction of P0 per bin */
    struct sim_phase_sampler sampler;
    int done;
};

int sim_ms_alloc(struct sim_ms *m, const struct sim_scene *s, const pc_phase *ph, double r_max_mm);
void sim_ms_free(struct sim_ms *m);
void sim_ms_run(struct sim_ms *m, const struct sim_ms_geometry *geo);
/* The tally as a profile: Phi in e-/(us mm), linear between bin centres. */
double sim_ms_phi(const void *ms, double r_mm, double *dphi_dr);

/* ---- glare of the screen (sim_glare.c) ---- */
struct sim_glare {
    double core_px, tail_px, tail_power, tail_weight;
    double spot_px;  /* radius of the direct spot it spreads */
    double pixel_mm;
    const struct sim_gl *gl;
};

double sim_glare_psf(const struct sim_glare *g, double r_px);  /* per px^2, unit power */
double sim_glare_mass(const struct sim_glare *g, double r_px); /* inside radius r_px */
double sim_glare_disc(const struct sim_glare *g, double r_px); /* PSF averaged over the spot */
/* Phi(r) (1/mm) of the spread spot at unit power: 2 pi r Psi, Psi in 1/mm^2. */
double sim_glare_phi(const void *glare, double r_mm, double *dphi_dr);

/* ---- scene checks (sim_scene.c) ---- */
/* Every field in range and consistent; err gets "scene: what, expected what". */
int sim_scene_check(const struct sim_scene *s, char *err, size_t err_len);
/* The medium of channel ch (-1: the main one). */
void sim_scene_medium(const struct sim_scene *s, int ch, struct sim_medium_view *m);

/* ---- the bench (sim_bench.c) ---- */
struct sim_optics {            /* one per colour channel, one without bayer */
    struct sim_medium_view med;
    struct sim_halo halo;      /* single scattering alone (sim_bench_phi_e_per_mm_us) */
    struct sim_grid render;    /* halo + multiple scattering + glare: what the pixels integrate */
    struct sim_ms ms;
    double *map_e_per_us;      /* light-on electrons per us per pixel, listed optics only */
};

enum { SIM_DEFECT_NONE = 0, SIM_DEFECT_HOT = 1, SIM_DEFECT_DEAD = 2 };

struct sim_bench {
    struct sim_scene scene; /* own copy: the phases' tables point into it */
    struct sim_gl gl;
    uint32_t n_ch;
    struct sim_optics opt[SIM_CHANNELS];
    uint8_t cfa[4];          /* channel of (col & 1) + 2 (row & 1) */
    double spot_x_px, spot_y_px, axis_x, axis_y; /* after camera rotation */
    float *fpn_dn, *prnu;    /* per pixel, when listed */
    uint8_t *defect;
    int map_ready;
    int light_on;            /* the state switched to */
    /* the light as a projector (sim_light_set_pattern, hal_light_set_color): optics built (3
     * for a mono sensor with per-channel media: then mix_e_per_us holds the lit colour's mix of
     * their maps and sum_e_per_us the sum the black shows, made again when the colour changes),
     * the lit colour per primary 0..1, a mono sensor's share of the main medium's power; the
     * state seen before the last switch, and when it was */
    uint32_t n_opt;
    double *mix_e_per_us, *sum_e_per_us;
    double light_w[SIM_CHANNELS], mono_scale;
    int light_prev;
    uint64_t light_switch_ns;
    int configured;
    hal_pixfmt format;
    uint32_t exposure_us;
    double analogue_gain;
    uint32_t sequence;
    uint64_t clock_ns;
    int fail_next; /* 0 or the -errno the next capture returns */
    uint32_t faults_struck; /* bit per sim_fault that has struck */
    int camera_gone;        /* SIM_FAULT_CAMERA_VANISH struck and not configured since */
    struct sim_rng rng;
    uint64_t stage_runs[SIM_FX_COUNT];
};

#endif
