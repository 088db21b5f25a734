/* The replay camera's PNG reader (hal/replay/replay_png.c, libpng from its arena). */
#include "fuzz/fuzz.h"
#include "replay/replay_internal.h"

#define CAP_SAMPLES (1u << 20)

FUZZ_TARGET(png)
{
    static uint16_t buf[CAP_SAMPLES];
    /* made once; the replay camera harness frees it at each close (both run in one process in
     * tests/test_fuzz_corpus.c) */
    FUZZ_CHECK(rp_png_arena_init() == 0, "no arena");
    const char *path = fuzz_write_file("frame.png", data, size);
    if (!path)
        return 0;
    struct rp_image head, img;
    char err[512] = "";
    int rc = rp_png_read(path, NULL, 0, &head, err, sizeof err);
    FUZZ_CHECK_REFUSAL(rc, err);
    err[0] = '\0';
    rc = rp_png_read(path, buf, CAP_SAMPLES, &img, err, sizeof err);
    FUZZ_CHECK_REFUSAL(rc, err);
    if (rc == 0) {
        size_t n = (size_t)img.width * img.height;
        FUZZ_CHECK(n >= 1 && n <= CAP_SAMPLES, "%ux%u", img.width, img.height);
        FUZZ_CHECK(img.width == head.width && img.height == head.height, "header %ux%u, image %ux%u",
                   head.width, head.height, img.width, img.height);
        for (size_t i = 0; i < n; i++)
            FUZZ_CHECK(buf[i] <= img.saturation_dn, "sample %zu is %u, saturation %g", i, buf[i],
                       img.saturation_dn);
        FUZZ_CHECK(!img.has_gain || (img.gain >= 1 && img.gain <= 64), "gain %g", img.gain);
    }
    return 0;
}
