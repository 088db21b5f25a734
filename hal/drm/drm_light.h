/* A projector on a display output as the light, through Linux DRM/KMS (libdrm, legacy modeset
 * and page flips: Debian 12's libdrm 2.4.114).
 * - init opens the card (the board's drm_card, else the first /dev/dri/card* with KMS), picks
 *   the connector (drm_connector, e.g. HDMI-A-1, else the first connected one), sets its
 *   preferred mode once, makes two dumb buffers filled once (black, and the lit pattern:
 *   light_pattern.h) and shows black.
 * - set flips to the lit or the black buffer and returns once the flip has completed (the
 *   page-flip event, waited for at most HAL_DRM_FLIP_TIMEOUT_MS: then -ETIMEDOUT); the frame
 *   is then being scanned out, and the projector's own latency is the board's light_settle_us.
 *   No allocation, one ioctl and one poll per switch.
 * - set_color (hal_light_set_color) fills the lit buffer again with another colour, the spot
 *   kept, while black is shown (-EBUSY while lit); the next "on" shows it.
 * - close shows black (a blocking modeset), then frees the buffers and closes the card (the
 *   kernel then turns the output off or gives it back to the console). The same black is shown
 *   at exit() (atexit) and on SIGINT, SIGTERM, SIGHUP, SIGQUIT or SIGABRT while those still
 *   have their default action (the process then ends as it would have).
 * One instance per process (the state is static): a second init answers -EBUSY. */
#ifndef DRM_LIGHT_H
#define DRM_LIGHT_H

#include <stddef.h>
#include <stdint.h>
#include "drm/light_pattern.h"
#include "hal.h"

#define HAL_DRM_FLIP_TIMEOUT_MS 1000u /* a frame at 24 Hz is 42 ms */

struct hal_drm_config {
    const char *card;        /* /dev/dri/card1; NULL or "": the first card with KMS */
    const char *connector;   /* HDMI-A-1; NULL or "": the first connected */
    struct hal_light_pattern pattern;
    uint32_t flip_timeout_ms; /* 0: HAL_DRM_FLIP_TIMEOUT_MS */
};

/* 0, or -errno with a message naming the card and connector in err: -ENOENT no such card or
 * connector (the ones there are listed), -ENOTCONN the connector is unplugged, -EINVAL a spot
 * that does not fit the mode, -EACCES another program is the display's master, -EBUSY a
 * second instance. On error nothing is held. */
int hal_drm_light_init(struct hal_light *light, const struct hal_drm_config *cfg, char *err,
                       size_t err_len);
/* The mode set at open ("1920x1080@60") and the connector, for messages: "" when not open. */
const char *hal_drm_light_describe(void);

#endif
