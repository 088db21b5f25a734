/* One GPIO output line (gpiod_output.h). */
#include "gpiod_output.h"

#include <dirent.h>
#include <errno.h>
#include <gpiod.h>
#include <stdio.h>
#include <string.h>
#include "hal.h"

void hal_gpiod_list_chips(char *out, size_t n)
{
    out[0] = '\0';
    DIR *d = opendir("/dev");
    size_t used = 0;
    if (d) {
        struct dirent *e;
        while ((e = readdir(d)) != NULL)
            if (strncmp(e->d_name, "gpiochip", 8) == 0 && used + strlen(e->d_name) + 2 < n)
                used += (size_t)snprintf(out + used, n - used, "%s%s", used ? " " : "", e->d_name);
        closedir(d);
    }
    if (!out[0])
        snprintf(out, n, "none");
}

void hal_gpiod_output_close(struct hal_gpiod_output *o)
{
    if (!o || !o->chip)
        return;
    if (o->line) {
        (void)gpiod_line_set_value(o->line, o->idle);
        gpiod_line_release(o->line);
        o->line = NULL;
    }
    gpiod_chip_close(o->chip);
    o->chip = NULL;
}

int hal_gpiod_output_open(struct hal_gpiod_output *o, const struct hal_gpiod_output_config *cfg,
                          char *err, size_t err_len)
{
    if (!o || !cfg || !cfg->chip || !cfg->chip[0] || !cfg->what || !cfg->source)
        return hal_errf(-EINVAL, err, err_len, "gpiod output: no chip named, expected a chip, "
                        "the line's job and where they were set");
    memset(o, 0, sizeof *o);
    o->idle = cfg->idle ? 1 : 0;
    const char *what = cfg->what, *chip = cfg->chip;
    unsigned line = cfg->line;

    errno = 0;
    o->chip = gpiod_chip_open_lookup(chip);
    if (!o->chip) {
        int e = errno ? errno : ENOENT;
        char chips[256];
        hal_gpiod_list_chips(chips, sizeof chips);
        return hal_errf(-e, err, err_len, "%s: gpio chip '%s' (line %u): cannot open it: %s; GPIO "
                        "chips here: %s, expected one of them (name, /dev path, label or number) "
                        "in %s", what, chip, line, strerror(e), chips, cfg->source);
    }
    unsigned lines = gpiod_chip_num_lines(o->chip);
    int rc = 0;
    if (line >= lines) {
        rc = hal_errf(-EINVAL, err, err_len, "%s: gpio chip '%s' (%s): line %u does not exist, "
                      "expected a line offset 0 to %u in %s", what, chip,
                      gpiod_chip_label(o->chip), line, lines ? lines - 1u : 0u, cfg->source);
    } else if (!(o->line = gpiod_chip_get_line(o->chip, line))) {
        int e = errno ? errno : EIO;
        rc = hal_errf(-e, err, err_len, "%s: gpio chip '%s': line %u: cannot get the line: %s",
                      what, chip, line, strerror(e));
    } else if (gpiod_line_request_output(o->line, cfg->consumer ? cfg->consumer : "phasecam",
                                         o->idle) != 0) {
        int e = errno ? errno : EIO;
        const char *user = gpiod_line_is_used(o->line) ? gpiod_line_consumer(o->line) : NULL;
        rc = hal_errf(-e, err, err_len, "%s: gpio chip '%s': line %u: cannot request it as an "
                      "output: %s%s%s%s, expected a line no driver or program holds", what, chip,
                      line, strerror(e), user ? " (held by '" : "", user ? user : "",
                      user ? "')" : "");
        o->line = NULL; /* not ours to release */
    }
    if (rc)
        hal_gpiod_output_close(o);
    return rc;
}

int hal_gpiod_output_set(struct hal_gpiod_output *o, int value)
{
    if (!o || !o->line)
        return -ENODEV;
    return gpiod_line_set_value(o->line, value ? 1 : 0) != 0 ? (errno ? -errno : -EIO) : 0;
}
