/* libgpiod 1.6 and 2.x behind one small API (gpiod_lines.h). */
#include "gpiod_lines.h"

#include <ctype.h>
#include <dirent.h>
#include <errno.h>
#include <gpiod.h>
#include <limits.h>
#include <stdio.h>
#include <string.h>

#ifndef HAL_GPIOD_API
#error "HAL_GPIOD_API is not set: hal/hal.mk sets it from pkg-config's libgpiod version (1 or 2)"
#endif

static const char *dev_dir = "/dev";

void hal_gpiod_test_set_dev_dir(const char *dir) { dev_dir = dir ? dir : "/dev"; }
const char *hal_gpio_dev_dir(void) { return dev_dir; }

static void copy_text(char *out, size_t n, const char *s)
{
    if (n)
        snprintf(out, n, "%s", s ? s : "");
}

#if HAL_GPIOD_API == 1

struct gpiod_chip *hal_gpio_chip_open(const char *descr) { return gpiod_chip_open_lookup(descr); }
void hal_gpio_chip_close(struct gpiod_chip *chip) { gpiod_chip_close(chip); }
unsigned hal_gpio_chip_num_lines(struct gpiod_chip *chip) { return gpiod_chip_num_lines(chip); }

void hal_gpio_chip_label(struct gpiod_chip *chip, char *out, size_t n)
{
    const char *l = gpiod_chip_label(chip);
    copy_text(out, n, l ? l : "?");
}

int hal_gpio_request_output(struct gpiod_chip *chip, unsigned offset, int active_low, int value,
                            const char *consumer, struct hal_gpio_line *line, char *holder,
                            size_t holder_len)
{
    copy_text(holder, holder_len, "");
    line->handle = NULL;
    line->offset = offset;
    errno = 0;
    struct gpiod_line *l = gpiod_chip_get_line(chip, offset);
    if (!l)
        return errno ? -errno : -EIO;
    int flags = active_low ? GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW : 0;
    if (gpiod_line_request_output_flags(l, consumer, flags, value ? 1 : 0) != 0) {
        int e = errno ? errno : EIO;
        if (gpiod_line_is_used(l))
            copy_text(holder, holder_len, gpiod_line_consumer(l));
        return -e;
    }
    line->handle = l;
    return 0;
}

int hal_gpio_set(const struct hal_gpio_line *line, int value)
{
    if (!line->handle)
        return -ENODEV;
    return gpiod_line_set_value(line->handle, value ? 1 : 0) != 0 ? (errno ? -errno : -EIO) : 0;
}

int hal_gpio_get(const struct hal_gpio_line *line)
{
    if (!line->handle)
        return -ENODEV;
    int v = gpiod_line_get_value(line->handle);
    return v < 0 ? (errno ? -errno : -EIO) : v;
}

void hal_gpio_release(struct hal_gpio_line *line)
{
    if (line->handle)
        gpiod_line_release(line->handle);
    line->handle = NULL;
}

#elif HAL_GPIOD_API == 2

static int all_digits(const char *s)
{
    if (!*s)
        return 0;
    for (; *s; s++)
        if (!isdigit((unsigned char)*s))
            return 0;
    return 1;
}

/* v2 opens by path only; the rest of v1's lookup (name, number, label) is done here. */
struct gpiod_chip *hal_gpio_chip_open(const char *descr)
{
    char path[PATH_MAX];
    if (strchr(descr, '/'))
        return gpiod_chip_open(descr);
    if (all_digits(descr)) {
        snprintf(path, sizeof path, "%s/gpiochip%s", dev_dir, descr);
        return gpiod_chip_open(path);
    }
    int denied = 0;
    if (strncmp(descr, "gpiochip", 8) == 0) {
        snprintf(path, sizeof path, "%s/%s", dev_dir, descr);
        struct gpiod_chip *c = gpiod_chip_open(path);
        if (c || errno != ENOENT)
            return c;
    }
    /* a label: every chip is opened and asked */
    DIR *d = opendir(dev_dir);
    if (d) {
        struct dirent *e;
        while ((e = readdir(d)) != NULL) {
            if (strncmp(e->d_name, "gpiochip", 8) != 0)
                continue;
            snprintf(path, sizeof path, "%s/%s", dev_dir, e->d_name);
            struct gpiod_chip *c = gpiod_chip_open(path);
            if (!c) {
                denied |= errno == EACCES || errno == EPERM;
                continue;
            }
            struct gpiod_chip_info *info = gpiod_chip_get_info(c);
            int match = info && strcmp(gpiod_chip_info_get_label(info), descr) == 0;
            if (info)
                gpiod_chip_info_free(info);
            if (match) {
                closedir(d);
                return c;
            }
            gpiod_chip_close(c);
        }
        closedir(d);
    }
    /* a chip that could not be opened may have been the one: said so, not "no such chip" */
    errno = denied ? EACCES : ENOENT;
    return NULL;
}

void hal_gpio_chip_close(struct gpiod_chip *chip) { gpiod_chip_close(chip); }

unsigned hal_gpio_chip_num_lines(struct gpiod_chip *chip)
{
    struct gpiod_chip_info *info = gpiod_chip_get_info(chip);
    if (!info)
        return 0;
    size_t n = gpiod_chip_info_get_num_lines(info);
    gpiod_chip_info_free(info);
    return n > UINT_MAX ? UINT_MAX : (unsigned)n;
}

void hal_gpio_chip_label(struct gpiod_chip *chip, char *out, size_t n)
{
    struct gpiod_chip_info *info = gpiod_chip_get_info(chip);
    copy_text(out, n, info ? gpiod_chip_info_get_label(info) : "?");
    if (info)
        gpiod_chip_info_free(info);
}

int hal_gpio_request_output(struct gpiod_chip *chip, unsigned offset, int active_low, int value,
                            const char *consumer, struct hal_gpio_line *line, char *holder,
                            size_t holder_len)
{
    copy_text(holder, holder_len, "");
    line->handle = NULL;
    line->offset = offset;
    struct gpiod_line_settings *ls = gpiod_line_settings_new();
    struct gpiod_line_config *lc = gpiod_line_config_new();
    struct gpiod_request_config *rc = gpiod_request_config_new();
    struct gpiod_line_request *req = NULL;
    int e = ENOMEM;
    if (ls && lc && rc &&
        gpiod_line_settings_set_direction(ls, GPIOD_LINE_DIRECTION_OUTPUT) == 0 &&
        gpiod_line_settings_set_output_value(ls, value ? GPIOD_LINE_VALUE_ACTIVE
                                                       : GPIOD_LINE_VALUE_INACTIVE) == 0) {
        gpiod_line_settings_set_active_low(ls, active_low != 0);
        gpiod_request_config_set_consumer(rc, consumer);
        errno = 0;
        if (gpiod_line_config_add_line_settings(lc, &offset, 1, ls) == 0)
            req = gpiod_chip_request_lines(chip, rc, lc);
        e = errno ? errno : EIO;
    }
    if (rc)
        gpiod_request_config_free(rc);
    if (lc)
        gpiod_line_config_free(lc);
    if (ls)
        gpiod_line_settings_free(ls);
    if (!req) {
        struct gpiod_line_info *info = gpiod_chip_get_line_info(chip, offset);
        if (info) {
            if (gpiod_line_info_is_used(info))
                copy_text(holder, holder_len, gpiod_line_info_get_consumer(info));
            gpiod_line_info_free(info);
        }
        return -e;
    }
    line->handle = req;
    return 0;
}

int hal_gpio_set(const struct hal_gpio_line *line, int value)
{
    if (!line->handle)
        return -ENODEV;
    return gpiod_line_request_set_value(line->handle, line->offset,
                                        value ? GPIOD_LINE_VALUE_ACTIVE
                                              : GPIOD_LINE_VALUE_INACTIVE) != 0
               ? (errno ? -errno : -EIO) : 0;
}

int hal_gpio_get(const struct hal_gpio_line *line)
{
    if (!line->handle)
        return -ENODEV;
    enum gpiod_line_value v = gpiod_line_request_get_value(line->handle, line->offset);
    if (v == GPIOD_LINE_VALUE_ERROR)
        return errno ? -errno : -EIO;
    return v == GPIOD_LINE_VALUE_ACTIVE;
}

void hal_gpio_release(struct hal_gpio_line *line)
{
    if (line->handle)
        gpiod_line_request_release(line->handle);
    line->handle = NULL;
}

#else
#error "HAL_GPIOD_API must be 1 (libgpiod 1.6) or 2 (libgpiod 2.x)"
#endif
