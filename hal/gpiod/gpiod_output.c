/* One GPIO output line (gpiod_output.h). */
#include "gpiod_output.h"

#include <dirent.h>
#include <errno.h>
#include <stdio.h>
#include <string.h>
#include "hal.h"

void hal_gpiod_list_chips(char *out, size_t n)
{
    out[0] = '\0';
    DIR *d = opendir(hal_gpio_dev_dir());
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
    if (o->line.handle) {
        (void)hal_gpio_set(&o->line, o->idle);
        hal_gpio_release(&o->line);
    }
    hal_gpio_chip_close(o->chip);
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
    o->chip = hal_gpio_chip_open(chip);
    if (!o->chip) {
        int e = errno ? errno : ENOENT;
        char chips[256];
        hal_gpiod_list_chips(chips, sizeof chips);
        return hal_errf(-e, err, err_len, "%s: gpio chip '%s' (line %u): cannot open it: %s; GPIO "
                        "chips here: %s, expected one of them (name, /dev path, label or number) "
                        "in %s", what, chip, line, strerror(e), chips, cfg->source);
    }
    unsigned lines = hal_gpio_chip_num_lines(o->chip);
    int rc = 0;
    char user[64];
    if (line >= lines) {
        char label[64];
        hal_gpio_chip_label(o->chip, label, sizeof label);
        rc = hal_errf(-EINVAL, err, err_len, "%s: gpio chip '%s' (%s): line %u does not exist, "
                      "expected a line offset 0 to %u in %s", what, chip, label, line,
                      lines ? lines - 1u : 0u, cfg->source);
    } else if ((rc = hal_gpio_request_output(o->chip, line, 0, o->idle,
                                             cfg->consumer ? cfg->consumer : "phasecam", &o->line,
                                             user, sizeof user)) != 0) {
        rc = hal_errf(rc, err, err_len, "%s: gpio chip '%s': line %u: cannot request it as an "
                      "output: %s%s%s%s, expected a line no driver or program holds", what, chip,
                      line, strerror(-rc), user[0] ? " (held by '" : "", user,
                      user[0] ? "')" : "");
    }
    if (rc)
        hal_gpiod_output_close(o);
    return rc;
}

int hal_gpiod_output_set(struct hal_gpiod_output *o, int value)
{
    if (!o || !o->line.handle)
        return -ENODEV;
    return hal_gpio_set(&o->line, value);
}
