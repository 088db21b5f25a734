/* One measurement through the HAL: dark (light off), frame (light on), light off, pipeline.
 * This file owns the firmware's big static buffers: two frames of the largest sensor, the
 * pipeline's workspace and its result. Nothing here allocates. */
#ifndef MEASUREMENT_H
#define MEASUREMENT_H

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
 * Modbus server): progress gets 0..100; abort is polled between captures. Both may be NULL. */
typedef void (*fw_progress_fn)(void *ctx, int percent);
/* Stages a measurement announces. PROCESSING: the last frame pair is captured and binned, the
 * inversion has not started (abort is no longer polled). */
enum fw_measure_stage { FW_STAGE_PROCESSING };
typedef void (*fw_stage_fn)(void *ctx, enum fw_measure_stage stage);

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
    const volatile int *abort_flag; /* non-zero: stop at the next capture, light off, -ECANCELED */
};

/* The stored clear-water reference (PHYSICS.md "A reference frame of clear water"): its merged
 * profile per microsecond, its direct-spot total and the centre it was binned about. */
struct fw_reference {
    int valid;
    pc_profile profile;
    double spot_total_dn_per_us, spot_total_err;
    int spot_measured;          /* 0: the spot saturated in every exposure */
    double aperture_px;         /* radius the spot was summed in; measurements reuse it */
    uint32_t spot_exposure_us;  /* the exposure the spot was measured in */
    double center_x_px, center_y_px;
    uint32_t bins;
    double r_max_px;
};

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

/* fw_capture_pair, then pc_measure with s. -EINVAL for settings out of range (checked before
 * any capture), -ENODATA when the pipeline finds no beam or no valid bin, else -errno from the
 * devices. */
FW_MUST_CHECK int fw_measure(const struct fw_devices *dev, const struct fw_capture_plan *plan,
                             const pc_settings *s, pc_workspace *ws, pc_result *out, char *err,
                             size_t err_len);

/* Captures the clear-water reference with the plan's bracket into ref (valid = 1 on success). */
FW_MUST_CHECK int fw_capture_reference(const struct fw_devices *dev,
                                       const struct fw_capture_plan *plan, const pc_settings *s,
                                       struct fw_reference *ref, char *err, size_t err_len);

/* The full protocol: the plan's bracket with frames averaged, merged per bin; with a valid
 * reference, st from the direct-spot ratio, glare subtracted, absolute scattering. ref may be
 * NULL. Same returns as fw_measure, plus -ECANCELED when aborted. */
FW_MUST_CHECK int fw_measure_protocol(const struct fw_devices *dev,
                                      const struct fw_capture_plan *plan, const pc_settings *s,
                                      const struct fw_reference *ref, pc_workspace *ws,
                                      pc_result *out, char *err, size_t err_len);

/* pc_measure's status as 0 / -errno (see fw_measure). */
int fw_errno_from_pc(pc_status st);

#endif
