/* The replay camera's PGM reader (hal/replay/replay_pgm.c: a recording's frames), header only
 * and whole. */
#include "fuzz/fuzz.h"
#include "replay/replay_internal.h"

#define CAP_SAMPLES (1u << 20)

FUZZ_TARGET(replay_pgm)
{
    static uint16_t buf[CAP_SAMPLES];
    const char *path = fuzz_write_file("frame.pgm", data, size);
    if (!path)
        return 0;
    struct rp_image head, img;
    char err[512] = "";
    int rc = rp_pgm_read(path, NULL, 0, &head, err, sizeof err);
    FUZZ_CHECK_REFUSAL(rc, err);
    err[0] = '\0';
    rc = rp_pgm_read(path, buf, CAP_SAMPLES, &img, err, sizeof err);
    FUZZ_CHECK_REFUSAL(rc, err);
    if (rc == 0) {
        size_t n = (size_t)img.width * img.height;
        FUZZ_CHECK(n >= 1 && n <= CAP_SAMPLES, "%ux%u", img.width, img.height);
        FUZZ_CHECK(img.width == head.width && img.height == head.height, "header %ux%u, image %ux%u",
                   head.width, head.height, img.width, img.height);
        FUZZ_CHECK(img.saturation_dn >= 1 && img.saturation_dn <= 65535, "maxval %g",
                   img.saturation_dn);
        for (size_t i = 0; i < n; i++)
            FUZZ_CHECK(buf[i] <= img.saturation_dn, "sample %zu is %u", i, buf[i]);
    }
    return 0;
}
