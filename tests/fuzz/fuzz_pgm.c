/* The firmware's PGM reader (firmware/pgm.c: measure's --frame, --dark, --reference). */
#include "fuzz/fuzz.h"
#include "pgm.h"

#define CAP_SAMPLES (1u << 20)

FUZZ_TARGET(pgm)
{
    static uint16_t buf[CAP_SAMPLES];
    const char *path = fuzz_write_file("frame.pgm", data, size);
    if (!path)
        return 0;
    struct fw_pgm_info info;
    char err[512] = "";
    int rc = fw_pgm_read(path, buf, CAP_SAMPLES, &info, err, sizeof err);
    FUZZ_CHECK_REFUSAL(rc, err);
    if (rc == 0) {
        size_t n = (size_t)info.width * info.height;
        FUZZ_CHECK(info.width >= 1 && info.height >= 1 && n <= CAP_SAMPLES, "%ux%u", info.width,
                   info.height);
        FUZZ_CHECK(info.maxval >= 1 && info.maxval <= 65535, "maxval %u", info.maxval);
        FUZZ_CHECK(info.header_bytes + n * info.bytes_per_sample == size,
                   "header %llu + raster != %zu bytes", (unsigned long long)info.header_bytes, size);
        for (size_t i = 0; i < n; i++)
            FUZZ_CHECK(buf[i] <= info.maxval, "sample %zu is %u > maxval %u", i, buf[i], info.maxval);
    }
    return 0;
}
