/* A real camera through libcamera (Debian 12's 0.0.3, Debian 13's 0.4, the Raspberry Pi fork's
 * 0.3 and later). The C++ lives in lc_camera.cpp behind this C API; the rest of the project sees
 * a struct hal_camera.
 *
 * init starts a CameraManager, picks the camera (by id, or the first), and configures a raw
 * stream at width x height: it asks for uncompressed raw (the unpacked twin of the best raw
 * format offered, with the sensor mode pinned where libcamera has SensorConfiguration), accepts
 * what validate() adjusts (Bayer order, packing, stride) and reads the frame as returned; then,
 * with the mode configured, checks manual exposure and the board's exposures and gain against
 * the mode's limits; buffers are allocated and mapped there, once. Each capture starts the camera with the exposure and gain set, waits for a frame
 * whose metadata reports them, copies it (unpacked to 16 bit) into the caller's buffer and stops
 * the camera, so no frame began before the call (the light is settled by then).
 * libcamera allows one CameraManager per process: a second init answers -EBUSY until close. */
#ifndef LC_CAMERA_H
#define LC_CAMERA_H

#include <stddef.h>
#include <stdint.h>
#include "hal.h"

#ifdef __cplusplus
extern "C" {
#endif

struct hal_libcamera_config {
    const char *camera_id;     /* libcamera's id of the camera; NULL or "" for the first */
    uint32_t width, height;    /* stream size (the board's sensor size) */
    uint32_t bit_depth;        /* the sensor's bits per sample, 8 to 16 */
    const uint32_t *exposures_us; /* every exposure the board will ask (NULL: none checked) */
    size_t n_exposures;
    const char *exposures_key; /* the board key they come from, for messages: "exposures_us" */
    double analogue_gain;      /* the board's; 0: 1 */
};

/* 0, or -errno with a message naming the camera in err: -ENODEV "no camera found; libcamera sees
 * 0 cameras" (or the id asked for, with the ids it sees), -EBUSY when a CameraManager exists,
 * -ENOTSUP for a camera without manual exposure or without a raw format this backend unpacks,
 * -EPROTO for a compressed raw format (what to change is said), -EINVAL for a size the camera
 * cannot deliver, -ERANGE for an exposure or gain of the board beyond the mode's limits (the
 * board key named). Nothing stays open after an error. */
int hal_libcamera_camera_init(struct hal_camera *cam, const struct hal_libcamera_config *cfg,
                              char *err, size_t err_len);

/* Why the last failing call (capture, set_exposure_us, set_gain) failed, "" if none did: "no
 * frame at exposure 20000 us within 5000 ms (...)". Kept after close, until the next init. */
const char *hal_libcamera_last_error(const struct hal_camera *cam);

/* ---- test-only ---- */
/* Holds (1) or frees (0) the process's CameraManager slot, as if a camera were open. */
void hal_libcamera_test_hold_manager(int hold);
/* Lets libcamera's software-only virtual camera (NV12 only, no exposure control) stand in for
 * a sensor in a lifecycle test: request_format asks that format instead of the backend's choice,
 * luma_as_mono8 reads NV12's luma plane as 8-bit mono, skip_exposure_control acts as if
 * ExposureTime were listed. NULL: all off (the product's behaviour). */
struct hal_libcamera_test_options {
    const char *request_format;
    int luma_as_mono8;
    int skip_exposure_control;
};
void hal_libcamera_test_set_options(const struct hal_libcamera_test_options *o);

#ifdef __cplusplus
}
#endif

#endif
