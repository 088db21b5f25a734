/* Every compile-time size of the pipeline, in one place. */
#ifndef PC_CONFIG_H
#define PC_CONFIG_H

#include <assert.h> /* static_assert, also for the C++ of hal/libcamera */

/* Largest number of annular bins; the run-time count may be anything from PC_MIN_BINS to this. */
#ifndef PC_MAX_BINS
#define PC_MAX_BINS 1024
#endif
#define PC_MIN_BINS 8

/* Largest half-width, in bins, of the derivative's local fit window. */
#define PC_MAX_DERIV_HALF_WIDTH 256

/* Bins of the generalised HG fit's banded covariance: correlations reaching further than this
 * (windows wider than about half of it) fall back to the weighted fit with sandwich errors. */
#ifndef PC_GLS_BAND
#define PC_GLS_BAND 160
#endif

/* The generalised fit's weight matrix shrinks the bins' correlations by this share (the exact
 * matrix is numerically singular); its g_err comes from the exact one all the same. */
#ifndef PC_GLS_RIDGE
#define PC_GLS_RIDGE 0.05
#endif

/* Largest number of exposures in a bracket and of reference frames. */
#define PC_MAX_EXPOSURES 8
/* Largest number of frames averaged at one exposure. */
#define PC_MAX_FRAMES_PER_EXPOSURE 64

/* Colour channels of a Bayer frame (r, g, b); a mono frame has one. */
#define PC_MAX_CHANNELS 3

/* Largest frame side, in pixels: bounds the integer arithmetic of the binning. */
#define PC_MAX_FRAME_SIDE 16384

static_assert(PC_MAX_BINS >= PC_MIN_BINS, "PC_MAX_BINS below PC_MIN_BINS");
static_assert(PC_MAX_BINS <= 65535, "bin index must fit in 16 bits");
/* integer arithmetic: a floating-point static_assert is not an integer constant (clang) */
static_assert((unsigned long long)PC_MAX_FRAME_SIDE * PC_MAX_FRAME_SIDE < 4000000000ull,
              "pixel counts must fit in uint32");

#endif
