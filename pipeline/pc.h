/* phasecam pipeline: from a frame (and its dark) to a phase function in fixed-size bins.
 * No heap, no I/O, no globals: every buffer is the caller's, every size is in pc_config.h.
 * The physics follows docs/PHYSICS.md; section names are cited where it is implemented. */
#ifndef PC_H
#define PC_H

#include <stddef.h>
#include <stdint.h>
#include "pc_config.h"
#include "pc_phase.h"
#include "pc_result.h"

#if defined(__GNUC__)
#define PC_MUST_CHECK __attribute__((warn_unused_result))
#else
#define PC_MUST_CHECK
#endif

typedef enum {
    PC_OK = 0,
    PC_ERR_ARGUMENT = -1, /* a setting out of its range (see pc_settings_check) */
    PC_ERR_FRAME = -2,    /* frame empty, too large, or frame and dark differ */
    PC_ERR_NO_BEAM = -3,  /* no direct spot in the frame and no centre given */
    PC_ERR_NO_DATA = -4   /* not one valid bin: nothing to fit */
} pc_status;

const char *pc_status_str(pc_status s);

typedef enum { PC_PIXFMT_U16 = 0, PC_PIXFMT_F32 = 1 } pc_pixfmt;

/* A view of a frame someone else owns. Pixel (i, j) covers [i, i+1) x [j, j+1). */
typedef struct {
    const void *data;
    pc_pixfmt format;
    uint32_t width, height;
    uint32_t stride;       /* samples from one row to the next, >= width */
    double saturation_dn;  /* a sample at or above this is saturated and never used */
} pc_frame;

/* Colour filter array: the 2x2 cell's colours row by row from pixel (0, 0); mono: none. */
typedef enum { PC_CFA_MONO = 0, PC_CFA_RGGB, PC_CFA_BGGR, PC_CFA_GRBG, PC_CFA_GBRG } pc_cfa;
#define PC_CFA_LAST PC_CFA_GBRG
enum { PC_CH_R = 0, PC_CH_G = 1, PC_CH_B = 2 };

/* The channel (PC_CH_*) of the pixel at cell position (x & 1) + 2 (y & 1); 0 for mono. */
static inline uint32_t pc_cfa_cell_channel(int cfa, uint32_t cell)
{
    static const uint8_t tab[PC_CFA_LAST + 1][4] = {
        {0, 0, 0, 0}, {0, 1, 1, 2}, {2, 1, 1, 0}, {1, 0, 2, 1}, {1, 2, 0, 1}};
    return cfa >= 0 && cfa <= PC_CFA_LAST ? tab[cfa][cell & 3u] : 0;
}
static inline uint32_t pc_cfa_channel(int cfa, uint32_t x, uint32_t y)
{
    return pc_cfa_cell_channel(cfa, (x & 1u) + 2u * (y & 1u));
}
/* 1 for mono, 3 for a Bayer order. */
static inline uint32_t pc_cfa_channels(int cfa) { return cfa == PC_CFA_MONO ? 1u : PC_MAX_CHANNELS; }
/* "mono", "RGGB", ...; NULL out of range. */
const char *pc_cfa_name(int cfa);
/* The channel's name: "r", "g", "b". */
const char *pc_channel_name(uint32_t ch);

/* ---- settings ---- */
typedef struct {
    double depth_mm;            /* beam path in the medium, > 0 */
    double pixel_mm;            /* screen length one pixel spans, > 0 */
    uint32_t bins;              /* PC_MIN_BINS .. PC_MAX_BINS */
    double r_max_px;            /* outer radius of the last bin; 0: largest full circle */
    double st_per_mm;           /* extinction for the slant correction; < 0: unknown, not applied */
    int center_given;           /* 1: use center_x_px/center_y_px, skip the search */
    double center_x_px, center_y_px;
    double outlier_sigma;       /* hot/dead rejection at this many sigma; 0: off */
    double gain_dn_per_e;       /* sensor gain, for the shot-noise part of the outlier test */
    double read_noise_dn;       /* < 0: estimated from the dark frame's spread */
    double snr_min;             /* a bin with p / p_err below this is flagged PC_FLAG_LOW_SNR */
    uint32_t deriv_half_width;  /* smallest half-width, in bins, of the derivative's local fit */
    double deriv_rel_err;       /* the window widens until dPhi/dr's relative error is below */
    double deriv_max_rel_width; /* ... but its half-width stays below this fraction of r */
    double deriv_bias_sigma;    /* ... and only while its estimated smoothing bias stays below
                                   this many times its noise (a bias-variance rule; the bias goes
                                   into p_err); 0: the noise target alone, no PC_FLAG_UNRESOLVED */
    int exact_geometry;         /* 1: atan mapping and cos^3 (default); 0: the paper's Eq. 9 */
    int slant_iterations;       /* iterations removing c(r) when st is known (docs/PHYSICS.md "Exact geometry") */
    int refine_center;          /* 1: refine the spot centroid on the halo's symmetry */
    double spot_margin_px;      /* bins closer than spot radius + this are PC_FLAG_IN_SPOT */
    int robust_annuli;          /* 1: a first pass finds each annulus's median and spread, the
                                   binning pass rejects what lies outside (pc_bin.c); 0: the
                                   neighbour test alone. Off with outlier_sigma 0 */
    int fit_gls;                /* 1: the HG fit is generalised least squares on the bins'
                                   covariance; 0: weighted, bins as independent, g_err from the
                                   covariance (the sandwich) */
    int cfa;                    /* pc_cfa: PC_CFA_MONO (default) bins every pixel together; a
                                   Bayer order bins each colour channel on its own (pc_colour.c) */
    uint32_t lit_channels;      /* the channels the light lights, a mask of 1 << PC_CH_*: 0 (default)
                                   or several, every channel; one (a light of one primary on a
                                   Bayer sensor), the centre search reads that channel's pixels
                                   alone (the others see no light: scaled up, only their noise) */
} pc_settings;

void pc_settings_default(pc_settings *s);
/* PC_OK, or PC_ERR_ARGUMENT with a message naming the setting and its range. */
PC_MUST_CHECK pc_status pc_settings_check(const pc_settings *s, char *msg, size_t msg_len);

/* Per-bin accumulators of the annular binning (the hot path's only output). */
typedef struct {
    uint32_t bins;
    uint32_t frames;                  /* frames summed in (frame averaging) */
    double dr_px;                     /* bin width */
    double sum[PC_MAX_BINS];          /* sum of (frame - dark), DN */
    double sum_sq[PC_MAX_BINS];       /* sum of squares, DN^2 */
    double sum_r2[PC_MAX_BINS];       /* sum of r^2 (px^2), for the trend-free spread */
    double sum_r4[PC_MAX_BINS];
    double sum_v_r2[PC_MAX_BINS];
    uint32_t count[PC_MAX_BINS];      /* usable pixels */
    uint32_t saturated[PC_MAX_BINS];  /* rejected: saturated */
    uint32_t outliers[PC_MAX_BINS];   /* rejected: hot or dead */
    double pixel_share;               /* share of the frame's pixels binned here: 0 or 1 all (mono),
                                         a Bayer channel 1/4 (r, b) or 1/2 (g) */
    uint32_t reference_kernel;        /* 1: the plain scalar row kernels, the reference the fast
                                         16-bit ones are tested against (pc_bin.c); reset: 0 */
} pc_annuli;

/* The robust annular statistics' working memory (pc_bin_annuli_robust_add): per bin, a histogram
 * of each radial half's samples in noise units (PC_HIST_CELLS cells, the first below the range,
 * the last above it or saturated), and the window the binning pass keeps. Bins-sized. */
#define PC_HIST_CELLS 64
typedef struct {
    uint32_t cells[PC_MAX_BINS][2][PC_HIST_CELLS];
    double level[PC_MAX_BINS];      /* expected sample at the bin's inner edge, DN */
    double slope[PC_MAX_BINS];      /* its change per px^2 of r^2 across the bin */
    double half_width2[PC_MAX_BINS]; /* squared half-width of the window; INFINITY: no window */
    uint32_t windows;               /* bins that got a window in the last frame */
} pc_annulus_hist;

/* A binned profile normalised per microsecond of exposure: one exposure, a merged bracket, or
 * the clear-water reference. Linear in the light, so it can be merged and subtracted. */
typedef struct {
    uint32_t bins;
    double dr_px;
    double psi[PC_MAX_BINS];           /* mean dark-subtracted sample at the bin centre, DN/us */
    double psi_err[PC_MAX_BINS];
    uint32_t exposure_us[PC_MAX_BINS]; /* exposure that supplied the bin; 0: none */
    uint32_t count[PC_MAX_BINS];       /* usable samples behind it */
    uint32_t saturated[PC_MAX_BINS];   /* saturated samples left out (a few are tolerated) */
    uint16_t flags[PC_MAX_BINS];       /* PC_FLAG_FEW_PIXELS, PC_FLAG_SATURATED */
} pc_profile;

/* ---- threads: an executor the caller injects (the pipeline starts none) ----
 * run(ctx, task, arg, parts) calls task(arg, part, parts) once for each part in [0, parts), on
 * up to `threads` threads at once, and returns when every call has. The binning and the centre
 * search split their rows into `threads` bands; band 0 sums into the caller's accumulators, band i
 * into accumulators[i - 1] here, merged in band order. threads 1 (or run NULL): the one-thread
 * loops, the bit-for-bit reference. More threads: counts and the centre's integer sums identical,
 * the binning's double sums in another order (relative differences about 1e-15, tested at 1e-12). */
#ifndef PC_MAX_THREADS
#define PC_MAX_THREADS 4
#endif
typedef void (*pc_task)(void *arg, uint32_t part, uint32_t parts);
typedef void (*pc_parallel_run)(void *ctx, pc_task task, void *arg, uint32_t parts);
typedef struct {
    pc_annuli annuli[PC_MAX_CHANNELS];       /* one band's binning sums */
    pc_annulus_hist hist[PC_MAX_CHANNELS];   /* its robust histograms (cells alone used) */
    double col[PC_MAX_BINS];                           /* its centre search's column projection */
} pc_band_acc;
typedef struct {
    pc_parallel_run run;    /* NULL: one thread */
    void *ctx;
    uint32_t threads;       /* 1 .. PC_MAX_THREADS (more are used as PC_MAX_THREADS) */
    pc_band_acc band[PC_MAX_THREADS - 1];  /* bins-sized; only the bins in use are touched */
} pc_parallel;

/* The bands' count for par (1 when par is NULL or has no run). */
static inline uint32_t pc_parallel_parts(const pc_parallel *par)
{
    if (!par || !par->run || par->threads < 2) return 1;
    return par->threads < PC_MAX_THREADS ? par->threads : PC_MAX_THREADS;
}

/* Working memory: a few bin-length arrays and per-bin histograms, whatever the frame size. */
typedef struct {
    pc_profile profile;
    pc_profile merged;
    double scratch_a[PC_MAX_BINS];
    double scratch_b[PC_MAX_BINS];
    double scratch_c[PC_MAX_BINS];
    /* each bin's derivative window as a linear map of Phi (pc_profile.c), kept for the HG fit's
     * covariance: bins lo..hi, the power a, the weights' polynomial in r - r_k */
    uint16_t win_lo[PC_MAX_BINS], win_hi[PC_MAX_BINS];
    double win_a[PC_MAX_BINS], win_c[PC_MAX_BINS], win_poly[PC_MAX_BINS][3];
    double pull_g[PC_MAX_BINS], pull_scale[PC_MAX_BINS]; /* the fit's sensitivity to each Phi */
    double pull_tthg[4][PC_MAX_BINS]; /* the two-term fit's (scale, w, g1, g2) */
    double p_before_ms[PC_MAX_BINS];  /* p before the multiple-scattering correction */
    /* the HG fit's generalised least squares: the covariance's banded Cholesky factor */
    double gls_chol[PC_MAX_BINS * PC_GLS_BAND];
    uint16_t gls_index[PC_MAX_BINS];
    double gls_pt[PC_MAX_BINS], gls_ht[PC_MAX_BINS], gls_var[PC_MAX_BINS];
    pc_annulus_hist hist;             /* the robust binning's per-bin histograms (mono; colour: r) */
    pc_annulus_hist hist_gb[PC_MAX_CHANNELS - 1]; /* a Bayer frame's g and b histograms */
    uint32_t dark_hist[65536];        /* pc_dark_stats_u16's histogram of the dark's samples */
    pc_parallel *parallel;            /* NULL: one thread; else the binning and the centre search
                                         run on its executor (pc_measurement, pc_find_center) */
} pc_workspace;

/* ---- stages ---- */
/* Frame and dark agree in size; dark may be NULL (then no subtraction). */
PC_MUST_CHECK pc_status pc_frames_check(const pc_frame *frame, const pc_frame *dark);

/* Dark stage: the dark frame's mean and clipped spread (two passes over the dark): the reference. */
void pc_dark_stats(const pc_frame *dark, double *mean_dn, double *spread_dn);
/* The same statistics in one pass for a 16-bit dark (a histogram of its samples in
 * ws->dark_hist, the sums from that), any other format through pc_dark_stats, which stays the
 * reference. Equal to pc_dark_stats but for the order of summation (exact integer sums here). */
void pc_dark_stats_u16(const pc_frame *dark, pc_workspace *ws, double *mean_dn, double *spread_dn);

/* Beam centre from the direct spot, refined on the halo (docs/PHYSICS.md "Geometry"). */
PC_MUST_CHECK pc_status pc_find_center(const pc_frame *frame, const pc_frame *dark,
                                       const pc_settings *s, pc_workspace *ws, pc_center *out);
/* The same search through the generic per-sample accessor, every format: the reference the
 * fast path (16-bit samples read directly, bands below the spot's level skipped) is tested
 * against. Identical results but for the eroded image's mean, summed exactly in the fast path. */
PC_MUST_CHECK pc_status pc_find_center_reference(const pc_frame *frame, const pc_frame *dark,
                                                 const pc_settings *s, pc_workspace *ws,
                                                 pc_center *out);

/* The same on a Bayer frame (s->cfa not mono): each pixel of the 2x2 cell times its channel's
 * scale, so the channels show one level (channel_scale: PC_MAX_CHANNELS values). Mono: as above.
 * s->lit_channels one channel: each pixel reads its cell's pixel of that channel (the nearest
 * one, a green its own row's), the centre corrected for that half-pixel shift, channel_scale
 * unused. */
PC_MUST_CHECK pc_status pc_find_center_cfa(const pc_frame *frame, const pc_frame *dark,
                                           const pc_settings *s,
                                           const double channel_scale[PC_MAX_CHANNELS],
                                           pc_workspace *ws, pc_center *out);

/* Each channel's mean dark-subtracted unsaturated sample over the frame (mono: out[0] alone). */
void pc_channel_means(const pc_frame *frame, const pc_frame *dark, int cfa,
                      double mean_dn[PC_MAX_CHANNELS]);

/* A frame binned as mono that is a Bayer mosaic: over the annulus from r_in_px to r_out_px about
 * the centre, each pair of the 2x2 cell's four positions compared cell by cell, in every other
 * row of cells (a sign test, so
 * gradients cancel around the ring and defects count once); 1 when one pair's larger member
 * wins far more often than chance allows (|z| > 10) and in more than PC_MOSAIC_SHARE of cells. */
#define PC_MOSAIC_SHARE 0.65
int pc_looks_like_mosaic(const pc_frame *frame, const pc_frame *dark, double cx_px, double cy_px,
                         double r_in_px, double r_out_px);

/* Annular binning: one pass, no division and no sqrt per pixel. Bins of width r_max/bins. */
void pc_bin_annuli(const pc_frame *frame, const pc_frame *dark, double cx_px, double cy_px,
                   double r_max_px, uint32_t bins, double outlier_sigma, double gain_dn_per_e,
                   double read_noise_dn, pc_annuli *out);

/* As pc_bin_annuli, but adds into `out` (which pc_annuli_reset prepared): frame averaging. */
void pc_annuli_reset(pc_annuli *out, double r_max_px, uint32_t bins);
void pc_bin_annuli_add(const pc_frame *frame, const pc_frame *dark, double cx_px, double cy_px,
                       double outlier_sigma, double gain_dn_per_e, double read_noise_dn,
                       pc_annuli *out);

/* As pc_bin_annuli_add, with robust annular statistics (docs/PHYSICS.md "Dynamic range"): a first
 * pass (every other row) histograms each annulus (both radial halves) in noise units; from the halves' medians and
 * quartiles each bin gets a level, linear in r^2, and a window of outlier_sigma times its spread
 * (at least the noise) plus one histogram cell; the binning pass rejects, as outliers, samples
 * outside it and saturated samples whose window lies below saturation (stuck pixels), and keeps
 * the neighbour test. Bins with too few samples, or a quartile outside the histogram (a bin
 * mostly saturated or below the dark), keep the neighbour test alone. */
void pc_bin_annuli_robust_add(const pc_frame *frame, const pc_frame *dark, double cx_px,
                              double cy_px, double outlier_sigma, double gain_dn_per_e,
                              double read_noise_dn, pc_annulus_hist *hist, pc_annuli *out);

/* A Bayer frame (cfa a PC_CFA_* order): each channel's pixels into out[PC_CH_*] (all three reset
 * alike by pc_annuli_reset) in one pass; robust 1: with each channel's robust window (its
 * histogram in hist[ch]), as pc_bin_annuli_robust_add. Pixels are compared only with their own
 * colour, two pixels away (pc_bin.c). */
void pc_bin_annuli_cfa_add(const pc_frame *frame, const pc_frame *dark, int cfa, double cx_px,
                           double cy_px, double outlier_sigma, double gain_dn_per_e,
                           double read_noise_dn, int robust, pc_annulus_hist *const *hist,
                           pc_annuli *const *out);

/* The exact geometry of each bin (bins of width dr_px about the centre) inside a width x height
 * frame: the area of its annulus inside the frame and the mean r^2 over that area, px^2
 * (pc_flux.c; 0 for an annulus wholly outside). Once per geometry. */
void pc_annulus_geometry(double cx_px, double cy_px, uint32_t width, uint32_t height,
                         double dr_px, uint32_t bins, double *area_px2, double *mean_r2_px2);
/* Each bin's annular flux, the integral of the dark-subtracted light over its annulus inside
 * the frame, DN px^2 per frame, with its statistical error: the bin's line in r^2 read at the
 * area's mean r^2, less the pixels' own averaging (from the line's slope and the profile's
 * curvature across the bin and its neighbours), times the exact area (pc_annulus_geometry's).
 * 0 for a bin with fewer than 3 samples or no area. */
void pc_annular_flux(const pc_annuli *a, const double *area_px2, const double *mean_r2_px2,
                     double *flux_dn, double *flux_err_dn);
/* pc_bin_annuli_add, pc_bin_annuli_robust_add and pc_bin_annuli_cfa_add on par's threads (the
 * rows in bands, each into its own accumulators, merged in band order); par NULL or one thread:
 * exactly the functions above. robust 0 in the mono case: pc_bin_annuli_add (hist unused). */
void pc_bin_annuli_add_parallel(const pc_frame *frame, const pc_frame *dark, double cx_px,
                                double cy_px, double outlier_sigma, double gain_dn_per_e,
                                double read_noise_dn, int robust, pc_annulus_hist *hist,
                                pc_annuli *out, pc_parallel *par);
void pc_bin_annuli_cfa_add_parallel(const pc_frame *frame, const pc_frame *dark, int cfa,
                                    double cx_px, double cy_px, double outlier_sigma,
                                    double gain_dn_per_e, double read_noise_dn, int robust,
                                    pc_annulus_hist *const *hist, pc_annuli *const *out,
                                    pc_parallel *par);

/* Profile of the annuli, per microsecond of exposure_us (> 0). */
void pc_profile_from_annuli(const pc_annuli *a, double exposure_us, pc_profile *out);
/* Exposure bracket (docs/PHYSICS.md "Dynamic range"): each bin of `merged` takes the longest exposure
 * in which it is usable, preferring one with no saturated sample at all (a few clipped samples
 * bias a bin low). Start with merged = the first exposure's profile. */
void pc_profile_merge(pc_profile *merged, const pc_profile *p);
/* p -= scale * ref (reference subtraction, docs/PHYSICS.md "A reference frame of clear water"). */
void pc_profile_subtract(pc_profile *p, const pc_profile *ref, double scale, double scale_err);

/* From a profile to p: Phi, derivative, inversion, flags, fit (the end of pc_measurement_finish). */
PC_MUST_CHECK pc_status pc_invert(const pc_profile *p, const pc_settings *s, const pc_center *c,
                                  double r_full_circle_px, pc_workspace *ws, pc_result *out);

/* Correlation of the statistical errors of p in bins k and l (p_err's, not p_sys_ms's, which is
 * the same in every bin): 1 for k = l, 0 where their windows share no Phi, NAN where either bin
 * has no window. O(window width). */
double pc_correlation(const pc_result *o, uint32_t k, uint32_t l);
/* The last bin after k whose window shares data with k's (k itself if none). */
uint32_t pc_correlation_reach(const pc_result *o, uint32_t k);


/* Henyey-Greenstein fit of p over the valid bins (weights 1/p_err^2). */
void pc_fit_hg(const double *theta_deg, const double *p, const double *p_err,
               const uint8_t *valid, uint32_t n, pc_hg_fit *out);

/* Sum of dark-subtracted samples whose centres lie within radius_px of the centre. */
typedef struct {
    double total_dn, err_dn;
    uint32_t pixels, saturated;
} pc_spot_sum;
void pc_spot_total(const pc_frame *frame, const pc_frame *dark, double cx_px, double cy_px,
                   double radius_px, double read_noise_dn, double gain_dn_per_e, pc_spot_sum *out);
/* pc_spot_total per channel of a Bayer frame: out[PC_CH_*]. */
void pc_spot_total_cfa(const pc_frame *frame, const pc_frame *dark, int cfa, double cx_px,
                       double cy_px, double radius_px, double read_noise_dn, double gain_dn_per_e,
                       pc_spot_sum out[PC_MAX_CHANNELS]);


/* Transmission D / D_ref and st = -ln(T) / Z with their uncertainties; flags a transmission
 * outside [PC_T_MIN, PC_T_MAX] in out->global_flags and leaves st_measured 0 then. */
#define PC_T_MIN 0.10
#define PC_T_MAX 0.97
void pc_extinction(double d_dn_per_us, double d_err, double dref_dn_per_us, double dref_err,
                   double depth_mm, pc_result *out);

/* The single-scattering halo inside the spot's aperture, DN per us (it adds to D in a turbid
 * frame, not in clear water): the measured Phi at the innermost PC_SPOT_HALO_BINS valid bins
 * outside the aperture, carried inward with the fitted model's shape. Its error holds
 * PC_SPOT_HALO_MODEL_ERR of it for the model shape. 0 without a fit or a valid bin. */
#define PC_SPOT_HALO_BINS 5
#define PC_SPOT_HALO_MODEL_ERR 0.3
void pc_spot_halo(const pc_settings *s, const pc_result *o, double aperture_px, double *halo_dn_per_us,
                  double *halo_err_dn_per_us);

/* beta(theta), ss and ss over the measured cone from D (per us) and the fit's scale. */
void pc_absolute(const pc_settings *s, double d_dn_per_us, double d_err, pc_result *out);

/* Multiple scattering (docs/PHYSICS.md "Limits to report"): above PC_TAU_THICK (ss Z) a measurement is
 * flagged too thick; between PC_TAU_MS_CORRECT and it, second-order scattering is removed. */
#define PC_TAU_THICK 0.35
#define PC_TAU_MS_CORRECT 0.02
/* The small-angle correction's model error: this fraction of what it changes, in every bin at
 * once (a systematic, fully correlated between bins), in g and in ss. */
#define PC_MS_MODEL_ERR 0.2
/* a bin the correction moves by more than this share of p is not valid (ms_dominated) */
#define PC_MS_BIN_MAX 0.25

/* Second-order correction, small-angle: the doubly scattered irradiance is the 2D self-
 * convolution of the singly scattered one over 2 D (the two scattering heights are independent
 * and ordered). Psi_1 is the measured profile where valid, the fitted HG with the absolute scale
 * elsewhere (inside the spot, beyond the frame). Subtracts it from p (the profile, in place) and
 * inverts again into out. Needs out->absolute_ok. */
PC_MUST_CHECK pc_status pc_ms_correct(pc_profile *p, const pc_settings *s, const pc_center *c,
                                      double r_full_circle_px, double d_dn_per_us,
                                      pc_workspace *ws, pc_result *out);

/* Largest circle about (cx, cy) inside a w x h frame; negative when the point is outside. */
static inline double pc_full_circle_px(double cx, double cy, uint32_t w, uint32_t h)
{
    double r = cx;
    if ((double)w - cx < r) r = (double)w - cx;
    if (cy < r) r = cy;
    if ((double)h - cy < r) r = (double)h - cy;
    return r;
}

/* Two-term HG fit (Levenberg-Marquardt from several starts), same weights as pc_fit_hg. */
void pc_fit_tthg(const double *theta_deg, const double *p, const double *p_err,
                 const uint8_t *valid, uint32_t n, pc_tthg_fit *out);

#include "pc_measurement.h"

#endif
