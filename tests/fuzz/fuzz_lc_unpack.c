/* Unpacking a libcamera raw buffer (hal/libcamera/lc_unpack.c): the driver gives the bytes,
 * their count and the stride; the first 12 input bytes pick packing, bits, width, height, stride
 * and the output's size, the rest is the buffer. */
#include "fuzz/fuzz.h"
#include "libcamera/lc_unpack.h"

#define MAX_OUT (1u << 16)

FUZZ_TARGET(lc_unpack)
{
    static uint16_t out[MAX_OUT];
    if (size < 12)
        return 0;
    struct lc_layout l = {(lc_packing)(data[0] % 7), 6u + data[1] % 12u};
    uint32_t width = 1u + (uint32_t)(data[2] | data[3] << 8) % 512u;
    uint32_t height = 1u + (uint32_t)data[4] % 64u;
    uint32_t stride = (uint32_t)(data[5] | data[6] << 8 | data[7] << 16) % 4096u;
    size_t dst_samples = (size_t)(data[8] | data[9] << 8 | data[10] << 16) % (MAX_OUT + 1u);
    uint32_t dst_stride = width + data[11] % 4u;
    const uint8_t *src = data + 12;
    size_t src_bytes = size - 12;
    size_t row = lc_row_bytes(&l, width);
    memset(out, 0xA5, sizeof out);
    int rc = lc_unpack_frame(&l, src, src_bytes, stride, width, height, out, dst_samples,
                             dst_stride);
    FUZZ_CHECK(rc == 0 || rc == -EINVAL || rc == -ENOSPC, "rc %d", rc);
    if (rc == 0) {
        FUZZ_CHECK(row > 0 && stride >= row, "row %zu, stride %u", row, stride);
        FUZZ_CHECK((size_t)(height - 1) * stride + row <= src_bytes, "read past the source");
        /* nothing past the frame is written */
        size_t end = (size_t)(height - 1) * dst_stride + width;
        FUZZ_CHECK(end <= dst_samples, "frame ends at %zu, %zu samples", end, dst_samples);
        for (size_t i = end; i < MAX_OUT; i++)
            FUZZ_CHECK(out[i] == 0xA5A5, "sample %zu written past the frame", i);
        for (uint32_t y = 0; y < height; y++)
            for (uint32_t x = 0; x < width; x++)
                FUZZ_CHECK(out[(size_t)y * dst_stride + x] < (1u << l.bits) || l.bits >= 16,
                           "(%u, %u) = %u above %u bits", x, y, out[(size_t)y * dst_stride + x],
                           l.bits);
    }
    return 0;
}
