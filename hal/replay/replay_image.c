/* One still image through the recording's readers (replay.h): measure's PGM, PNG and raw. */
#include "replay.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include "replay_internal.h"

const char *hal_image_format_name(enum hal_image_format format)
{
    switch (format) {
    case HAL_IMAGE_PGM: return "PGM";
    case HAL_IMAGE_PNG: return "PNG";
    case HAL_IMAGE_RAW: return "camera raw";
    }
    return "?";
}

#define LINEAR_INPUTS "a binary PGM (P5), a 16-bit greyscale PNG of the sensor's values or the camera's raw file (DNG)"

int hal_image_sniff(const char *path, enum hal_image_format *format, char *err, size_t err_len)
{
    FILE *fp = fopen(path, "rb");
    if (!fp) {
        int e = errno;
        return hal_errf(-e, err, err_len, "%s: cannot open: %s", path, strerror(e));
    }
    unsigned char m[8] = {0};
    size_t got = fread(m, 1, sizeof m, fp);
    fclose(fp);
    static const unsigned char png_magic[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    if (got >= 3 && m[0] == 0xff && m[1] == 0xd8 && m[2] == 0xff)
        return hal_errf(-EINVAL, err, err_len,
                        "%s is a JPEG: the camera has tone-mapped, gamma-encoded and lossily "
                        "compressed its samples, so they are not proportional to the light and the "
                        "phase function cannot be measured from them; expected " LINEAR_INPUTS
                        " (e.g. rpicam-still --raw writes a DNG)", path);
    if (got >= 2 && m[0] == 'P' && m[1] == '5') {
        *format = HAL_IMAGE_PGM;
        return 0;
    }
    if (got >= 2 && m[0] == 'P' && m[1] >= '1' && m[1] <= '7')
        return hal_errf(-EINVAL, err, err_len, "%s is a Netpbm P%c file, expected " LINEAR_INPUTS
                        " (netpbm's pnmtopnm turns a plain P2 into P5)", path, m[1]);
    if (got == 8 && !memcmp(m, png_magic, 8)) {
        *format = HAL_IMAGE_PNG;
        return 0;
    }
    if (got < 8)
        return hal_errf(-EINVAL, err, err_len, "%s: %zu bytes long, expected " LINEAR_INPUTS, path, got);
    *format = HAL_IMAGE_RAW;
    return 0;
}

int hal_image_read(const char *path, uint16_t *buf, size_t cap_samples, struct hal_image_info *info,
                   char *err, size_t err_len)
{
    memset(info, 0, sizeof *info);
    enum hal_image_format f;
    int rc = hal_image_sniff(path, &f, err, err_len);
    if (rc)
        return rc;
    struct rp_image img;
    switch (f) {
    case HAL_IMAGE_PGM:
        rc = rp_pgm_read(path, buf, cap_samples, &img, err, err_len);
        break;
    case HAL_IMAGE_PNG:
        if ((rc = rp_png_arena_init()))
            return hal_errf(rc, err, err_len, "%s: no memory for the PNG reader", path);
        rc = rp_png_read(path, buf, cap_samples, &img, err, err_len);
        break;
    case HAL_IMAGE_RAW: {
        if ((rc = rp_raw_init(err, err_len)))
            return rc;
        char why[400];
        rc = rp_raw_read(path, buf, cap_samples, &img, why, sizeof why);
        /* LibRaw says "Input/output error" for a file it does not know: sniff read it fine */
        if (rc == -EINVAL || rc == -ENOTSUP || rc == -EPROTO || rc == -EIO)
            return hal_errf(-EINVAL, err, err_len, "%s is neither a PGM (P5) nor a PNG, and as a camera raw "
                            "file: %s; expected " LINEAR_INPUTS, path, why);
        if (rc)
            return hal_errf(rc, err, err_len, "%s", why);
        break;
    }
    }
    if (rc)
        return rc;
    *info = (struct hal_image_info){f, img.width, img.height, img.saturation_dn, img.black_level_dn,
                                    img.has_exposure, img.exposure_us, img.cfa};
    return 0;
}
