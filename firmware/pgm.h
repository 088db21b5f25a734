/* Binary PGM (Netpbm P5): 8-bit samples when maxval < 256, else 16-bit big-endian.
 * Header: "P5", width, height, maxval separated by whitespace and # comments, then exactly one
 * whitespace byte, then the raster. Reading fills a caller-owned buffer; nothing is allocated.
 * A file must hold exactly one image: bytes after the raster are refused (a wrong size or
 * maxval in the header shows up there, and the firmware never writes multi-image files). */
#ifndef PGM_H
#define PGM_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include "fw_util.h"
#include "pc_limits.h"

#define FW_PGM_MAX_SIDE ((unsigned)PC_SENSOR_PX_MAX)
#define FW_PGM_MAX_MAXVAL 65535u

struct fw_pgm_info {
    uint32_t width, height;
    uint32_t maxval;            /* 1..65535 */
    uint32_t bytes_per_sample;  /* 1 if maxval < 256, else 2 */
    uint64_t header_bytes;      /* offset of the raster */
};

/* Reads path into buf (cap_samples uint16 long; row stride = width). Errors name the file:
 * -ENOENT etc. when it cannot be opened, -EINVAL for a malformed file, -E2BIG when it is larger
 * than the buffer. */
FW_MUST_CHECK int fw_pgm_read(const char *path, uint16_t *buf, size_t cap_samples,
                              struct fw_pgm_info *info, char *err, size_t err_len);
/* The same from an open stream; name is used in messages only. */
FW_MUST_CHECK int fw_pgm_read_stream(FILE *fp, const char *name, uint16_t *buf, size_t cap_samples,
                                     struct fw_pgm_info *info, char *err, size_t err_len);
/* Header only; leaves fp at the first raster byte. */
FW_MUST_CHECK int fw_pgm_read_header(FILE *fp, const char *name, struct fw_pgm_info *info,
                                     char *err, size_t err_len);

/* Writes width x height samples (rows stride apart) atomically. Every sample must be <= maxval.
 * comment (may be NULL) goes in a header comment line; line breaks in it become blanks. */
FW_MUST_CHECK int fw_pgm_write(const char *path, const uint16_t *buf, uint32_t width,
                               uint32_t height, uint32_t stride, uint32_t maxval,
                               const char *comment, char *err, size_t err_len);

/* 0 if both have the same size and maxval, else -EINVAL with
 * "dark.pgm is 640x480 maxval 4095 but frame.pgm is 2028x1520 maxval 4095". */
FW_MUST_CHECK int fw_pgm_same_shape(const char *a_name, const struct fw_pgm_info *a,
                                    const char *b_name, const struct fw_pgm_info *b, char *err,
                                    size_t err_len);

#endif
