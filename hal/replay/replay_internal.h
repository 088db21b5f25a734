/* Inside hal/replay: the frame readers the replay camera uses. Each reads one file into a
 * caller-owned MONO16 buffer (row stride = width), or only its header when buf is NULL, and
 * states what the file says about itself. Errors name the file and what was expected. */
#ifndef REPLAY_INTERNAL_H
#define REPLAY_INTERNAL_H

#include <stddef.h>
#include <stdint.h>
#include "hal.h"

struct rp_image {
    uint32_t width, height;
    double saturation_dn;   /* a sample at or above this is clipped */
    double black_level_dn;
    int has_exposure;       /* the file states its exposure */
    uint32_t exposure_us;
    int has_gain;
    double gain;
    uint32_t cfa;           /* enum hal_cfa: a raw file's 2x2 colour filter pattern; NONE: mono */
};

/* Binary PGM (P5), strictly: one image, nothing after the raster, no sample above maxval.
 * Exposure from a header comment "exposure N us" (as phasecam simulate writes it). */
int rp_pgm_read(const char *path, uint16_t *buf, size_t cap_samples, struct rp_image *img,
                char *err, size_t err_len);

/* 8- or 16-bit greyscale PNG, not interlaced; an sBIT chunk below 16 bits shifts samples
 * down. tEXt keys exposure_us and analogue_gain before the image data. libpng allocates from
 * an arena made in rp_png_arena_init, never from the heap after it. */
int rp_png_arena_init(void);
void rp_png_arena_free(void);
int rp_png_read(const char *path, uint16_t *buf, size_t cap_samples, struct rp_image *img,
                char *err, size_t err_len);

/* A camera raw file through LibRaw (DNG, CR2, NEF, ARW, ...): the visible area of the sensor's
 * mosaic as it is, white level as saturation, black level, exposure from the shutter time.
 * LibRaw allocates the raw image inside libraw_unpack: a bench tool's path, not the device's. */
int rp_raw_init(char *err, size_t err_len);
void rp_raw_free(void);
int rp_raw_read(const char *path, uint16_t *buf, size_t cap_samples, struct rp_image *img,
                char *err, size_t err_len);


/* A plain decimal from lo to hi (no sign, no spaces, nothing after it) into out; 0 or -EINVAL. */
int rp_parse_u32(const char *s, uint32_t lo, uint32_t hi, uint32_t *out);

#endif
