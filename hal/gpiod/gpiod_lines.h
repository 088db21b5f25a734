/* The few libgpiod calls the gpiod backends make, over libgpiod 1.6 (Debian 12: the v1 API) and
 * 2.x (Debian 13, Raspberry Pi OS on Debian 13: the v2 API). hal/hal.mk asks pkg-config which one
 * is installed and sets HAL_GPIOD_API to 1 or 2; only gpiod_lines.c sees the difference.
 * A chip is named as libgpiod 1.6's gpiod_chip_open_lookup() takes it, with both APIs: a /dev
 * path, a name (gpiochip0), a number (0) or a label (pinctrl-rp1). Allocations (libgpiod's) only
 * in hal_gpio_chip_open and hal_gpio_request_output. */
#ifndef GPIOD_LINES_H
#define GPIOD_LINES_H

#include <stddef.h>

struct gpiod_chip;

/* A requested output line: v1 a struct gpiod_line, v2 a struct gpiod_line_request. */
struct hal_gpio_line {
    void *handle;              /* NULL: not requested */
    unsigned offset;
};

/* The chip, or NULL with errno (ENOENT when no chip has that name, path, number or label). */
struct gpiod_chip *hal_gpio_chip_open(const char *descr);
void hal_gpio_chip_close(struct gpiod_chip *chip);
unsigned hal_gpio_chip_num_lines(struct gpiod_chip *chip);
/* The chip's label into out ("?" if it cannot be read). */
void hal_gpio_chip_label(struct gpiod_chip *chip, char *out, size_t n);

/* Requests line offset as an output at value (1 active), active low or high. 0, or -errno with
 * holder set to the consumer holding the line ("" if none or unknown). */
int hal_gpio_request_output(struct gpiod_chip *chip, unsigned offset, int active_low, int value,
                            const char *consumer, struct hal_gpio_line *line, char *holder,
                            size_t holder_len);
/* 0 or -errno. One ioctl, no allocation: callable from a signal handler. */
int hal_gpio_set(const struct hal_gpio_line *line, int value);
/* 1 active, 0 inactive, or -errno. */
int hal_gpio_get(const struct hal_gpio_line *line);
/* Releases the line (its level stays); harmless when not requested. */
void hal_gpio_release(struct hal_gpio_line *line);

/* ---- test-only ---- */
/* The folder chips are looked up and listed in ("/dev" when NULL). */
void hal_gpiod_test_set_dev_dir(const char *dir);
const char *hal_gpio_dev_dir(void);

#endif
