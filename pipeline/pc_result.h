/* What a measurement reports: per-bin and global flags, the centre, the fits, the result.
 * The one pipeline header (with pc_config.h) that proto/ may include: it encodes a result. */
#ifndef PC_RESULT_H
#define PC_RESULT_H

#include <stdint.h>
#include "pc_config.h"

/* ---- per-bin flags ---- */
enum {
    PC_FLAG_IN_SPOT = 1u << 0,      /* inside the direct spot (or its saturated halo) */
    PC_FLAG_BEYOND_FRAME = 1u << 1, /* past the largest full circle inside the frame */
    PC_FLAG_LOW_SNR = 1u << 2,      /* p / p_err below snr_min */
    PC_FLAG_FEW_PIXELS = 1u << 3,   /* too few usable pixels for a mean and a spread */
    PC_FLAG_NOT_POSITIVE = 1u << 4, /* p <= 0 (noise or a bad dark) */
    PC_FLAG_SATURATED = 1u << 5,    /* more than a few of its pixels saturated */
    PC_FLAG_EDGE_OF_FIT = 1u << 6,  /* derivative window reaches an unusable bin */
    PC_FLAG_UNRESOLVED = 1u << 7,   /* even the narrowest window's quadratic misses the data
                                       beyond the noise: structure finer than it, p not measured */
    PC_FLAG_MS_DOMINATED = 1u << 9  /* the multiple-scattering correction moved p by more than
                                       PC_MS_BIN_MAX of it: its model error is not bounded there */
};

/* ---- global flags ---- */
/* The share of rejected pixels above which PC_GFLAG_DENSE_DEFECTS is set: tests/test_defects.c
 * checks the profile up to 5 % of the frame defective (up to 5 % of the pixels rejected). */
#define PC_DENSE_DEFECTS_SHARE 0.06
enum {
    PC_GFLAG_NO_BEAM = 1u << 0,        /* no direct spot found */
    PC_GFLAG_CENTER_OUTSIDE = 1u << 1, /* centre given or found outside the frame */
    PC_GFLAG_ALL_SATURATED = 1u << 2,  /* most of the frame saturated */
    PC_GFLAG_NO_HALO = 1u << 3,        /* no bin with usable signal */
    PC_GFLAG_FIT_FAILED = 1u << 4,     /* HG fit had too few bins or did not converge */
    PC_GFLAG_TOO_FEW_RADII = 1u << 5,  /* fewer pixels of radius than bins requested */
    PC_GFLAG_TOO_CLEAR = 1u << 6,      /* transmission against the reference near 1: st not usable */
    PC_GFLAG_TOO_TURBID = 1u << 7,     /* transmission too low: st and single scattering not usable */
    PC_GFLAG_MS_THICK = 1u << 8,       /* ss Z too large for single scattering: p is broadened */
    PC_GFLAG_MS_CORRECTED = 1u << 9,   /* second-order scattering removed (moderate thickness) */
    PC_GFLAG_SPOT_SATURATED = 1u << 10, /* no exposure left the direct spot unsaturated: no absolute */
    PC_GFLAG_FIT_AT_BOUND = 1u << 11,   /* HG g at its search bound: a limit, not a measurement */
    PC_GFLAG_FIT_POOR = 1u << 12,       /* neither HG nor two-term HG fits within the noise */
    PC_GFLAG_DARK_ABOVE_FRAME = 1u << 13, /* the dark brighter than the frame in the halo */
    PC_GFLAG_SLANT_UNCORRECTED = 1u << 14, /* st unknown: the slant attenuation left in p */
    PC_GFLAG_DENSE_DEFECTS = 1u << 15,  /* more than PC_DENSE_DEFECTS_SHARE of the binned pixels
                                           rejected as hot, dead or stuck: beyond what the robust
                                           annular statistics were shown to hold for */
    PC_GFLAG_LOOKS_LIKE_MOSAIC = 1u << 16 /* measured as mono, but the 2x2 cells' four pixels
                                             differ far beyond the noise: a Bayer frame (cfa) */
};

typedef struct {
    double x_px, y_px;      /* beam centre, pixel-corner frame of docs/PHYSICS.md "Geometry" */
    double err_px;          /* its estimated 1-sigma uncertainty */
    double spot_radius_px;  /* radius of the direct spot, saturated part included */
    double spot_peak_dn;    /* brightest eroded sample of the spot */
    double spot_total_dn;   /* the spot's dark-subtracted total (valid if not saturated) */
    uint32_t spot_saturated_px;
    int found;              /* 0: no spot (flag PC_GFLAG_NO_BEAM) */
} pc_center;

typedef struct {
    double g, g_err;        /* HG asymmetry and its 1-sigma uncertainty */
    double scale;           /* data = scale * HG(g) in the pipeline's raw units */
    double scale_err;       /* its 1-sigma uncertainty at fixed g */
    double chi2_red;        /* reduced chi-square of the fit; >> 1: HG does not describe p */
    uint32_t n_bins;        /* bins used */
    int ok;
    int at_bound;           /* g at the search bound (-0.95 or 0.9995): g is a limit there */
    double g_sys_ms;        /* the multiple-scattering correction's systematic in g (in g_err) */
    int generalised;        /* 1: generalised least squares on the bins' covariance; 0: weighted,
                               bins as independent, g_err from the covariance (the sandwich) */
} pc_hg_fit;

/* Two-term HG: p = scale * (w HG(g1) + (1 - w) HG(g2)), each with its 1-sigma uncertainty. */
typedef struct {
    double g1, g1_err, g2, g2_err, w, w_err;
    double scale;
    double chi2_red;
    uint32_t n_bins;
    int ok;
    int improves_on_hg;     /* chi^2 lower than HG's by more than 11.8 (2 more parameters, 3 sigma);
                               if 0 the data do not need a second term and its parameters are
                               not determined */
    int determined;         /* no parameter at its bound, w_err <= 1 and g1_err, g2_err < 1:
                               the two terms are measured; else not, whatever chi^2 says */
} pc_tthg_fit;

/* Everything a measurement reports. Arrays hold `bins` entries. */
typedef struct {
    uint32_t bins;
    double dr_px, r_max_px;
    double r_px[PC_MAX_BINS];        /* bin centre radius */
    double theta_deg[PC_MAX_BINS];   /* scattering angle of the bin centre */
    double resolution_deg[PC_MAX_BINS]; /* angular full width of the data behind the bin (its
                                            derivative window); 0 where no window was found */
    double psi_dn[PC_MAX_BINS];      /* mean dark-subtracted sample, DN per pixel */
    double psi_err_dn[PC_MAX_BINS];
    double dphi[PC_MAX_BINS];        /* -dPhi/dr, DN per px^2 */
    double dphi_err[PC_MAX_BINS];
    double p[PC_MAX_BINS];           /* phase function, integral over the sphere 4*pi (via the fit) */
    double p_err[PC_MAX_BINS];
    uint16_t flags[PC_MAX_BINS];
    uint8_t valid[PC_MAX_BINS];
    uint32_t pixels_used, pixels_saturated, pixels_outlier; /* over every exposure and frame */
    uint32_t outliers[PC_MAX_BINS];  /* per bin, pixels rejected as hot, dead or stuck (neighbour
                                        test and annulus window) in the exposure that supplied it */
    uint32_t n_valid;
    double independent_bins;         /* valid bins over their windows' widths: neighbours share
                                        data, so about this many are independent */
    /* Each bin's p as a linear map of the independent annular fluxes Phi_j (pc_profile.c): the
     * window lo..hi (lo > hi: none), the power a and the polynomial of its weights, and Phi's own
     * error; pc_correlation reads the bins' correlation back from them. */
    uint16_t window_lo[PC_MAX_BINS], window_hi[PC_MAX_BINS];
    double window_a[PC_MAX_BINS], window_c[PC_MAX_BINS], window_poly[PC_MAX_BINS][3];
    double phi_err[PC_MAX_BINS];
    double r_full_circle_px;         /* largest circle about the centre inside the frame */
    double read_noise_dn;            /* used by the outlier test */
    pc_center center;
    pc_hg_fit fit;
    pc_tthg_fit fit2;                /* two-term HG on the same bins */
    uint32_t global_flags;
    /* Absolute scattering (docs/PHYSICS.md "Absolute scattering"), when the direct spot was measured */
    int absolute_ok;
    double spot_dn_per_us, spot_err_dn_per_us;  /* direct-spot total D per microsecond */
    double beta_per_mm_sr[PC_MAX_BINS];          /* volume scattering function ss p / (4 pi) */
    double beta_err_per_mm_sr[PC_MAX_BINS];
    double ss_per_mm, ss_err_per_mm;             /* ss implied by p's normalisation */
    double ss_sys_ms_per_mm;                     /* the correction's systematic in ss (in ss_err) */
    double p_sys_ms[PC_MAX_BINS];                /* the correction's systematic in p, the same
                                                    sign in every bin (not in p_err); 0 without */
    double ss_cone_per_mm, ss_cone_err_per_mm;   /* Int beta dOmega over the valid bins only */
    double cone_min_deg, cone_max_deg;
    /* Extinction from the reference (docs/PHYSICS.md "A reference frame of clear water") */
    int st_measured;
    double transmission, transmission_err;
    double st_per_mm, st_err_per_mm;             /* beyond water's own */
    double tau_s;                                /* ss Z used for the multiple-scattering decision */
} pc_result;

#endif
