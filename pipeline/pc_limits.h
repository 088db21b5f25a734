/* The user-facing ranges, written once: the CLI, board files, the Modbus map, the pipeline's
 * settings check and the simulator's scenes all bound a quantity with these. Macros only.
 * Whole-valued limits are integer literals, so a stringised limit reads as written. */
#ifndef PC_LIMITS_H
#define PC_LIMITS_H

#include "pc_config.h"

/* Beam depth in the medium, mm: depth > MIN_EXCL (0 is no medium; it divides); 10 m is
 * beyond any tank. Exact in float32 (Modbus registers). */
#define PC_DEPTH_MM_MIN_EXCL 0
#define PC_DEPTH_MM_MAX 10000

/* Screen length of one pixel, mm: pixel > MIN_EXCL (it scales every radius); 100 mm is
 * beyond any screen imaged. Exact in float32. */
#define PC_PIXEL_MM_MIN_EXCL 0
#define PC_PIXEL_MM_MAX 100

/* Exposure, us: 1 us is the unit of every interface; 60 s is beyond any bracket the bench
 * takes (and well inside uint32). */
#define PC_EXPOSURE_US_MIN 1
#define PC_EXPOSURE_US_MAX 60000000

/* Exposures in one bracket: the pipeline's static profiles hold PC_MAX_EXPOSURES. */
#define PC_EXPOSURES_MIN 1
#define PC_EXPOSURES_MAX PC_MAX_EXPOSURES

/* Dark/frame pairs averaged per exposure: 64 cut the noise 8 times; more is capture time. */
#define PC_FRAMES_AVERAGED_MIN 1
#define PC_FRAMES_AVERAGED_MAX 64

/* Annular bins: fewer than PC_MIN_BINS cannot be fitted; PC_MAX_BINS sizes the tables. */
#define PC_BINS_MIN PC_MIN_BINS
#define PC_BINS_MAX PC_MAX_BINS

/* Sensor analogue gain: 1 is unity (no sensor attenuates); 64 is above any sensor's analogue
 * stage (the IMX477's ends at 22). */
#define PC_ANALOGUE_GAIN_MIN 1
#define PC_ANALOGUE_GAIN_MAX 64

/* Conversion gain, DN per electron: > MIN_EXCL (the shot-noise variance is gain * DN); 1000
 * is far above any sensor (0.1 to 10). Bounds the product with the analogue gain too. */
#define PC_GAIN_DN_PER_E_MIN_EXCL 0
#define PC_GAIN_DN_PER_E_MAX 1000

/* Medium extinction, 1/mm: 0 is clear water; at 10 the beam is gone in a millimetre (the
 * pipeline also takes a negative value: unknown). */
#define PC_ST_PER_MM_MIN 0
#define PC_ST_PER_MM_MAX 10

/* Beam centre coordinates, px, in magnitude: a bound on arithmetic, far outside any sensor. */
#define PC_CENTER_PX_ABS_MAX 1e6

/* Sensor and frame sides, px: PC_MAX_FRAME_SIDE bounds the binning's integer arithmetic. */
#define PC_SENSOR_PX_MIN 1
#define PC_SENSOR_PX_MAX PC_MAX_FRAME_SIDE

/* The derivative window's bias limit, in units of its noise (docs/PHYSICS.md "Profile and
 * derivative"): 0 turns it off (the window widens on the noise target alone); beyond 10 it
 * hardly ever stops a window. Off by default for now. With the forward-end corrections the
 * multiple-scattering bench no longer suffers from it (test_knobs passes at 1), but at 1 it leaves
 * 5 and 1 bins low_snr on hg097_12bit and tthg_12bit (tests/test_recovery.c wants all valid) and
 * the two-term w's pulls a mean of -1.75 over 20 seeds (tests/test_honesty.c allows 1.5; -1.32
 * with it off). tests/test_mie.c and make bench run it at 1. */
#define PC_DERIV_BIAS_SIGMA_DEFAULT 1
#define PC_DERIV_BIAS_SIGMA_ON 1
#define PC_DERIV_BIAS_SIGMA_MAX 10

/* Bits per sample: 8 is the coarsest sensor output; 16 the uint16 frames. */
#define PC_BIT_DEPTH_MIN 8
#define PC_BIT_DEPTH_MAX 16

#endif
