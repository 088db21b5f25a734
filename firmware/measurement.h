/* A measurement through the HAL: per pair, dark (light off), frame (light on), light off; the
 * pairs into the pipeline's measurement instance. This file owns the frame buffers (two of the
 * largest sensor), the instance, its workspace and the result. Nothing here allocates. */
#ifndef MEASUREMENT_H
#define MEASUREMENT_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include "board.h"
#include "fw_config.h"
#include "fw_util.h"
#include "hal.h"
#include "pc.h"

struct fw_devices {
    struct hal_camera camera;
    struct hal_light light;
    struct hal_clock clock;
};

/* Progress and abort hooks for a caller that keeps serving while a measurement runs (the
 * Modbus server): progress gets 0..100, raised after each dark, each frame and each pair binned
 * (0 to FW_PROGRESS_CAPTURED), then FW_PROGRESS_CAPTURED at the stage PROCESSING and 100 once
 * the pipeline is done; abort is polled between captures. Both may be NULL. */
#define FW_PROGRESS_CAPTURED 90u
typedef void (*fw_progress_fn)(void *ctx, int percent);
/* Stages a measurement announces. PROCESSING: the last frame pair is captured and binned, the
 * inversion has not started (abort is no longer polled). */
enum fw_measure_stage { FW_STAGE_PROCESSING };
typedef void (*fw_stage_fn)(void *ctx, enum fw_measure_stage stage);

/* Which device fault ended a capture, for the error codes (proto/REGISTERS.md). */
enum fw_fault {
    FW_FAULT_NONE = 0,
    FW_FAULT_DEVICE,          /* any other failure of the camera, the light or the clock */
    FW_FAULT_CAMERA_TIMEOUT,  /* no frame within the timeout */
    FW_FAULT_SHORT_FRAME,     /* a frame smaller than configured */
    FW_FAULT_CORRUPT_FRAME,   /* samples above the bit depth's largest value */
    FW_FAULT_CAMERA_GONE,     /* the camera vanished (ENODEV) */
    FW_FAULT_LIGHT_SWITCH,    /* the light refused to switch */
    FW_FAULT_LIGHT_READBACK   /* the light reads back the other state */
};
const char *fw_fault_name(enum fw_fault f);

/* What to capture; fw_capture_plan_from_board fills it from a board. */
struct fw_capture_plan {
    uint32_t width_px, height_px;
    uint32_t bit_depth;        /* the sensor's; saturation is 2^bit_depth - 1 unless the camera says */
    uint32_t exposure_us;      /* the single exposure when n_exposures is 0 */
    uint32_t exposures_us[PC_MAX_EXPOSURES]; /* an exposure bracket, any order; n_exposures used */
    uint32_t n_exposures;      /* 0: just exposure_us */
    uint32_t frames_per_exposure; /* frames averaged per exposure (0 or 1: one) */
    double analogue_gain;
    uint32_t timeout_ms;       /* per capture */
    uint32_t light_settle_us;  /* wait after each light switch; 0: none */
    fw_progress_fn progress;
    void *progress_ctx;        /* progress's and stage's */
    fw_stage_fn stage;         /* may be NULL */
    /* non-zero: stop at the next capture, light off, -ECANCELED. Another thread sets it:
     * read relaxed (it carries no data; the caller orders the job around it). */
    const atomic_int *abort_flag;
    /* non-NULL: the device fault that ended the capture (FW_FAULT_NONE if none did) */
    enum fw_fault *fault;
    /* 1 (board cfa = auto): the settings' cfa is replaced by the one the camera reports with the
     * first frame (a Bayer sensor's raw order; mono when it reports none) */
    int cfa_auto;
    /* board light_colors: the whole bracket once per colour, the light set to it before
     * (hal_light_set_color); 0: one measurement in the light's own colour */
    uint32_t n_light_colors;
    uint8_t light_colors[FW_MAX_LIGHT_COLORS]; /* FW_LIGHT_* (= PC_CH_*) */
    /* the colour channels the light lights (pc_settings.lit_channels: 1 << PC_CH_*; 0 white or
     * unknown). One channel on a colour camera: the centre is searched in that channel's pixels
     * and the result is that channel's alone (fw_lit_channels of the light's colour) */
    uint32_t lit_channels;
};

/* The channels a light of colour rgb lights: 1 << PC_CH_* when one primary alone is non-zero
 * (red, #800000), else 0 (white, a mix: every channel). */
uint32_t fw_lit_channels(const uint8_t rgb[3]);

/* A captured pair: views into the static buffers plus what the camera reported. */
struct fw_capture {
    pc_frame frame, dark;
    struct hal_frame_info frame_info, dark_info;
};

void fw_capture_plan_from_board(const struct fw_board *b, struct fw_capture_plan *plan);

/* The static buffers: FW_FRAME_MAX_SAMPLES uint16 each. Measure-from-files reads into them. */
uint16_t *fw_frame_buffer(void);
uint16_t *fw_dark_buffer(void);
pc_workspace *fw_workspace(void);
pc_result *fw_result(void);

/* Configure the camera (MONO16, plan size), exposure and gain; light off -> dark, light on ->
 * frame, light off (on every path, errors included). 0 or -errno, err naming the device. */
FW_MUST_CHECK int fw_capture_pair(const struct fw_devices *dev, const struct fw_capture_plan *plan,
                                  struct fw_capture *out, char *err, size_t err_len);

/* A dark/frame pair at an exposure; index counts the frames averaged at that exposure. The
 * views point into buffers the source owns, valid until the next call. */
struct fw_pair_source {
    int (*get)(void *ctx, uint32_t exposure_us, uint32_t index, pc_frame *frame, pc_frame *dark,
               char *err, size_t err_len);
    void *ctx;
    /* may be NULL: the colour filter order (pc_cfa) of the last pair got, as its camera says */
    int (*cfa)(void *ctx);
};

/* The board's cfa setting: FW_CFA_AUTO, or 1 + a pc_cfa (1 mono, 2 RGGB, ...). */
#define FW_CFA_AUTO 0

/* The plan's bracket for the pipeline: its exposures (or the single one), its frames averaged,
 * glare subtraction and the multiple-scattering correction on. */
void fw_bracket_from_plan(const struct fw_capture_plan *plan, pc_bracket *b);

/* The measurement loop: every pair the bracket asks for, longest exposure first, from src into
 * the pipeline (pc_measurement.h), with the plan's progress and abort hooks between pairs; then
 * the result. With ref_out the pairs are clear water and make the reference (ref is ignored).
 * 0 or -errno with err set: -EINVAL bad settings or bracket (before any capture), -ENODATA no
 * beam, no valid bin or (reference) a saturated spot, -ECANCELED aborted, else the source's. */
FW_MUST_CHECK int fw_measure_pairs(const struct fw_pair_source *src,
                                   const struct fw_capture_plan *plan, const pc_bracket *b,
                                   const pc_settings *s, const pc_reference *ref,
                                   pc_reference *ref_out, pc_result *out, char *err, size_t err_len);

/* fw_measure_pairs with the devices as the source (fw_capture_pair per pair) and the plan's
 * bracket; the light is switched off afterwards whatever happened: if that fails, its -errno
 * (unless the measurement failed first: then its error, said too). ref may be NULL. */
FW_MUST_CHECK int fw_measure_devices(const struct fw_devices *dev,
                                     const struct fw_capture_plan *plan, const pc_settings *s,
                                     const pc_reference *ref, pc_result *out, char *err,
                                     size_t err_len);
/* With plan->n_light_colors: one measurement per colour, each colour's result its channel (a
 * colour camera: each colour's frames measured in the matching sensor channel alone); a
 * reference is refused (-EINVAL: one reference cannot serve several colours). */
/* The same with clear water in the tank: the reference into ref (valid = 1 on success);
 * refused (-EINVAL) with plan->n_light_colors. */
FW_MUST_CHECK int fw_reference_devices(const struct fw_devices *dev,
                                       const struct fw_capture_plan *plan, const pc_settings *s,
                                       pc_reference *ref, char *err, size_t err_len);
/* The channels of the last fw_measure_pairs: 1 (mono, its result in the caller's out) or 3 (a
 * colour measurement: r in the caller's out, g and b in this file's static results). c->r[ch]
 * points at each; c->cfa the order. After a light_colors sequence of fw_measure_devices: one
 * channel per colour (the first in out), c->light_sequence 1 and c->channel[] the colours. */
struct fw_channels;
void fw_channels_of(const pc_result *out, struct fw_channels *c);

/* After a failure: reads the light back; 0 if it is off, else -errno with err saying so. */
FW_MUST_CHECK int fw_light_confirm_off(const struct fw_devices *dev, char *err, size_t err_len);
/* A pipeline status as 0 / -errno: bad settings or frames -EINVAL, no beam or data -ENODATA. */
int fw_errno_from_pc(pc_status st);

#endif
