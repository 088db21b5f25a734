/* The recorded bench: a camera that replays frames from a folder, and a light that records
 * what it is asked to do. Both implement the HAL's ops structs, so the firmware runs a recorded
 * session exactly as it runs the real one.
 *
 * A recording is a folder with an index.txt, one frame per line in capture order:
 *
 *     # FILE       LIGHT  EXPOSURE_US  [GAIN]
 *     dark.pgm     off    20000
 *     frame.png    on     file         2.0
 *     IMG_0042.CR2 on     file
 *
 * FILE is relative to the folder and inside it (no blanks, not absolute, no `..` component:
 * a recording moves as one folder): binary PGM (P5), 8- or 16-bit greyscale
 * PNG, or a camera raw file LibRaw reads (DNG, CR2, NEF, ARW, ...), told apart by their first
 * bytes. LIGHT is on or off. EXPOSURE_US is whole microseconds (the index is the recording's
 * sidecar, for files that do not say), or `file` to take it from the file's own metadata: a PGM
 * comment "exposure N us" (phasecam simulate writes one), a PNG tEXt chunk exposure_us, a raw
 * file's shutter time (EXIF ExposureTime). GAIN (1 to 64) defaults to the PNG's tEXt
 * analogue_gain, else 1. `#` starts a comment; blank lines are skipped; at most
 * HAL_REPLAY_MAX_FRAMES frames, all the same size.
 *
 * The n-th capture returns the n-th frame (after the last, the first again). It checks the
 * recording against what the firmware does: the exposure set must be the recorded one (within
 * 1 %) and, with a light attached, the light's state the recorded one; a mismatch is -EPROTO
 * with the reason in hal_replay_camera_last_error. Frames are read from disk at capture; PGM
 * and PNG need no heap after init, LibRaw allocates inside its unpacking. */
#ifndef REPLAY_H
#define REPLAY_H

#include <stddef.h>
#include <stdint.h>
#include "hal.h"

#define HAL_REPLAY_MAX_FRAMES 256
#define HAL_REPLAY_PATH_MAX 512

struct hal_replay_config {
    const char *dir;               /* the folder holding index.txt */
    const struct hal_light *light; /* read at each capture to check the recorded state; NULL: not checked */
};

/* Reads and checks the index and every frame's header. 0, or -errno with "DIR/index.txt:LINE:
 * what was wrong, expected ..." or "FILE: ..." in err. One instance per process: -EBUSY. */
int hal_replay_camera_init(struct hal_camera *cam, const struct hal_replay_config *cfg,
                           char *err, size_t err_len);
/* The recording: frame size, frames in the index, and the first frame's path (for messages). */
int hal_replay_camera_recording(const struct hal_camera *cam, uint32_t *width, uint32_t *height,
                                size_t *frames, const char **first_path);
/* Why the last call that failed failed ("" if none did). */
const char *hal_replay_camera_last_error(const struct hal_camera *cam);

/* ---- the recording light ---- */
#define HAL_RECORD_MAX_EVENTS 4096

struct hal_record_event {
    uint64_t t_ns;   /* the clock's time of the call; 0 without a clock */
    int on;
};

struct hal_record_config {
    const struct hal_clock *clock; /* timestamps; NULL, or not yet initialised: 0 */
    const char *log_path;          /* each call appended as "T_NS on|off"; NULL or "": none */
};

/* 0, or -errno naming the log file. One instance per process: -EBUSY. */
int hal_record_light_init(struct hal_light *light, const struct hal_record_config *cfg,
                          char *err, size_t err_len);
/* The calls recorded since init (kept after close until the next init): their count, and the
 * first min(count, HAL_RECORD_MAX_EVENTS) in *events. */
size_t hal_record_light_events(const struct hal_record_event **events);

/* ---- one still image from a file (phasecam measure's inputs) ----
 * The recording's readers, told apart by the file's first bytes: binary PGM (P5), 8- or 16-bit
 * greyscale PNG, a camera raw file LibRaw reads (DNG, ...). A JPEG is refused with the reason:
 * its samples are tone-mapped and lossy, not linear in the light. */
enum hal_image_format { HAL_IMAGE_PGM = 0, HAL_IMAGE_PNG, HAL_IMAGE_RAW };
struct hal_image_info {
    enum hal_image_format format;
    uint32_t width, height;
    double saturation_dn;   /* a sample at or above this is clipped */
    double black_level_dn;  /* what the file states (raw); a dark frame removes it anyway */
    int has_exposure;       /* the file states its exposure */
    uint32_t exposure_us;
    uint32_t cfa;           /* enum hal_cfa: a camera raw file's Bayer order; NONE: mono, PGM, PNG */
};
/* Which format path holds: 0, -EINVAL (a JPEG, a PNG or PGM of another kind, too short) with
 * the reason and what to give instead in err, or -errno when it cannot be read. */
int hal_image_sniff(const char *path, enum hal_image_format *format, char *err, size_t err_len);
/* Reads path into buf (cap_samples long, row stride = width); buf NULL: only its header.
 * The readers' memory is made on the first call (libpng's arena, LibRaw's handle) and kept. */
int hal_image_read(const char *path, uint16_t *buf, size_t cap_samples, struct hal_image_info *info,
                   char *err, size_t err_len);
const char *hal_image_format_name(enum hal_image_format format);

#endif
