/* The recorded bench. A session is recorded from the simulated bench by a test camera that
 * passes each capture through and writes it down (PGM and 16-bit PNG in turn, exposure in the
 * file's metadata, light state in index.txt); replaying it through the firmware must give the
 * live session's result exactly (same frames, same pipeline: bit-identical doubles). Then the
 * readers and the index, each refusal with what it names. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <errno.h>
#include <png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "backends.h"
#include "board.h"
#include "commands.h"
#include "measurement.h"
#include "replay/replay.h"
#include "replay/replay_internal.h"
#include "testutil.h"
#include "image_writers.h"

static char dir[64];
static char path_buf[4][600];
static const char *in_dir(int slot, const char *name)
{
    snprintf(path_buf[slot], sizeof path_buf[slot], "%s/%s", dir, name);
    return path_buf[slot];
}

static void write_text(const char *path, const char *text)
{
    FILE *fp = fopen(path, "w");
    assert_non_null(fp);
    fputs(text, fp);
    fclose(fp);
}

/* ---- writers (the test's own, independent of the readers) ---- */
static void write_pgm16(const char *path, const uint16_t *px, uint32_t w, uint32_t h,
                        uint32_t maxval, const char *comment)
{
    FILE *fp = fopen(path, "wb");
    assert_non_null(fp);
    fprintf(fp, "P5\n# %s\n%u %u\n%u\n", comment, w, h, maxval);
    for (size_t i = 0; i < (size_t)w * h; i++) {
        fputc(px[i] >> 8, fp);
        fputc(px[i] & 0xff, fp);
    }
    fclose(fp);
}


/* ---- the recorder: a camera that passes the sim camera through and writes each frame ---- */
static struct {
    const struct hal_camera *inner;
    const struct hal_light *light;
    FILE *index;
    unsigned frames;
} tee;
static uint16_t shifted[2028 * 1520];

static int tee_info(const struct hal_camera *c, struct hal_camera_info *i) { (void)c; return hal_camera_get_info(tee.inner, i); }
static int tee_configure(const struct hal_camera *c, uint32_t w, uint32_t h, hal_pixfmt f) { (void)c; return hal_camera_configure(tee.inner, w, h, f); }
static int tee_exposure(const struct hal_camera *c, uint32_t us) { (void)c; return hal_camera_set_exposure_us(tee.inner, us); }
static int tee_gain(const struct hal_camera *c, double g) { (void)c; return hal_camera_set_gain(tee.inner, g); }
static void tee_close(const struct hal_camera *c) { (void)c; hal_camera_close(tee.inner); }

static int tee_capture(const struct hal_camera *c, void *buf, size_t bytes, uint32_t timeout_ms,
                       struct hal_frame_info *info)
{
    (void)c;
    int rc = hal_camera_capture(tee.inner, buf, bytes, timeout_ms, info);
    if (rc)
        return rc;
    int on = -1;
    assert_int_equal(hal_light_get(tee.light, &on), 0);
    assert_int_equal(info->stride, info->width);
    char name[32], text[64];
    unsigned k = tee.frames++;
    const uint16_t *px = buf;
    if (k % 2 == 0) {
        snprintf(name, sizeof name, "f%02u.pgm", k);
        snprintf(text, sizeof text, "recorded, exposure %u us, light %s", info->exposure_us,
                 on ? "on" : "off");
        write_pgm16(in_dir(0, name), px, info->width, info->height, 4095, text);
    } else {
        /* a 12-bit sensor in a 16-bit PNG: samples scaled up, sBIT says 12 */
        size_t n = (size_t)info->width * info->height;
        for (size_t i = 0; i < n; i++)
            shifted[i] = (uint16_t)(px[i] << 4);
        snprintf(name, sizeof name, "f%02u.png", k);
        snprintf(text, sizeof text, "%u", info->exposure_us);
        struct png_spec sp = {16, PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE, 12, text};
        write_png(in_dir(0, name), shifted, info->width, info->height, &sp);
    }
    fprintf(tee.index, "%s %s file\n", name, on ? "on" : "off");
    return 0;
}

static const struct hal_camera_api tee_api = {tee_info, tee_configure, tee_exposure, tee_gain,
                                              tee_capture, tee_close};

static const char board_common[] =
    "sensor_width_px = 2028\nsensor_height_px = 1520\nbit_depth = 12\ndepth_mm = 50\n"
    "pixel_mm = 0.05\nexposure_us = 1000\nexposures_us = 100,20000,1000\n"
    "frames_per_exposure = 1\nanalogue_gain = 1\ncapture_timeout_ms = 5000\nbins = 128\n";

static pc_result live, replayed;

static int measure(const struct fw_board *b, const char *board_path, const char *scene,
                   int record, pc_result *out)
{
    struct fw_backend_env env = {board_path, scene, 0, 0};
    struct fw_session ses;
    char err[FW_ERR_MAX];
    int rc = fw_devices_open(b, &env, &ses, err, sizeof err);
    if (rc)
        fail_msg("%s", err);
    struct fw_devices dev = ses.dev;
    struct hal_camera recorder = {"recorder", &tee_api, NULL};
    if (record) {
        tee.inner = &ses.dev.camera;
        tee.light = &ses.dev.light;
        tee.index = fopen(in_dir(1, "index.txt"), "w");
        assert_non_null(tee.index);
        fputs("# recorded by tests/test_hw_replay.c from the simulated bench\n", tee.index);
        tee.frames = 0;
        dev.camera = recorder;
    }
    pc_settings s;
    fw_board_settings(b, &s);
    struct fw_capture_plan plan;
    fw_capture_plan_from_board(b, &plan);
    rc = fw_measure_devices(&dev, &plan, &s, NULL, out, err, sizeof err);
    if (record)
        fclose(tee.index);
    fw_devices_close(&ses);
    if (rc)
        fail_msg("%s", err);
    return rc;
}

static void test_recorded_session_replays_exactly(void **state)
{
    (void)state;
    char text[2048], err[FW_ERR_MAX];
    struct fw_board b;
    snprintf(text, sizeof text, "name = live\ncamera = sim\nlight = sim\nclock = sim\n%s",
             board_common);
    assert_int_equal(fw_board_parse(text, strlen(text), "live.conf", &b, err, sizeof err), 0);
    measure(&b, "live.conf", tu_path("tests/scenes/bench_milk_hg09.scene"), 1, &live);
    assert_int_equal(tee.frames, 6); /* 3 exposures, a dark and a frame each */

    snprintf(text, sizeof text, "name = recorded\ncamera = replay\ncamera_id = %s\nlight = record\n"
             "clock = system\nlight_log = %s/light.log\n%s", dir, dir, board_common);
    write_text(in_dir(2, "replay.conf"), text);
    assert_int_equal(fw_board_load(in_dir(2, "replay.conf"), &b, err, sizeof err), 0);
    measure(&b, in_dir(2, "replay.conf"), NULL, 0, &replayed);

    assert_int_equal(replayed.bins, live.bins);
    size_t valid = 0;
    for (uint32_t k = 0; k < live.bins; k++) {
        assert_int_equal(replayed.valid[k], live.valid[k]);
        valid += live.valid[k];
    }
    assert_true(valid > live.bins / 2);
    assert_memory_equal(replayed.theta_deg, live.theta_deg, live.bins * sizeof(double));
    assert_memory_equal(replayed.p, live.p, live.bins * sizeof(double));
    assert_memory_equal(replayed.p_err, live.p_err, live.bins * sizeof(double));

    /* the light did what the protocol asked: off and on in turn, three times on, off at the end */
    const struct hal_record_event *ev;
    size_t n = hal_record_light_events(&ev);
    assert_true(n >= 6);
    size_t ons = 0;
    for (size_t i = 0; i < n; i++) {
        ons += (size_t)ev[i].on;
        if (ev[i].on)
            assert_int_equal(ev[i + 1].on, 0); /* never the last */
        if (i)
            assert_true(ev[i].t_ns >= ev[i - 1].t_ns);
    }
    assert_int_equal(ons, 3);
    assert_int_equal(ev[0].on, 0);

    /* and through the command line, as an operator runs it */
    FILE *out = tmpfile(), *errs = tmpfile();
    char *const argv[] = {"phasecam", "run", "--board", (char *)in_dir(2, "replay.conf"), "--out",
                          (char *)in_dir(3, "out"), NULL};
    int code = fw_main(6, argv, out, errs);
    rewind(errs);
    size_t got = fread(text, 1, sizeof text - 1, errs);
    text[got] = '\0';
    fclose(out);
    fclose(errs);
    if (code != 0)
        fail_msg("exit %d: %s", code, text);
    assert_int_equal(access(in_dir(0, "out/latest/result.csv"), R_OK), 0);
    FILE *log = fopen(in_dir(0, "light.log"), "r");
    assert_non_null(log);
    got = fread(text, 1, sizeof text - 1, log);
    text[got] = '\0';
    fclose(log);
    assert_non_null(strstr(text, "# phasecam record light"));
    assert_non_null(strstr(text, " on\n"));
    assert_non_null(strstr(text, " close\n"));
}

/* A recording that disagrees with what the firmware does is refused, saying where. */
static void test_replay_checks_the_recording(void **state)
{
    (void)state;
    static uint16_t px[16];
    for (int i = 0; i < 16; i++)
        px[i] = (uint16_t)(i * 100);
    write_pgm16(in_dir(0, "small.pgm"), px, 4, 4, 4095, "exposure 1000 us");
    write_text(in_dir(1, "index.txt"), "small.pgm off file\nsmall.pgm off 1000\n");
    char text[1024], err[FW_ERR_MAX];
    snprintf(text, sizeof text, "name = t\ncamera = replay\ncamera_id = %s\nlight = record\n"
             "clock = system\nsensor_width_px = 4\nsensor_height_px = 4\nbit_depth = 12\n"
             "depth_mm = 50\npixel_mm = 0.05\nexposure_us = 1000\n", dir);
    write_text(in_dir(2, "t.conf"), text);
    FILE *out = tmpfile(), *errs = tmpfile();
    char *const argv[] = {"phasecam", "run", "--board", (char *)in_dir(2, "t.conf"), "--out",
                          (char *)in_dir(3, "o2"), NULL};
    assert_int_equal(fw_main(6, argv, out, errs), 1);
    rewind(errs);
    size_t got = fread(err, 1, sizeof err - 1, errs);
    err[got] = '\0';
    fclose(out);
    fclose(errs);
    snprintf(text, sizeof text, "replay: capture 2 is with the light on, but %s/index.txt:2 "
             "recorded it off", dir);
    assert_string_equal(hal_replay_camera_last_error(NULL), text);
    /* the operator sees the replay's reason after the firmware's */
    char want[1200];
    snprintf(want, sizeof want, "phasecam: camera 'replay': capture of the frame (light on) "
             "failed: Protocol error (-71): %s\n", text);
    assert_string_equal(err, want);

    /* the board's size against the recording's, before any capture */
    snprintf(text, sizeof text, "name = t\ncamera = replay\ncamera_id = %s\nlight = record\n"
             "clock = system\nsensor_width_px = 8\nsensor_height_px = 4\nbit_depth = 12\n"
             "depth_mm = 50\npixel_mm = 0.05\n", dir);
    struct fw_board b;
    assert_int_equal(fw_board_parse(text, strlen(text), "s.conf", &b, err, sizeof err), 0);
    struct fw_backend_env env = {"s.conf", NULL, 0, 0};
    struct fw_session ses;
    assert_int_equal(fw_devices_open(&b, &env, &ses, err, sizeof err), -EINVAL);
    snprintf(text, sizeof text, "%s/small.pgm is 4x4 but the board s.conf expects 8x4, expected "
             "sensor_width_px and sensor_height_px of the recording", dir);
    assert_string_equal(err, text);
    /* and the camera was closed again: the same open gives the same answer */
    assert_int_equal(fw_devices_open(&b, &env, &ses, err, sizeof err), -EINVAL);
    assert_string_equal(err, text);
}

static int open_index(const char *index_text, char *err, size_t n)
{
    write_text(in_dir(1, "index.txt"), index_text);
    struct hal_camera cam = {0};
    struct hal_replay_config c = {dir, NULL};
    int rc = hal_replay_camera_init(&cam, &c, err, n);
    if (rc == 0)
        hal_camera_close(&cam);
    return rc;
}

static void test_index_refusals(void **state)
{
    (void)state;
    static uint16_t px[16], wide[32];
    write_pgm16(in_dir(0, "a.pgm"), px, 4, 4, 4095, "no metadata here");
    write_pgm16(in_dir(0, "w.pgm"), wide, 8, 4, 4095, "exposure 5 us");
    write_text(in_dir(0, "junk.bin"), "this is not an image at all");
    char err[1024], want[1024];
    struct {
        const char *index;
        int rc;
        const char *msg; /* after "DIR/index.txt" */
    } cases[] = {
        {"a.pgm on 1000\n# fine\n\na.pgm maybe 1000\n", -EINVAL, ":4: light 'maybe', expected on or off"},
        {"a.pgm on 0\n", -EINVAL, ":1: exposure '0', expected whole microseconds 1 to 60000000 or 'file'"},
        {"a.pgm on 10x\n", -EINVAL, ":1: exposure '10x', expected whole microseconds 1 to 60000000 or 'file'"},
        {"a.pgm on 100 0.5\n", -EINVAL, ":1: gain '0.5', expected a number 1 to 64"},
        {"a.pgm on\n", -EINVAL, ":1: 2 field(s), expected FILE LIGHT EXPOSURE_US [GAIN]"},
        {"a.pgm on 1 1 1\n", -EINVAL, ":1: more than 4 fields, expected FILE LIGHT EXPOSURE_US [GAIN]"},
        {"# only a comment\n", -EINVAL, ": no frames, expected lines FILE LIGHT EXPOSURE_US [GAIN]"},
        {"a.pgm on file\n", -EINVAL, NULL},
        {"a.pgm off 10\nw.pgm on file\n", -EINVAL, NULL},
        {"gone.pgm on 10\n", -ENOENT, NULL},
        {"junk.bin on 10\n", -EIO, NULL}, /* LibRaw reads past its end: an I/O error */
        /* FILE stays inside the recording's folder */
        {"a.pgm on 10\n/tmp/a.pgm off 10\n", -EINVAL, ":2: file '/tmp/a.pgm' is an absolute path, "
         "expected one relative to the recording's folder"},
        {"../a.pgm on 10\n", -EINVAL, ":1: file '../a.pgm' has a '..' component, expected a path "
         "inside the recording's folder"},
        {"sub/../../a.pgm on 10\n", -EINVAL, ":1: file 'sub/../../a.pgm' has a '..' component, "
         "expected a path inside the recording's folder"},
        {"sub/.. on 10\n", -EINVAL, ":1: file 'sub/..' has a '..' component, expected a path "
         "inside the recording's folder"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        int rc = open_index(cases[i].index, err, sizeof err);
        if (rc != cases[i].rc)
            fail_msg("case %zu: rc %d, expected %d (%s)", i, rc, cases[i].rc, err);
        if (cases[i].msg) {
            snprintf(want, sizeof want, "%s/index.txt%s", dir, cases[i].msg);
            assert_string_equal(err, want);
        }
    }
    snprintf(want, sizeof want, "%s/index.txt:1: exposure 'file' but the PGM file %s/a.pgm states "
             "none, expected a number of microseconds", dir, dir);
    open_index("a.pgm on file\n", err, sizeof err);
    assert_string_equal(err, want);
    open_index("a.pgm off 10\nw.pgm on file\n", err, sizeof err);
    snprintf(want, sizeof want, "%s/index.txt:2: %s/w.pgm is 8x4 but %s/a.pgm is 4x4, expected one size",
             dir, dir, dir);
    assert_string_equal(err, want);
    open_index("gone.pgm on 10\n", err, sizeof err);
    snprintf(want, sizeof want, "%s/index.txt:1: %s/gone.pgm: cannot open: No such file or directory",
             dir, dir);
    assert_string_equal(err, want);
    /* eight bytes that are neither PGM nor PNG go to LibRaw, which says what it thinks */
    open_index("junk.bin on 10\n", err, sizeof err);
    assert_non_null(strstr(err, "junk.bin: cannot open: "));
    assert_non_null(strstr(err, "expected a camera raw file LibRaw reads"));
    /* what only looks like climbing out is inside */
    write_pgm16(in_dir(0, "..a.pgm"), px, 4, 4, 4095, "no metadata here");
    if (open_index("./a.pgm on 10\n..a.pgm off 10\n.//a.pgm on 10\n", err, sizeof err))
        fail_msg("./a.pgm, ..a.pgm and .//a.pgm refused: %s", err);
    /* no index at all */
    unlink(in_dir(1, "index.txt"));
    struct hal_camera cam = {0};
    struct hal_replay_config c = {dir, NULL};
    assert_int_equal(hal_replay_camera_init(&cam, &c, err, sizeof err), -ENOENT);
    assert_non_null(strstr(err, "index.txt: cannot open: No such file or directory, expected the "
                                "index of a recording"));
}

static void test_pgm_reader_is_strict(void **state)
{
    (void)state;
    static uint16_t buf[64];
    struct rp_image img;
    char err[512];
    const char *p = in_dir(0, "t.pgm");
    /* 8-bit: widened in place; the exposure comment is read */
    write_text(p, "P5\n# phasecam simulate: exposure 250 us, light on\n3 2\n200\n\x01\x02\x03\x04\x05\xc8");
    assert_int_equal(rp_pgm_read(p, buf, 64, &img, err, sizeof err), 0);
    assert_int_equal(img.width, 3);
    assert_int_equal(img.height, 2);
    assert_true(img.has_exposure);
    assert_int_equal(img.exposure_us, 250);
    assert_true(img.saturation_dn == 200.0);
    assert_int_equal(buf[0], 1);
    assert_int_equal(buf[5], 200);
    struct {
        const char *bytes;
        size_t len;
        int rc;
        const char *msg;
    } bad[] = {
        {"P5 2 1 200\n\x01\xc9", 13, -EINVAL, "sample 201 at (1, 0) is above maxval 200"},
        {"P5 2 1 200\n\x01\x02\x03", 14, -EINVAL, "bytes after the 2x1 raster, expected one image"},
        {"P5 2 1 200\n\x01", 12, -EINVAL, "raster shorter than 2x1 samples of 1 byte(s)"},
        {"P5 2 1 200#\n\x01\x02", 14, -EINVAL, "bad PGM header"},
        {"P5 0 1 200\n", 11, -EINVAL, "bad PGM header"},
        {"P2 2 1 200\n1 2", 14, -EINVAL, "not a binary PGM, expected the magic 'P5'"},
        {"P5 9 9 255\n", 11, -E2BIG, "9x9 is larger than the frame buffer (64 samples)"},
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        FILE *fp = fopen(p, "wb");
        fwrite(bad[i].bytes, 1, bad[i].len, fp);
        fclose(fp);
        int rc = rp_pgm_read(p, buf, 64, &img, err, sizeof err);
        if (rc != bad[i].rc || !strstr(err, bad[i].msg))
            fail_msg("case %zu: rc %d, '%s'", i, rc, err);
    }
}

static void test_png_reader(void **state)
{
    (void)state;
    static uint16_t px[12], buf[64];
    for (int i = 0; i < 12; i++)
        px[i] = (uint16_t)(i * 341u); /* up to 3751, 12 bit */
    static uint16_t up[12];
    for (int i = 0; i < 12; i++)
        up[i] = (uint16_t)(px[i] << 4);
    struct rp_image img;
    char err[512];
    assert_int_equal(rp_png_arena_init(), 0);
    const char *p = in_dir(0, "t.png");
    struct png_spec sp = {16, PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE, 12, "4321"};
    write_png(p, up, 4, 3, &sp);
    assert_int_equal(rp_png_read(p, buf, 64, &img, err, sizeof err), 0);
    assert_int_equal(img.width, 4);
    assert_int_equal(img.height, 3);
    assert_true(img.saturation_dn == 4095.0);
    assert_true(img.has_exposure);
    assert_int_equal(img.exposure_us, 4321);
    assert_memory_equal(buf, px, sizeof px);
    /* 8-bit, no sBIT, no metadata */
    struct png_spec s8 = {8, PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE, 0, NULL};
    static uint16_t small[12];
    for (int i = 0; i < 12; i++)
        small[i] = (uint16_t)(i * 20);
    write_png(p, small, 4, 3, &s8);
    assert_int_equal(rp_png_read(p, buf, 64, &img, err, sizeof err), 0);
    assert_false(img.has_exposure);
    assert_true(img.saturation_dn == 255.0);
    assert_memory_equal(buf, small, sizeof small);
    /* refusals */
    struct png_spec rgb = {16, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, 0, NULL};
    write_png(p, up, 4, 3, &rgb);
    assert_int_equal(rp_png_read(p, buf, 64, &img, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "PNG colour type 2, 16 bits, expected 8- or 16-bit greyscale"));
    struct png_spec il = {16, PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_ADAM7, 0, NULL};
    write_png(p, up, 4, 3, &il);
    assert_int_equal(rp_png_read(p, buf, 64, &img, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "interlaced PNG, expected a non-interlaced one"));
    struct png_spec badexp = {16, PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE, 0, "12ms"};
    write_png(p, up, 4, 3, &badexp);
    assert_int_equal(rp_png_read(p, buf, 64, &img, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "tEXt exposure_us '12ms'"));
    /* a truncated file: libpng's own words, through the arena's longjmp path */
    write_png(p, up, 4, 3, &sp);
    assert_int_equal(truncate(p, 60), 0);
    assert_int_equal(rp_png_read(p, buf, 64, &img, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "not a readable PNG: "));
    rp_png_arena_free();
}


/* LibRaw reads the DNG's mosaic as it is: the samples written, the white level as saturation,
 * the black level, the shutter time as exposure; then a recording of raw files replays. */
static void test_raw_reader(void **state)
{
    (void)state;
    enum { W = 32, H = 24 }; /* LibRaw refuses images under 22 pixels a side */
    static uint16_t px[W * H], buf[W * H];
    for (size_t i = 0; i < W * H; i++)
        px[i] = (uint16_t)(64u + (i * 37u) % 4000u);
    const char *p = in_dir(0, "IMG_0001.dng");
    write_dng(p, px, W, H, 250, 64, 4095);
    char err[512], want[700];
    assert_int_equal(rp_raw_init(err, sizeof err), 0);
    struct rp_image img;
    assert_int_equal(rp_raw_read(p, NULL, 0, &img, err, sizeof err), 0);
    assert_int_equal(img.width, W);
    assert_int_equal(img.height, H);
    assert_true(img.has_exposure);
    assert_int_equal(img.exposure_us, 4000); /* 1/250 s */
    assert_true(img.saturation_dn == 4095.0);
    assert_int_equal(rp_raw_read(p, buf, W * H, &img, err, sizeof err), 0);
    assert_memory_equal(buf, px, sizeof px);
    assert_true(img.black_level_dn == 64.0);
    assert_int_equal(img.cfa, HAL_CFA_RGGB); /* the DNG's CFAPattern 0 1 1 2 */
    /* too small a buffer: refused before unpacking */
    assert_int_equal(rp_raw_read(p, buf, W * H - 1, &img, err, sizeof err), -E2BIG);
    assert_non_null(strstr(err, "32x24 is larger than the frame buffer (767 samples)"));
    write_dng(in_dir(1, "short.dng"), px, W, H, 250, 64, 4095);
    assert_int_equal(truncate(in_dir(1, "short.dng"), 400), 0);
    /* a truncated raster: LibRaw would zero-fill the rest; the reader refuses the file */
    assert_int_equal(rp_raw_read(in_dir(1, "short.dng"), buf, W * H, &img, err, sizeof err),
                     -EINVAL);
    snprintf(want, sizeof want, "%s: the raw data ends early, expected a whole camera raw file",
             in_dir(1, "short.dng"));
    assert_string_equal(err, want);
    /* and the good file still reads after it (the handle is recycled) */
    assert_int_equal(rp_raw_read(p, buf, W * H, &img, err, sizeof err), 0);
    assert_memory_equal(buf, px, sizeof px);
    rp_raw_free();

    /* a recorded session of raw files, exposure from the files, through the replay camera */
    write_dng(in_dir(1, "IMG_0002.dng"), px, W, H, 1000, 64, 4095);
    write_text(in_dir(2, "index.txt"), "IMG_0001.dng off file\nIMG_0002.dng on file 2\n");
    struct hal_camera cam = {0};
    struct hal_replay_config c = {dir, NULL};
    assert_int_equal(hal_replay_camera_init(&cam, &c, err, sizeof err), 0);
    struct hal_camera_info ci;
    assert_int_equal(hal_camera_get_info(&cam, &ci), 0);
    assert_int_equal(ci.bit_depth, 12);
    assert_int_equal(hal_camera_configure(&cam, W, H, HAL_PIXFMT_MONO16), 0);
    struct hal_frame_info fi;
    assert_int_equal(hal_camera_set_exposure_us(&cam, 4000), 0);
    assert_int_equal(hal_camera_capture(&cam, buf, sizeof buf, 1000, &fi), 0);
    assert_int_equal(fi.exposure_us, 4000);
    assert_true(fi.black_level_dn == 64.0);
    assert_true(fi.saturation_dn == 4095.0);
    assert_int_equal(fi.cfa, HAL_CFA_RGGB);
    assert_memory_equal(buf, px, sizeof px);
    /* the second is at 1 ms: asked 4 ms, the recording says where it differs */
    assert_int_equal(hal_camera_capture(&cam, buf, sizeof buf, 1000, &fi), -EPROTO);
    snprintf(err, sizeof err, "replay: capture 2 asks exposure 4000 us, but %s/index.txt:2 "
             "recorded 1000 us", dir);
    assert_string_equal(hal_replay_camera_last_error(&cam), err);
    assert_int_equal(hal_camera_set_exposure_us(&cam, 1000), 0);
    assert_int_equal(hal_camera_capture(&cam, buf, sizeof buf, 1000, &fi), 0);
    assert_true(fi.analogue_gain == 2.0);
    hal_camera_close(&cam);
}

/* The recording light: every call kept with the clock's time, forced off on close, its log
 * file refused with the reason when it cannot be written. */
static void test_record_light(void **state)
{
    (void)state;
    struct hal_clock clk = {0};
    assert_int_equal(hal_system_clock_init(&clk), 0);
    struct hal_light light = {0};
    char err[600], log[600];
    snprintf(log, sizeof log, "%s/no/such/dir/light.log", dir);
    struct hal_record_config c = {&clk, log};
    assert_int_equal(hal_record_light_init(&light, &c, err, sizeof err), -ENOENT);
    char want[700];
    snprintf(want, sizeof want, "record light: cannot write the log %s: No such file or directory",
             log);
    assert_string_equal(err, want);
    assert_null(light.api);
    snprintf(log, sizeof log, "%s/light2.log", dir);
    c.log_path = log;
    assert_int_equal(hal_record_light_init(&light, &c, err, sizeof err), 0);
    struct hal_light second = {0};
    assert_int_equal(hal_record_light_init(&second, &c, err, sizeof err), -EBUSY);
    assert_int_equal(hal_light_set(&light, 1), 0);
    int on = 0;
    assert_int_equal(hal_light_get(&light, &on), 0);
    assert_int_equal(on, 1);
    hal_light_close(&light); /* left on: switched off first */
    const struct hal_record_event *ev;
    assert_int_equal(hal_record_light_events(&ev), 2);
    assert_int_equal(ev[0].on, 1);
    assert_int_equal(ev[1].on, 0);
    assert_true(ev[0].t_ns > 0 && ev[1].t_ns >= ev[0].t_ns);
    char text[512];
    FILE *fp = fopen(log, "r");
    assert_non_null(fp);
    size_t got = fread(text, 1, sizeof text - 1, fp);
    text[got] = '\0';
    fclose(fp);
    unsigned long long t1, t2, t3;
    char w1[8], w2[8], w3[8];
    const char *body = strchr(text, '\n');
    assert_non_null(body);
    assert_int_equal(sscanf(body + 1, "%llu %7s %llu %7s %llu %7s", &t1, w1, &t2, w2, &t3, w3), 6);
    assert_string_equal(w1, "on");
    assert_string_equal(w2, "off");
    assert_string_equal(w3, "close");
    assert_true(t1 == ev[0].t_ns && t2 == ev[1].t_ns && t3 >= t2);
    assert_int_equal(hal_light_set(&light, 1), -ENODEV); /* closed */
}

static int setup(void **state)
{
    (void)state;
    return tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-replay-XXXXXX");
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_recorded_session_replays_exactly),
        cmocka_unit_test(test_replay_checks_the_recording),
        cmocka_unit_test(test_index_refusals),
        cmocka_unit_test(test_pgm_reader_is_strict),
        cmocka_unit_test(test_png_reader),
        cmocka_unit_test(test_raw_reader),
        cmocka_unit_test(test_record_light),
    };
    return cmocka_run_group_tests_name("hw_replay", tests, setup, teardown);
}
