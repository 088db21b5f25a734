/* A minimal, strict binary PGM (P5) reader for the replay camera (replay_internal.h). hal/ may
 * not use the firmware's reader; this one accepts exactly what Netpbm calls one P5 image. */
#include "replay_internal.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "pc_limits.h"

#define PGM_MAX_SIDE ((unsigned)PC_SENSOR_PX_MAX)
#define COMMENT_MAX 256

static int is_space(int c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f'; }

/* "exposure N us" anywhere in a comment. */
static void comment_exposure(const char *c, struct rp_image *img)
{
    for (const char *p = strstr(c, "exposure "); p; p = strstr(p + 1, "exposure ")) {
        char *end;
        const char *d = p + 9;
        if (*d < '0' || *d > '9')
            continue;
        unsigned long v = strtoul(d, &end, 10);
        if (strncmp(end, " us", 3) == 0 && v >= PC_EXPOSURE_US_MIN && v <= PC_EXPOSURE_US_MAX) {
            img->has_exposure = 1;
            img->exposure_us = (uint32_t)v;
            return;
        }
    }
}

/* Skips blanks and comments, then reads one decimal number of at most max. The last one
 * (maxval) must end in exactly one whitespace byte: the raster follows it. */
static int header_number(FILE *fp, uint32_t max, uint32_t *out, struct rp_image *img, int last)
{
    int c;
    for (;;) {
        c = getc(fp);
        if (c == '#') {
            char text[COMMENT_MAX];
            size_t n = 0;
            while ((c = getc(fp)) != EOF && c != '\n')
                if (n + 1 < sizeof text)
                    text[n++] = (char)c;
            text[n] = '\0';
            comment_exposure(text, img);
            if (c == EOF)
                return -EINVAL;
        } else if (!is_space(c)) {
            break;
        }
    }
    if (c < '0' || c > '9')
        return -EINVAL;
    uint64_t v = 0;
    while (c >= '0' && c <= '9') {
        v = v * 10u + (uint64_t)(c - '0');
        if (v > max)
            return -ERANGE;
        c = getc(fp);
    }
    if (!is_space(c) && (c != '#' || last))
        return -EINVAL;
    if (c == '#')
        ungetc(c, fp);
    *out = (uint32_t)v;
    return 0;
}

int rp_pgm_read(const char *path, uint16_t *buf, size_t cap_samples, struct rp_image *img,
                char *err, size_t err_len)
{
    memset(img, 0, sizeof *img);
    FILE *fp = fopen(path, "rb");
    if (!fp) {
        int e = errno;
        return hal_errf(-e, err, err_len, "%s: cannot open: %s", path, strerror(e));
    }
    int rc = 0;
    uint32_t w = 0, h = 0, maxval = 0;
    if (getc(fp) != 'P' || getc(fp) != '5') {
        rc = hal_errf(-EINVAL, err, err_len, "%s: not a binary PGM, expected the magic 'P5'", path);
        goto out;
    }
    if (header_number(fp, PGM_MAX_SIDE, &w, img, 0) || w == 0 ||
        header_number(fp, PGM_MAX_SIDE, &h, img, 0) || h == 0 ||
        header_number(fp, 65535u, &maxval, img, 1) || maxval == 0) {
        rc = hal_errf(-EINVAL, err, err_len,
                     "%s: bad PGM header, expected 'P5 WIDTH HEIGHT MAXVAL' with sides 1 to %u "
                     "and maxval 1 to 65535", path, PGM_MAX_SIDE);
        goto out;
    }
    img->width = w;
    img->height = h;
    img->saturation_dn = (double)maxval;
    if (!buf)
        goto out;
    size_t n = (size_t)w * h, bps = maxval < 256u ? 1u : 2u;
    if (n > cap_samples) {
        rc = hal_errf(-E2BIG, err, err_len, "%s: %ux%u is larger than the frame buffer (%zu samples)",
                     path, w, h, cap_samples);
        goto out;
    }
    uint8_t *bytes = (uint8_t *)buf;
    if (fread(bytes, bps, n, fp) != n) {
        rc = hal_errf(ferror(fp) ? -EIO : -EINVAL, err, err_len,
                     "%s: raster shorter than %ux%u samples of %zu byte(s)", path, w, h, bps);
        goto out;
    }
    if (getc(fp) != EOF) {
        rc = hal_errf(-EINVAL, err, err_len, "%s: bytes after the %ux%u raster, expected one image",
                     path, w, h);
        goto out;
    }
    /* in place: 16-bit big-endian pairs, or bytes widened from the end backwards */
    if (bps == 2) {
        for (size_t i = 0; i < n; i++)
            buf[i] = (uint16_t)((unsigned)bytes[2 * i] << 8 | bytes[2 * i + 1]);
    } else {
        for (size_t i = n; i-- > 0;)
            buf[i] = bytes[i];
    }
    for (size_t i = 0; i < n; i++)
        if (buf[i] > maxval) {
            rc = hal_errf(-EINVAL, err, err_len, "%s: sample %u at (%zu, %zu) is above maxval %u",
                         path, buf[i], i % w, i / w, maxval);
            goto out;
        }
out:
    fclose(fp);
    return rc;
}
