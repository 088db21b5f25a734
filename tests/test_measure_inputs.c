/* The inputs a user has: phasecam measure on the same frames as PGM, 16-bit PNG and DNG gives
 * the same result to the byte; a JPEG and other files are refused saying why and what to give. */
#include <errno.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <cmocka.h>

#include "image_writers.h"
#include "pgm.h"
#include "replay/replay.h"
#include "testutil.h"

static char err[1024];
static char dir[64];
static char text[1 << 20], other[1 << 20];

static const char *tmp_path(const char *name)
{
    static char p[16][300];
    static int k;
    k = (k + 1) % 16;
    snprintf(p[k], sizeof p[k], "%s/%s", dir, name);
    return p[k];
}

/* A halo about (101.3, 79.6) on a 12-bit sensor with a saturated spot, and its dark. */
enum { W = 200, H = 160, MAXVAL = 4095 };
static uint16_t frame[W * H], dark[W * H];

static void make_pair(void)
{
    uint32_t x = 11;
    for (int j = 0; j < H; j++)
        for (int i = 0; i < W; i++) {
            double r = hypot(i + 0.5 - 101.3, j + 0.5 - 79.6);
            x = x * 1664525u + 1013904223u;
            double nz = ((x >> 16) % 9) - 4.0;
            double v = r < 5.0 ? MAXVAL : 3000.0 * exp(-r / 25.0) / (1.0 + r / 10.0);
            dark[j * W + i] = (uint16_t)(64 + nz);
            double s = 64 + v + nz;
            frame[j * W + i] = (uint16_t)(s > MAXVAL ? MAXVAL : s);
        }
}

static int measure(const char *f, const char *d, const char *csv)
{
    const char *out = tmp_path("out.txt");
    int rc = tu_sh("'%s' measure --frame '%s' --dark '%s' --depth-mm 50 --pixel-mm 0.05 --bins 48 "
                   "--csv '%s' >'%s' 2>&1", tu_phasecam(), f, d, csv, out);
    tu_slurp(out, text, sizeof text);
    return rc;
}

static void test_png_and_dng_measure_as_pgm(void **state)
{
    (void)state;
    make_pair();
    char e[512];
    assert_int_equal(fw_pgm_write(tmp_path("f.pgm"), frame, W, H, W, MAXVAL, NULL, e, sizeof e), 0);
    assert_int_equal(fw_pgm_write(tmp_path("d.pgm"), dark, W, H, W, MAXVAL, NULL, e, sizeof e), 0);
    /* 12 significant bits in 16 (sBIT 12, samples shifted up as cameras store them) */
    static uint16_t up_f[W * H], up_d[W * H];
    for (size_t i = 0; i < W * H; i++) {
        up_f[i] = (uint16_t)(frame[i] << 4);
        up_d[i] = (uint16_t)(dark[i] << 4);
    }
    struct png_spec sp = {16, PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE, 12, NULL};
    write_png(tmp_path("f.png"), up_f, W, H, &sp);
    write_png(tmp_path("d.png"), up_d, W, H, &sp);
    /* a monochrome sensor's DNG: a Bayer one would be measured per channel (its CFA pattern) */
    dng_mono = 1;
    write_dng(tmp_path("f.dng"), frame, W, H, 100, 64, MAXVAL);
    write_dng(tmp_path("d.dng"), dark, W, H, 100, 64, MAXVAL);
    dng_mono = 0;

    int rc = measure(tmp_path("f.pgm"), tmp_path("d.pgm"), tmp_path("pgm.csv"));
    if (rc)
        fail_msg("PGM: exit %d: %s", rc, text);
    assert_non_null(strstr(text, "HG fit: g = "));
    tu_slurp(tmp_path("pgm.csv"), other, sizeof other);
    const char *kinds[2][3] = {{"f.png", "d.png", "png.csv"}, {"f.dng", "d.dng", "dng.csv"}};
    for (int k = 0; k < 2; k++) {
        rc = measure(tmp_path(kinds[k][0]), tmp_path(kinds[k][1]), tmp_path(kinds[k][2]));
        if (rc)
            fail_msg("%s: exit %d: %s", kinds[k][0], rc, text);
        tu_slurp(tmp_path(kinds[k][2]), text, sizeof text);
        if (strcmp(text, other))
            fail_msg("%s measures otherwise than the PGM", kinds[k][0]);
    }
    /* a PNG frame with a PGM dark of the same size and saturation: one measurement */
    rc = measure(tmp_path("f.png"), tmp_path("d.pgm"), tmp_path("mix.csv"));
    if (rc)
        fail_msg("PNG with PGM dark: exit %d: %s", rc, text);
    /* an 8-bit PNG dark beside a 12-bit frame: refused, sizes and saturations named */
    static uint16_t small[W * H];
    for (size_t i = 0; i < W * H; i++)
        small[i] = (uint16_t)(dark[i] >> 4);
    struct png_spec s8 = {8, PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE, 0, NULL};
    write_png(tmp_path("d8.png"), small, W, H, &s8);
    assert_int_equal(measure(tmp_path("f.pgm"), tmp_path("d8.png"), tmp_path("x.csv")), 2);
    assert_non_null(strstr(text, "d8.png is 200x160 maxval 255 but"));
}

static void test_jpeg_and_others_refused(void **state)
{
    (void)state;
    make_pair();
    char e[512];
    assert_int_equal(fw_pgm_write(tmp_path("d.pgm"), dark, W, H, W, MAXVAL, NULL, e, sizeof e), 0);
    static const unsigned char jpeg[] = {0xff, 0xd8, 0xff, 0xe0, 0, 16, 'J', 'F', 'I', 'F', 0, 1, 1};
    const char *j = tu_write_file(dir, "IMG_1.jpg", jpeg, sizeof jpeg);
    assert_int_equal(measure(j, tmp_path("d.pgm"), tmp_path("x.csv")), 2);
    const char *want[] = {"IMG_1.jpg is a JPEG", "not proportional to the light",
                          "expected a binary PGM (P5), a 16-bit greyscale PNG", "(DNG)"};
    for (size_t i = 0; i < sizeof want / sizeof want[0]; i++)
        if (!strstr(text, want[i]))
            fail_msg("JPEG message lacks '%s': %s", want[i], text);
    const char *p2 = tu_write_file(dir, "plain.pgm", "P2 1 1 255\n1\n", 13);
    assert_int_equal(measure(p2, tmp_path("d.pgm"), tmp_path("x.csv")), 2);
    assert_non_null(strstr(text, "plain.pgm is a Netpbm P2 file, expected a binary PGM (P5)"));
    const char *txt = tu_write_file(dir, "notes.txt", "hello, this is no image at all\n", 31);
    assert_int_equal(measure(txt, tmp_path("d.pgm"), tmp_path("x.csv")), 2);
    assert_non_null(strstr(text, "notes.txt is neither a PGM (P5) nor a PNG, and as a camera raw file:"));
    const char *tiny = tu_write_file(dir, "tiny", "P", 1);
    assert_int_equal(measure(tiny, tmp_path("d.pgm"), tmp_path("x.csv")), 2);
    assert_non_null(strstr(text, "tiny: 1 bytes long, expected a binary PGM"));
    enum hal_image_format f;
    assert_int_equal(hal_image_sniff(tmp_path("missing.png"), &f, err, sizeof err), -ENOENT);
    assert_non_null(strstr(err, "missing.png: cannot open"));
}

static int setup(void **state)
{
    (void)state;
    return tu_mkdtemp(dir, sizeof dir, "/tmp/test_measure_inputs.XXXXXX");
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_png_and_dng_measure_as_pgm),
        cmocka_unit_test(test_jpeg_and_others_refused),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
