/* What a projector light shows when on: one colour over the whole frame, or a lit disc of
 * that colour on black (light_spot_px). Shared by the DRM light and the simulated one; parsing
 * only (no allocation, no I/O). */
#ifndef LIGHT_PATTERN_H
#define LIGHT_PATTERN_H

#include <stddef.h>
#include <stdint.h>

struct hal_light_pattern {
    uint8_t rgb[3];          /* the lit colour, 0 to 255 per channel */
    int spot;                /* 1: a disc of r_px about (x_px, y_px) on black; 0: the whole frame */
    uint32_t x_px, y_px, r_px; /* projector pixels, pixel-corner frame */
};

/* White over the whole frame. */
void hal_light_pattern_default(struct hal_light_pattern *p);
/* "white", "red", "green", "blue" or "#RRGGBB" (hex digits, either case) into p->rgb. 0, or
 * -EINVAL with "what was wrong" in msg (the caller adds where and what was expected). Black
 * (#000000) is refused: the light would never be on. */
int hal_light_color_parse(const char *s, struct hal_light_pattern *p, char *msg, size_t n);
#define HAL_LIGHT_COLOR_EXPECT "white, red, green, blue or #RRGGBB (not #000000)"
/* "X,Y,R" (whole numbers, R >= 1) into the spot fields; 0 or -EINVAL with msg. */
int hal_light_spot_parse(const char *s, struct hal_light_pattern *p, char *msg, size_t n);
#define HAL_LIGHT_SPOT_EXPECT "X,Y,R in projector pixels (whole numbers, R at least 1)"
/* Does the spot lie within a width x height frame? 0, or -EINVAL with msg naming the frame. */
int hal_light_spot_check(const struct hal_light_pattern *p, uint32_t width, uint32_t height,
                         char *msg, size_t n);
/* Is projector pixel (i, j) lit (its centre inside the disc, or no spot)? */
int hal_light_pattern_lit(const struct hal_light_pattern *p, uint32_t i, uint32_t j);

#endif
