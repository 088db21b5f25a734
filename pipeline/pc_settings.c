/* Settings: defaults and their ranges. */
#include <math.h>
#include <stdio.h>
#include "pc.h"
#include "pc_limits.h"

#define XSTR(x) #x
#define STR(x) XSTR(x)

const char *pc_status_str(pc_status s)
{
    switch (s) {
    case PC_OK: return "ok";
    case PC_ERR_ARGUMENT: return "setting out of range";
    case PC_ERR_FRAME: return "frame unusable";
    case PC_ERR_NO_BEAM: return "no beam found";
    case PC_ERR_NO_DATA: return "no valid bin";
    }
    return "unknown status";
}

void pc_settings_default(pc_settings *s)
{
    s->depth_mm = 50.0;
    s->pixel_mm = 0.05;
    s->bins = 256;
    s->r_max_px = 0.0;
    s->st_per_mm = -1.0;
    s->center_given = 0;
    s->center_x_px = 0.0;
    s->center_y_px = 0.0;
    s->outlier_sigma = 6.0;
    s->gain_dn_per_e = 1.0;
    s->read_noise_dn = -1.0;
    s->snr_min = 3.0;
    s->deriv_half_width = 2;
    s->deriv_rel_err = 0.01;
    s->deriv_max_rel_width = 0.25;
    s->deriv_bias_sigma = PC_DERIV_BIAS_SIGMA_DEFAULT;
    s->exact_geometry = 1;
    s->slant_iterations = 3;
    s->refine_center = 1;
    s->spot_margin_px = 3.0;
    s->robust_annuli = 1;
    s->fit_gls = 0;
    s->cfa = PC_CFA_MONO;
    s->lit_channels = 0;
}

/* switches, not tables of pointers: those are writable data to the loader (make check-nomalloc) */
const char *pc_cfa_name(int cfa)
{
    switch (cfa) {
    case PC_CFA_MONO: return "mono";
    case PC_CFA_RGGB: return "RGGB";
    case PC_CFA_BGGR: return "BGGR";
    case PC_CFA_GRBG: return "GRBG";
    case PC_CFA_GBRG: return "GBRG";
    }
    return NULL;
}

const char *pc_channel_name(uint32_t ch)
{
    return ch == PC_CH_R ? "r" : ch == PC_CH_G ? "g" : ch == PC_CH_B ? "b" : "?";
}

#define CHECK(cond, ...)                                                                           \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            if (msg && msg_len) snprintf(msg, msg_len, __VA_ARGS__);                               \
            return PC_ERR_ARGUMENT;                                                                \
        }                                                                                          \
    } while (0)

pc_status pc_settings_check(const pc_settings *s, char *msg, size_t msg_len)
{
    CHECK(isfinite(s->depth_mm) && s->depth_mm > PC_DEPTH_MM_MIN_EXCL &&
              s->depth_mm <= PC_DEPTH_MM_MAX,
          "depth_mm is %g, expected a depth in mm above " STR(PC_DEPTH_MM_MIN_EXCL)
          " and at most " STR(PC_DEPTH_MM_MAX), s->depth_mm);
    CHECK(isfinite(s->pixel_mm) && s->pixel_mm > PC_PIXEL_MM_MIN_EXCL &&
              s->pixel_mm <= PC_PIXEL_MM_MAX,
          "pixel_mm is %g, expected a pixel size in mm above " STR(PC_PIXEL_MM_MIN_EXCL)
          " and at most " STR(PC_PIXEL_MM_MAX), s->pixel_mm);
    CHECK(s->bins >= PC_BINS_MIN && s->bins <= PC_BINS_MAX, "bins is %u, expected %d to %d",
          s->bins, PC_BINS_MIN, PC_BINS_MAX);
    CHECK(isfinite(s->r_max_px) && s->r_max_px >= 0.0 && s->r_max_px <= PC_MAX_FRAME_SIDE,
          "r_max_px is %g, expected 0 (largest full circle) to %d", s->r_max_px, PC_MAX_FRAME_SIDE);
    CHECK(isfinite(s->st_per_mm) && s->st_per_mm <= PC_ST_PER_MM_MAX,
          "st_per_mm is %g, expected a negative value (unknown) or " STR(PC_ST_PER_MM_MIN) " to "
          STR(PC_ST_PER_MM_MAX) " per mm", s->st_per_mm);
    CHECK(!s->center_given || (isfinite(s->center_x_px) && isfinite(s->center_y_px) &&
                               fabs(s->center_x_px) <= PC_CENTER_PX_ABS_MAX &&
                               fabs(s->center_y_px) <= PC_CENTER_PX_ABS_MAX),
          "centre is (%g, %g), expected pixel coordinates from -" STR(PC_CENTER_PX_ABS_MAX) " to "
          STR(PC_CENTER_PX_ABS_MAX), s->center_x_px, s->center_y_px);
    CHECK(isfinite(s->outlier_sigma) && s->outlier_sigma >= 0.0 && s->outlier_sigma <= 1000.0,
          "outlier_sigma is %g, expected 0 (off) to 1000", s->outlier_sigma);
    CHECK(isfinite(s->gain_dn_per_e) && s->gain_dn_per_e > PC_GAIN_DN_PER_E_MIN_EXCL &&
              s->gain_dn_per_e <= PC_GAIN_DN_PER_E_MAX,
          "gain_dn_per_e is %g, expected DN per electron above " STR(PC_GAIN_DN_PER_E_MIN_EXCL)
          " and at most " STR(PC_GAIN_DN_PER_E_MAX), s->gain_dn_per_e);
    CHECK(isfinite(s->read_noise_dn) && s->read_noise_dn <= 1e5,
          "read_noise_dn is %g, expected negative (estimate) or 0 to 1e5", s->read_noise_dn);
    CHECK(isfinite(s->snr_min) && s->snr_min >= 0.0 && s->snr_min <= 1e6,
          "snr_min is %g, expected 0 to 1e6", s->snr_min);
    CHECK(s->deriv_half_width >= 1 && s->deriv_half_width <= PC_MAX_DERIV_HALF_WIDTH,
          "deriv_half_width is %u, expected 1 to %d", s->deriv_half_width, PC_MAX_DERIV_HALF_WIDTH);
    CHECK(isfinite(s->deriv_rel_err) && s->deriv_rel_err >= 0.0 && s->deriv_rel_err <= 1.0,
          "deriv_rel_err is %g, expected 0 (never widen) to 1", s->deriv_rel_err);
    CHECK(isfinite(s->deriv_max_rel_width) && s->deriv_max_rel_width >= 0.0 &&
              s->deriv_max_rel_width <= 1.0,
          "deriv_max_rel_width is %g, expected 0 to 1", s->deriv_max_rel_width);
    CHECK(isfinite(s->deriv_bias_sigma) && s->deriv_bias_sigma >= 0.0 &&
              s->deriv_bias_sigma <= PC_DERIV_BIAS_SIGMA_MAX,
          "deriv_bias_sigma is %g, expected 0 (noise target alone) to " STR(PC_DERIV_BIAS_SIGMA_MAX),
          s->deriv_bias_sigma);
    CHECK(s->slant_iterations >= 0 && s->slant_iterations <= 20,
          "slant_iterations is %d, expected 0 to 20", s->slant_iterations);
    CHECK(isfinite(s->spot_margin_px) && s->spot_margin_px >= 0.0 && s->spot_margin_px <= 1000.0,
          "spot_margin_px is %g, expected 0 to 1000", s->spot_margin_px);
    CHECK(s->robust_annuli == 0 || s->robust_annuli == 1, "robust_annuli is %d, expected 0 or 1",
          s->robust_annuli);
    CHECK(s->fit_gls == 0 || s->fit_gls == 1, "fit_gls is %d, expected 0 or 1", s->fit_gls);
    CHECK(s->cfa >= PC_CFA_MONO && s->cfa <= PC_CFA_LAST,
          "cfa is %d, expected 0 (mono) to %d (1 RGGB, 2 BGGR, 3 GRBG, 4 GBRG)", s->cfa, PC_CFA_LAST);
    CHECK(s->lit_channels < (1u << PC_MAX_CHANNELS),
          "lit_channels is %u, expected a mask of 1 (r), 2 (g), 4 (b), or 0 (every channel)",
          s->lit_channels);
    return PC_OK;
}
