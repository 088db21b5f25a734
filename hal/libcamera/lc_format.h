/* The libcamera backend's decisions on formats, controls and limits, as plain functions of names
 * and numbers (no libcamera, no allocation): which raw format to ask for among those a camera
 * offers, how to read the one validate() gives back, which controls to set, and whether the
 * board's exposures and gain lie within what the configured sensor mode reports. Formats and
 * controls are named as libcamera prints them (PixelFormat::toString(), ControlId::name()):
 * "SRGGB12_CSI2P", "SBGGR16", "R10", "BGGR_PISP_COMP1"; "ExposureTime", "AeEnable". */
#ifndef LC_FORMAT_H
#define LC_FORMAT_H

#include <stddef.h>
#include <stdint.h>
#include "lc_unpack.h"

#ifdef __cplusplus
extern "C" {
#endif

struct lc_format_info {
    char order[8];       /* "RGGB", "GRBG", "GBRG", "BGGR", or "MONO" */
    uint32_t depth;      /* bits per sample the format carries (16 for a 16-bit container) */
    lc_packing packing;  /* for an uncompressed format */
    int compressed;      /* a Raspberry Pi PiSP compressed format (*_PISP_COMP1, *_PISP_COMP2) */
};

/* 0 for an uncompressed raw or mono format this backend unpacks; -EPROTO for a compressed one
 * (info->compressed set, order and depth filled); -ENOTSUP for anything else (YUV, RGB, IPU3's
 * or MIPI's other packings, a fourcc without a name). */
int lc_format_parse(const char *name, struct lc_format_info *info);

/* The format to ask for, into out: among the offered names those that carry bit_depth (or a
 * 16-bit container), the best by lc_layout_rank; a CSI-2 packed one is replaced by its unpacked
 * twin of the same order and depth (SRGGB12_CSI2P -> SRGGB12), as rpicam-apps asks for
 * uncompressed raw: on a Raspberry Pi 5 the packed request comes back compressed, the unpacked
 * one as 16-bit. *bayer is 1 when the choice is a Bayer format (a sensor mode to pin).
 * 0, or -ENOTSUP when no offered format serves (why says what is offered and what was needed). */
int lc_format_request(const char *const *offered, size_t n, uint32_t bit_depth, char *out,
                      size_t out_len, int *bayer, char *why, size_t why_len);

/* The layout to unpack the format validate() returned with, for a sensor read at bit_depth:
 * the returned format's own depth and packing (a 16-bit container holds bit_depth bits at the
 * top). 0, or -EPROTO (compressed: why says what to change) or -ENOTSUP (not unpackable, or
 * another depth than bit_depth). camera is the camera's id, asked the name asked for. */
int lc_format_layout(const char *camera, const char *asked, const char *returned,
                     uint32_t bit_depth, struct lc_layout *layout, char *why, size_t why_len);

/* Which controls the start list sets, from the names the configured camera lists. */
struct lc_control_plan {
    int ae_enable;       /* AeEnable = false */
    int exposure_mode;   /* ExposureTimeMode = Manual (libcamera 0.5 and later) */
    int gain_mode;       /* AnalogueGainMode = Manual (0.5 and later) */
    int awb_enable;      /* AwbEnable = false: auto white balance adds start-up frames */
    int gain;            /* AnalogueGain */
    int frame_duration;  /* FrameDurationLimits */
};
/* 0, or -ENOTSUP when ExposureTime is not listed (the bracket needs it). */
int lc_plan_controls(const char *camera, const char *const *names, size_t n,
                     struct lc_control_plan *plan, char *why, size_t why_len);

/* Every exposure of the board (key: "exposures_us" for a bracket, else "exposure_us") within
 * [min_us, max_us], the ExposureTime limits the camera reports after configure() for its
 * width x height mode (a limit <= 0: not reported, not checked). 0 or -ERANGE naming key. */
int lc_check_exposures(const char *camera, const uint32_t *exposures_us, size_t n,
                       const char *key, int64_t min_us, int64_t max_us, uint32_t width,
                       uint32_t height, char *why, size_t why_len);
/* The board's analogue_gain within the AnalogueGain limits (<= 0: not reported). */
int lc_check_gain(const char *camera, double gain, double min, double max, char *why,
                  size_t why_len);

#ifdef __cplusplus
}
#endif

#endif
