/* Camera raw files through LibRaw's C API (replay_internal.h): the paper's DSLR capture, read
 * as the sensor's mosaic without demosaicing, so every sample stays linear in the light. */
#include "replay_internal.h"

#include <errno.h>
#include <libraw.h>
#include <math.h>
#include <string.h>
#include "pc_limits.h"

static libraw_data_t *lr; /* one handle, made at init and recycled between files */

/* LibRaw reports a short or corrupt raster through this callback (its default prints to stderr
 * and carries on with zeros): kept, so the file is refused instead of measured. */
static struct {
    int bad;
    int offset; /* -1: the file ended early; else the byte offset of corrupt data */
} data_error;

static void on_data_error(void *data, const char *file, const int offset)
{
    (void)data;
    (void)file;
    if (!data_error.bad) {
        data_error.bad = 1;
        data_error.offset = offset;
    }
}

int rp_raw_init(char *err, size_t err_len)
{
    if (!lr) {
        lr = libraw_init(0);
        if (lr)
            libraw_set_dataerror_handler(lr, on_data_error, NULL);
    }
    return lr ? 0 : hal_errf(-ENOMEM, err, err_len, "LibRaw: cannot start");
}

void rp_raw_free(void)
{
    if (lr)
        libraw_close(lr);
    lr = NULL;
}

static int raw_fail(int code, const char *path, const char *what, char *err, size_t n)
{
    int rc = code == LIBRAW_IO_ERROR ? -EIO : code == LIBRAW_UNSUFFICIENT_MEMORY ? -ENOMEM : -EINVAL;
    return hal_errf(rc, err, n, "%s: %s: %s, expected a camera raw file LibRaw reads", path, what,
                   libraw_strerror(code));
}

int rp_raw_read(const char *path, uint16_t *buf, size_t cap_samples, struct rp_image *img,
                char *err, size_t err_len)
{
    memset(img, 0, sizeof *img);
    if (!lr)
        return hal_errf(-EINVAL, err, err_len, "%s: raw reader not initialised", path);
    int rc = 0;
    data_error.bad = 0;
    int code = libraw_open_file(lr, path);
    if (code != LIBRAW_SUCCESS) {
        /* a positive code is the system's errno */
        if (code > 0)
            rc = hal_errf(-code, err, err_len, "%s: cannot open: %s", path, strerror(code));
        else
            rc = raw_fail(code, path, "cannot open", err, err_len);
        goto out;
    }
    if (lr->idata.is_foveon || (lr->idata.filters == 0 && lr->idata.colors != 1)) {
        rc = hal_errf(-EINVAL, err, err_len, "%s: %s %s is not a one-sample-per-pixel raw, expected "
                     "a Bayer or monochrome sensor's file", path, lr->idata.make, lr->idata.model);
        goto out;
    }
    uint32_t w = lr->sizes.width, h = lr->sizes.height;
    /* the CFA pattern of the visible area's first 2x2 cell (LibRaw: 0 R, 1 G, 2 B, 3 G2); a
     * pattern that is no 2x2 Bayer cell (X-Trans, four colours) is left NONE */
    if (lr->idata.filters >= 1000 && lr->idata.colors == 3) {
        static const char letter[4] = {'R', 'G', 'B', 'G'};
        char order[5] = {0};
        for (int i = 0; i < 4; i++) {
            int c = libraw_COLOR(lr, i >> 1, i & 1);
            order[i] = c >= 0 && c < 4 ? letter[c] : '?';
        }
        img->cfa = hal_cfa_from_order(order);
    }
    img->width = w;
    img->height = h;
    if (lr->other.shutter > 0.0f) {
        double us = floor((double)lr->other.shutter * 1e6 + 0.5);
        if (us >= PC_EXPOSURE_US_MIN && us <= PC_EXPOSURE_US_MAX) {
            img->has_exposure = 1;
            img->exposure_us = (uint32_t)us;
        }
    }
    if (!buf) {
        img->saturation_dn = lr->color.maximum ? lr->color.maximum : 65535.0;
        goto out;
    }
    if ((size_t)w * h > cap_samples) {
        rc = hal_errf(-E2BIG, err, err_len, "%s: %ux%u is larger than the frame buffer (%zu samples)",
                     path, w, h, cap_samples);
        goto out;
    }
    code = libraw_unpack(lr);
    if (data_error.bad) {
        if (data_error.offset < 0)
            rc = hal_errf(-EINVAL, err, err_len, "%s: the raw data ends early, expected a whole "
                         "camera raw file", path);
        else
            rc = hal_errf(-EINVAL, err, err_len, "%s: corrupt raw data near byte %d, expected a "
                         "whole camera raw file", path, data_error.offset);
        goto out;
    }
    if (code != LIBRAW_SUCCESS) {
        rc = raw_fail(code, path, "cannot unpack", err, err_len);
        goto out;
    }
    const uint16_t *raw = lr->rawdata.raw_image;
    size_t pitch = lr->sizes.raw_pitch / sizeof(uint16_t);
    if (!raw || pitch < (size_t)lr->sizes.left_margin + w ||
        (size_t)lr->sizes.top_margin + h > lr->sizes.raw_height) {
        rc = hal_errf(-EINVAL, err, err_len, "%s: no single-channel raw image after unpacking, "
                     "expected a Bayer or monochrome sensor's file", path);
        goto out;
    }
    for (uint32_t y = 0; y < h; y++)
        memcpy(buf + (size_t)y * w, raw + (size_t)(lr->sizes.top_margin + y) * pitch + lr->sizes.left_margin,
               (size_t)w * sizeof(uint16_t));
    /* the per-channel offsets cblack[0..3] add to the common black */
    double cb = 0.0;
    for (int i = 0; i < 4; i++)
        cb += lr->color.cblack[i];
    img->black_level_dn = lr->color.black + cb / 4.0;
    img->saturation_dn = lr->color.maximum ? lr->color.maximum : 65535.0;
out:
    libraw_recycle(lr);
    return rc;
}
