/* One GPIO output line through libgpiod 1.6 or 2.x (gpiod_lines.h): requested at open, set, released at close
 * (set back to its idle value first: a released output keeps its level). libgpiod allocates its
 * chip and line objects in open only; set is one ioctl. Each line has its own chip handle, so it
 * can share a chip with the gpiod light (gpiod_light.h). */
#ifndef GPIOD_OUTPUT_H
#define GPIOD_OUTPUT_H

#include <stddef.h>
#include <stdint.h>
#include "gpiod_lines.h"

struct hal_gpiod_output_config {
    const char *chip;          /* name (gpiochip0), /dev path, label (pinctrl-rp1) or number */
    uint32_t line;             /* offset on chip */
    int idle;                  /* 0 or 1: requested with it, set back to it at close */
    const char *what;          /* the line's job, for messages: "RS-485 driver enable" */
    const char *source;        /* where chip and line were set, for messages */
    const char *consumer;      /* shown by gpioinfo; NULL: "phasecam" */
};

struct hal_gpiod_output {
    struct gpiod_chip *chip;   /* NULL: not open */
    struct hal_gpio_line line;
    int idle;
};

/* 0, or -errno with a message naming what, the chip and the line and what was expected:
 * -ENOENT no such chip (the chips there are listed), -EINVAL no such line, -EBUSY a line held
 * elsewhere (by whom, when the kernel says). On error nothing is held. */
int hal_gpiod_output_open(struct hal_gpiod_output *o, const struct hal_gpiod_output_config *cfg,
                          char *err, size_t err_len);
/* 0, -ENODEV when not open, or -errno of the write. No allocation. */
int hal_gpiod_output_set(struct hal_gpiod_output *o, int value);
/* Idle value, release, chip closed. Safe when not open and twice. */
void hal_gpiod_output_close(struct hal_gpiod_output *o);

/* "gpiochip0 gpiochip1" from /dev, or "none": for a message about a chip not found. */
void hal_gpiod_list_chips(char *out, size_t n);

#endif
