/* Projector patterns (light_pattern.h). */
#include "light_pattern.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "hal.h"

void hal_light_pattern_default(struct hal_light_pattern *p)
{
    memset(p, 0, sizeof *p);
    p->rgb[0] = p->rgb[1] = p->rgb[2] = 255;
}

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9')
        return c - '0';
    if (c >= 'a' && c <= 'f')
        return c - 'a' + 10;
    if (c >= 'A' && c <= 'F')
        return c - 'A' + 10;
    return -1;
}

int hal_light_color_parse(const char *s, struct hal_light_pattern *p, char *msg, size_t n)
{
    static const struct { const char *name; uint8_t rgb[3]; } named[] = {
        {"white", {255, 255, 255}}, {"red", {255, 0, 0}}, {"green", {0, 255, 0}},
        {"blue", {0, 0, 255}}};
    if (!s)
        return hal_errf(-EINVAL, msg, n, "no colour given");
    for (size_t i = 0; i < sizeof named / sizeof named[0]; i++)
        if (!strcmp(s, named[i].name)) {
            memcpy(p->rgb, named[i].rgb, 3);
            return 0;
        }
    if (s[0] != '#' || strlen(s) != 7)
        return hal_errf(-EINVAL, msg, n, "'%.40s' is not a colour name or #RRGGBB", s);
    uint8_t rgb[3];
    for (int c = 0; c < 3; c++) {
        int hi = hex_digit(s[1 + 2 * c]), lo = hex_digit(s[2 + 2 * c]);
        if (hi < 0 || lo < 0)
            return hal_errf(-EINVAL, msg, n, "'%s' has a character that is not a hex digit", s);
        rgb[c] = (uint8_t)(hi * 16 + lo);
    }
    if (!rgb[0] && !rgb[1] && !rgb[2])
        return hal_errf(-EINVAL, msg, n, "'%s' is black: the light would never be on", s);
    memcpy(p->rgb, rgb, 3);
    return 0;
}

/* A whole number 0 to 65535 from s up to a ',' or the end; the rest in *end. */
static int parse_coord(const char *s, const char **end, uint32_t *v)
{
    while (*s == ' ')
        s++;
    if (*s < '0' || *s > '9')
        return -1;
    char *e;
    errno = 0;
    unsigned long u = strtoul(s, &e, 10);
    if (errno || u > 65535)
        return -1;
    while (*e == ' ')
        e++;
    *v = (uint32_t)u;
    *end = e;
    return 0;
}

int hal_light_spot_parse(const char *s, struct hal_light_pattern *p, char *msg, size_t n)
{
    uint32_t v[3];
    const char *c = s ? s : "";
    for (int i = 0; i < 3; i++) {
        if (parse_coord(c, &c, &v[i]) || (i < 2 ? *c != ',' : *c != '\0'))
            return hal_errf(-EINVAL, msg, n, "'%.40s' is not three whole numbers 0 to 65535 "
                            "separated by commas", s ? s : "");
        if (i < 2)
            c++;
    }
    if (v[2] < 1)
        return hal_errf(-EINVAL, msg, n, "'%.40s' has radius 0", s);
    p->spot = 1;
    p->x_px = v[0];
    p->y_px = v[1];
    p->r_px = v[2];
    return 0;
}

int hal_light_spot_check(const struct hal_light_pattern *p, uint32_t width, uint32_t height,
                         char *msg, size_t n)
{
    if (!p->spot)
        return 0;
    if (p->x_px < p->r_px || p->y_px < p->r_px || (uint64_t)p->x_px + p->r_px > width ||
        (uint64_t)p->y_px + p->r_px > height)
        return hal_errf(-EINVAL, msg, n, "light_spot_px = %u,%u,%u reaches past the %ux%u frame, "
                        "expected the disc inside it (R <= X <= %u - R, R <= Y <= %u - R)",
                        p->x_px, p->y_px, p->r_px, width, height, width, height);
    return 0;
}

int hal_light_pattern_lit(const struct hal_light_pattern *p, uint32_t i, uint32_t j)
{
    if (!p->spot)
        return 1;
    double dx = (double)i + 0.5 - (double)p->x_px, dy = (double)j + 0.5 - (double)p->y_px;
    return dx * dx + dy * dy <= (double)p->r_px * (double)p->r_px;
}
