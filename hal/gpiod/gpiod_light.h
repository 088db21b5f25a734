/* The beam's switch, the camera trigger and the status LED on GPIO lines, through libgpiod 1.6
 * (Debian 12) or 2.x (Debian 13), whichever the build found (gpiod_lines.h).
 * - beam: output, active high or low per board; requested switched off, forced off on close.
 * - trigger (optional): output held inactive, so a camera's external trigger input never floats.
 * - status LED (optional): output, on while the lines are held, off on close.
 * Every line is requested in init and released in close and on every error path of init; the
 * chip is opened once. A released output keeps its level, so the beam is switched off before
 * release, at exit() (atexit), and on SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGABRT and the faults
 * SIGSEGV, SIGBUS, SIGFPE, SIGILL while those still have their default action (the process then
 * ends as it would have). SIGKILL cannot be caught: the systemd unit's ExecStopPost runs
 * `phasecam light off` for it. One instance per
 * process (the state is static): a second init answers -EBUSY. */
#ifndef GPIOD_LIGHT_H
#define GPIOD_LIGHT_H

#include <stddef.h>
#include <stdint.h>
#include "hal.h"

#define HAL_GPIOD_NO_LINE (-1)

struct hal_gpiod_config {
    const char *chip;          /* name (gpiochip0), /dev path, label (pinctrl-rp1) or number */
    int32_t beam_line;         /* line offset on chip; required */
    int beam_active_low;       /* the beam is on when the line is low */
    int32_t trigger_line;      /* HAL_GPIOD_NO_LINE if not wired */
    int32_t status_led_line;   /* HAL_GPIOD_NO_LINE if not wired */
    const char *consumer;      /* shown by gpioinfo; NULL: "phasecam" */
};

/* 0, or -errno with a message naming the chip and line in err: -ENOENT when the chip does not
 * exist (the message lists the chips there are), -EINVAL for a line the chip does not have,
 * -EBUSY for a line another program holds, -EBUSY for a second instance. */
int hal_gpiod_light_init(struct hal_light *light, const struct hal_gpiod_config *cfg, char *err,
                         size_t err_len);

#endif
