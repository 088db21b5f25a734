/* The libcamera backend as far as a machine without a camera allows: the raw unpacking against
 * golden bytes (packed by an independent Python packer that follows the MIPI CSI-2 RAW10/RAW12
 * layouts: high 8 bits per sample, then a byte of low bits); the format, controls and limits
 * decisions on what a Raspberry Pi reports (sources named below); and the real no-camera path of
 * the installed libcamera, alone and through the whole firmware. Exact integer comparisons. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <errno.h>
#include <glob.h>
#include <stdio.h>
#include <string.h>
#include "commands.h"
#include "board.h"
#include "libcamera/lc_camera.h"
#include "libcamera/lc_format.h"
#include "libcamera/lc_unpack.h"
#include "testutil.h"

/* random.seed(6); 7 ten-bit and 5 twelve-bit samples, the last group padded with zeros */
static const uint16_t s10[7] = {165, 993, 535, 75, 0, 298, 963};
static const uint8_t p10[10] = {0x29, 0xf8, 0x85, 0x12, 0xf5, 0x00, 0x4a, 0xf0, 0x00, 0x38};
static const uint16_t s12[5] = {3056, 2616, 179, 2233, 4004};
static const uint8_t p12[9] = {0xbf, 0xa3, 0x80, 0x0b, 0x8b, 0x93, 0xfa, 0x00, 0x04};

static void test_csi2p10_golden(void **state)
{
    (void)state;
    struct lc_layout l = {LC_PACK_CSI2P10, 10};
    assert_int_equal(lc_row_bytes(&l, 7), 10);
    assert_int_equal(lc_row_bytes(&l, 8), 10);
    assert_int_equal(lc_row_bytes(&l, 4056), 5070);
    /* two rows, 12 bytes apart (2 bytes of padding), into rows 9 samples apart */
    uint8_t src[24] = {0};
    memcpy(src, p10, sizeof p10);
    memcpy(src + 12, p10, sizeof p10);
    uint16_t dst[18];
    memset(dst, 0xee, sizeof dst);
    assert_int_equal(lc_unpack_frame(&l, src, 22, 12, 7, 2, dst, 18, 9), 0);
    for (int y = 0; y < 2; y++)
        for (int x = 0; x < 7; x++)
            assert_int_equal(dst[y * 9 + x], s10[x]);
    assert_int_equal(dst[7], 0xeeee); /* the destination's padding is left alone */
    /* the extreme values: all ones, all zeros */
    const uint8_t ones[5] = {0xff, 0xff, 0xff, 0xff, 0xff}, zeros[5] = {0};
    uint16_t row[4];
    lc_unpack_row(&l, ones, row, 4);
    for (int x = 0; x < 4; x++)
        assert_int_equal(row[x], 1023);
    lc_unpack_row(&l, zeros, row, 4);
    for (int x = 0; x < 4; x++)
        assert_int_equal(row[x], 0);
}

static void test_csi2p12_golden(void **state)
{
    (void)state;
    struct lc_layout l = {LC_PACK_CSI2P12, 12};
    assert_int_equal(lc_row_bytes(&l, 5), 9);
    assert_int_equal(lc_row_bytes(&l, 4056), 6084);
    uint16_t dst[5];
    assert_int_equal(lc_unpack_frame(&l, p12, sizeof p12, 9, 5, 1, dst, 5, 5), 0);
    for (int x = 0; x < 5; x++)
        assert_int_equal(dst[x], s12[x]);
    /* 0xABC, 0x123: the nibbles land in the shared third byte low-first */
    const uint8_t g[3] = {0xab, 0x12, 0x3c};
    lc_unpack_row(&l, g, dst, 2);
    assert_int_equal(dst[0], 0xabc);
    assert_int_equal(dst[1], 0x123);
}

static void test_unpacked_containers(void **state)
{
    (void)state;
    /* little-endian, value in the low bits: stray high bits are masked off */
    const uint8_t le[6] = {0x34, 0x12, 0xff, 0x0f, 0x00, 0xf0};
    uint16_t dst[3];
    struct lc_layout l12 = {LC_PACK_U16LE, 12};
    assert_int_equal(lc_unpack_frame(&l12, le, 6, 6, 3, 1, dst, 3, 3), 0);
    assert_int_equal(dst[0], 0x234);
    assert_int_equal(dst[1], 0xfff);
    assert_int_equal(dst[2], 0x000);
    /* a 16-bit container with a 12-bit sensor's bits at the top */
    struct lc_layout msb = {LC_PACK_U16LE_MSB, 12};
    const uint8_t hi[4] = {0xf0, 0xff, 0x10, 0x00};
    assert_int_equal(lc_unpack_frame(&msb, hi, 4, 4, 2, 1, dst, 3, 2), 0);
    assert_int_equal(dst[0], 0xfff);
    assert_int_equal(dst[1], 0x001);
    struct lc_layout full = {LC_PACK_U16LE_MSB, 16};
    lc_unpack_row(&full, hi, dst, 2);
    assert_int_equal(dst[0], 0xfff0);
    struct lc_layout u8 = {LC_PACK_U8, 8};
    const uint8_t b[3] = {0, 128, 255};
    lc_unpack_row(&u8, b, dst, 3);
    assert_int_equal(dst[1], 128);
    assert_int_equal(dst[2], 255);
}

static void test_unpack_refuses(void **state)
{
    (void)state;
    uint16_t dst[16];
    uint8_t src[64] = {0};
    struct lc_layout l = {LC_PACK_CSI2P10, 10};
    assert_int_equal(lc_unpack_frame(&l, src, 64, 9, 8, 2, dst, 16, 8), -EINVAL);  /* stride < row */
    assert_int_equal(lc_unpack_frame(&l, src, 19, 10, 8, 2, dst, 16, 8), -ENOSPC); /* src short */
    assert_int_equal(lc_unpack_frame(&l, src, 64, 10, 8, 2, dst, 15, 8), -ENOSPC); /* dst short */
    assert_int_equal(lc_unpack_frame(&l, src, 64, 10, 8, 2, dst, 16, 7), -EINVAL); /* dst stride */
    assert_int_equal(lc_unpack_frame(&l, NULL, 64, 10, 8, 2, dst, 16, 8), -EINVAL);
    struct lc_layout bad = {LC_PACK_CSI2P10, 12};
    assert_int_equal(lc_row_bytes(&bad, 8), 0);
    assert_int_equal(lc_unpack_frame(&bad, src, 64, 10, 8, 1, dst, 16, 8), -EINVAL);
    struct lc_layout deep = {LC_PACK_U16LE, 17};
    assert_int_equal(lc_row_bytes(&deep, 8), 0);
}

/* The raw format the backend picks: the IMX477 through the Pi 4's unicam offers its 12-bit mode
 * packed (SRGGB12_CSI2P) and unpacked (SRGGB12), 10- and 8-bit modes besides; a 16-bit container
 * (SRGGB16, the Pi 5's) serves any depth with the bits at the top. */
static void test_layout_rank(void **state)
{
    (void)state;
    const struct lc_layout u12 = {LC_PACK_U16LE, 12}, p12 = {LC_PACK_CSI2P12, 12},
                           p10 = {LC_PACK_CSI2P10, 10}, u8 = {LC_PACK_U8, 8},
                           c16 = {LC_PACK_U16LE_MSB, 16};
    assert_int_equal(lc_layout_rank(&u12, 12, 1), 0);  /* unpacked first: a plain copy */
    assert_int_equal(lc_layout_rank(&p12, 12, 1), 1);
    assert_int_equal(lc_layout_rank(&c16, 12, 1), 2);
    assert_int_equal(lc_layout_rank(&p10, 12, 1), -1); /* another depth: never */
    assert_int_equal(lc_layout_rank(&u8, 12, 1), -1);
    assert_int_equal(lc_layout_rank(&p10, 10, 1), 1);
    assert_int_equal(lc_layout_rank(&c16, 16, 1), 0);
    /* a format that lists the size beats every one that does not */
    assert_true(lc_layout_rank(&c16, 12, 1) < lc_layout_rank(&u12, 12, 0));
    assert_int_equal(lc_layout_rank(&u12, 12, 0), 10);
    assert_int_equal(lc_layout_rank(&u12, 7, 1), -1);
    assert_int_equal(lc_layout_rank(NULL, 12, 1), -1);
}


/* ---- format, controls and limits on what a Raspberry Pi reports (lc_format.c) ----
 * Sources (the Raspberry Pi fork of libcamera at v0.5.2+rpt20250903 unless said, the Raspberry
 * Pi kernel, rpicam-apps):
 * - the Raw role offers the sensor's codes CSI-2 packed, in its no-flip order
 *   (src/libcamera/pipeline/rpi/common/pipeline_base.cpp, generateConfiguration, Raw role;
 *   drivers/media/i2c/imx477.c codes[]: SRGGB12 at 4056x3040, 2028x1520, 2028x1080, SRGGB10 at
 *   1332x990); Debian 12's v0.0.3 raspberrypi.cpp does the same;
 * - validate() turns the order to BGGR for the HQ camera (its overlay imx477_378.dtsi says
 *   rotation = <180>; pipeline_base.cpp RPiCameraConfiguration::validate, the sensor's flips
 *   carry V4L2_CTRL_FLAG_MODIFY_LAYOUT) and returns Adjusted;
 * - a Pi 4 (pipeline/rpi/vc4/vc4.cpp) keeps an unpacked request unpacked, 12 bits in 16 at the
 *   bottom; a Pi 5 (pipeline/rpi/pisp/pisp.cpp, PiSPCameraData::platformValidate) turns CSI-2
 *   packed into BGGR_PISP_COMP1 and anything else into 16-bit (SBGGR16, bits at the top);
 *   rpicam-apps (core/rpicam_app.cpp, mode_to_pixel_format, sensorConfig) asks unpacked with
 *   the sensor mode pinned, for uncompressed raw. */
static const char *const kPiRawOffered[] = {"SRGGB12_CSI2P", "SRGGB10_CSI2P"};

static void test_pi_raw_request(void **state)
{
    (void)state;
    char pick[32], why[320];
    int bayer = -1;
    /* the HQ camera at 12 bits: the unpacked twin of the packed mode */
    assert_int_equal(lc_format_request(kPiRawOffered, 2, 12, pick, sizeof pick, &bayer, why,
                                       sizeof why), 0);
    assert_string_equal(pick, "SRGGB12");
    assert_int_equal(bayer, 1);
    assert_int_equal(lc_format_request(kPiRawOffered, 2, 10, pick, sizeof pick, &bayer, why,
                                       sizeof why), 0);
    assert_string_equal(pick, "SRGGB10");
    /* no 8-bit mode */
    assert_int_equal(lc_format_request(kPiRawOffered, 2, 8, pick, sizeof pick, &bayer, why,
                                       sizeof why), -ENOTSUP);
    assert_string_equal(why, "offers no raw format this backend unpacks at 8 bits; it offers: "
                             "SRGGB12_CSI2P, SRGGB10_CSI2P");
    /* a camera that offers its depth unpacked already, or only a 16-bit container */
    const char *const unpacked[] = {"SGRBG10", "SGRBG12"}, *const c16[] = {"SBGGR16"};
    assert_int_equal(lc_format_request(unpacked, 2, 12, pick, sizeof pick, &bayer, why, sizeof why), 0);
    assert_string_equal(pick, "SGRBG12");
    assert_int_equal(lc_format_request(c16, 1, 12, pick, sizeof pick, &bayer, why, sizeof why), 0);
    assert_string_equal(pick, "SBGGR16");
    /* mono: packed becomes its unpacked twin too, and no sensor mode is pinned */
    const char *const mono[] = {"R10_CSI2P", "R8"};
    assert_int_equal(lc_format_request(mono, 2, 10, pick, sizeof pick, &bayer, why, sizeof why), 0);
    assert_string_equal(pick, "R10");
    assert_int_equal(bayer, 0);
    /* libcamera 0.4's virtual camera: processed formats only */
    const char *const virt[] = {"NV12"};
    assert_int_equal(lc_format_request(virt, 1, 12, pick, sizeof pick, &bayer, why, sizeof why),
                     -ENOTSUP);
    assert_string_equal(why, "offers no raw format this backend unpacks at 12 bits; it offers: NV12");
    assert_int_equal(lc_format_request(NULL, 0, 12, pick, sizeof pick, &bayer, why, sizeof why),
                     -ENOTSUP);
    assert_string_equal(why, "offers no raw format this backend unpacks at 12 bits; it offers: none");
}

static void test_pi_returned_formats(void **state)
{
    (void)state;
    const char *cam = "/base/axi/pcie@120000/rp1/i2c@88000/imx477@1a";
    struct lc_layout l;
    char why[512];
    /* Pi 4, unpacked asked: BGGR (rotation 180), 12 bits at the bottom of 16 */
    assert_int_equal(lc_format_layout(cam, "SRGGB12", "SBGGR12", 12, &l, why, sizeof why), 0);
    assert_int_equal(l.packing, LC_PACK_U16LE);
    assert_int_equal(l.bits, 12);
    /* Pi 4 or Debian's 0.0.3 with a packed request: CSI-2 RAW12, the order changed */
    assert_int_equal(lc_format_layout(cam, "SRGGB12_CSI2P", "SBGGR12_CSI2P", 12, &l, why,
                                      sizeof why), 0);
    assert_int_equal(l.packing, LC_PACK_CSI2P12);
    assert_int_equal(l.bits, 12);
    assert_int_equal(lc_row_bytes(&l, 4056), 6084);
    /* Pi 5, unpacked asked: 16-bit, the sensor's 12 bits at the top */
    assert_int_equal(lc_format_layout(cam, "SRGGB12", "SBGGR16", 12, &l, why, sizeof why), 0);
    assert_int_equal(l.packing, LC_PACK_U16LE_MSB);
    assert_int_equal(l.bits, 12);
    const uint8_t px[4] = {0xc0, 0xab, 0xf0, 0xff}; /* 0xABC and 0xFFF, MSB-aligned */
    uint16_t v[2];
    lc_unpack_row(&l, px, v, 2);
    assert_int_equal(v[0], 0xabc);
    assert_int_equal(v[1], 0xfff);
    /* Pi 5, packed asked (or a libcamera without SensorConfiguration): compressed, refused */
    assert_int_equal(lc_format_layout(cam, "SRGGB12_CSI2P", "BGGR_PISP_COMP1", 12, &l, why,
                                      sizeof why), -EPROTO);
    char want[512];
    snprintf(want, sizeof want, "camera '%s' gives BGGR_PISP_COMP1 (compressed raw) for the "
             "SRGGB12_CSI2P asked; this backend reads uncompressed raw only, expected a libcamera "
             "with SensorConfiguration (0.2 or later: Raspberry Pi OS's) to build against, and "
             "bit_depth = the sensor mode's depth (12 on the HQ camera)", cam);
    assert_string_equal(why, want);
    struct lc_format_info fi;
    assert_int_equal(lc_format_parse("MONO_PISP_COMP1", &fi), -EPROTO);
    assert_string_equal(fi.order, "MONO");
    assert_true(fi.compressed);
    /* another depth than the board's: the mode, not the unpacking, is wrong */
    assert_int_equal(lc_format_layout(cam, "SRGGB12", "SBGGR10_CSI2P", 12, &l, why, sizeof why),
                     -ENOTSUP);
    snprintf(want, sizeof want, "camera '%s' gives SBGGR10_CSI2P, 10-bit samples, for the SRGGB12 "
             "asked, expected bit_depth = 10 or a 12-bit sensor mode", cam);
    assert_string_equal(why, want);
    /* formats this backend never misreads as raw */
    const char *const never[] = {"NV12", "YUYV", "RGB888", "SRGGB10_IPU3", "SRGGB14_CSI2P",
                                 "0x00000000", "S", "SXXXX12", "R9", ""};
    for (size_t i = 0; i < sizeof never / sizeof never[0]; i++) {
        if (lc_format_layout("c", "R12", never[i], 12, &l, why, sizeof why) != -ENOTSUP)
            fail_msg("'%s' was taken as a raw format", never[i]);
        assert_int_equal(lc_format_parse(never[i], &fi), -ENOTSUP);
    }
    assert_int_equal(lc_format_parse("SGBRG8", &fi), 0);
    assert_string_equal(fi.order, "GBRG");
    assert_int_equal(fi.packing, LC_PACK_U8);
    assert_int_equal(lc_format_parse("R10_CSI2P", &fi), 0);
    assert_string_equal(fi.order, "MONO");
    assert_int_equal(fi.packing, LC_PACK_CSI2P10);
}

/* The controls the Raspberry Pi IPA lists (src/ipa/rpi/common/ipa_base.cpp, ipaControls; 0.5
 * adds ExposureTimeMode and AnalogueGainMode, control_ids_core.yaml), and a camera without. */
static void test_pi_controls(void **state)
{
    (void)state;
    const char *const pi04[] = {"AeEnable", "AeMeteringMode", "AeConstraintMode",
                                "AeExposureMode", "ExposureValue", "ExposureTime",
                                "AnalogueGain", "Brightness", "Contrast", "AwbEnable",
                                "AwbMode", "ColourGains", "FrameDurationLimits",
                                "SensorBlackLevels"};
    const char *const pi05[] = {"AeEnable", "ExposureTimeMode", "AnalogueGainMode",
                                "ExposureTime", "AnalogueGain", "AwbEnable", "ColourGains",
                                "FrameDurationLimits"};
    struct lc_control_plan p;
    char why[256];
    assert_int_equal(lc_plan_controls("imx477", pi04, sizeof pi04 / sizeof pi04[0], &p, why,
                                      sizeof why), 0);
    assert_true(p.ae_enable && p.awb_enable && p.gain && p.frame_duration);
    assert_false(p.exposure_mode || p.gain_mode);
    assert_int_equal(lc_plan_controls("imx477", pi05, sizeof pi05 / sizeof pi05[0], &p, why,
                                      sizeof why), 0);
    assert_true(p.ae_enable && p.exposure_mode && p.gain_mode && p.awb_enable && p.gain);
    const char *const none[] = {"AfMode", "FrameDurationLimits"};
    assert_int_equal(lc_plan_controls("Virtual0", none, 2, &p, why, sizeof why), -ENOTSUP);
    assert_string_equal(why, "camera 'Virtual0' has no manual exposure (controls::ExposureTime), "
                             "expected a sensor whose exposure libcamera can set");
}

/* Exposure and gain limits of the IMX477: before configure() every Pi libcamera reports the IPA's
 * placeholder ExposureTime 1 to 66666 us (ipa_base.cpp, "ControlInfo(1, 66666)"; v0.0.3
 * raspberrypi.cpp the same). After it, the mode's: the minimum is IMX477_EXPOSURE_MIN = 4 lines
 * (imx477.c), a line of 0x5dc0 = 24000 pixel clocks at 840 MHz = 28.571 us at 4056x3040, so
 * 114 us; 12740 clocks, 15.167 us, so 61 us at 2028x1520; the maximum 670.74 s (Raspberry Pi
 * documentation, camera_hardware.adoc, "Maximum exposure time"). Analogue gain 1 to
 * 1024 / (1024 - 978) = 22.26 (imx477.c IMX477_ANA_GAIN_MAX = 978; cam_helper_imx477.cpp). */
static void test_pi_limits(void **state)
{
    (void)state;
    const uint32_t old_bracket[] = {50, 1000, 20000, 200000};
    char why[384];
    /* the placeholder would refuse the long exposure: limits are read after configure() */
    assert_int_equal(lc_check_exposures("imx477", old_bracket + 1, 3, "exposures_us", 1, 66666,
                                        4056, 3040, why, sizeof why), -ERANGE);
    assert_string_equal(why, "exposures_us: 200000 us is longer than camera 'imx477' can expose "
                             "in its 4056x3040 mode (1 to 66666 us), expected exposures_us "
                             "within that range");
    assert_int_equal(lc_check_exposures("imx477", old_bracket + 1, 3, "exposures_us", 114,
                                        670740000, 4056, 3040, why, sizeof why), 0);
    /* the old board's 50 us is below the sensor's 4 lines */
    assert_int_equal(lc_check_exposures("imx477", old_bracket, 4, "exposures_us", 114, 670740000,
                                        4056, 3040, why, sizeof why), -ERANGE);
    assert_string_equal(why, "exposures_us: 50 us is shorter than camera 'imx477' can expose in "
                             "its 4056x3040 mode (114 to 670740000 us), expected exposures_us "
                             "within that range");
    const uint32_t at61[] = {61};
    assert_int_equal(lc_check_exposures("imx477", old_bracket, 1, "exposures_us", 61, 670740000,
                                        2028, 1520, why, sizeof why), -ERANGE);
    assert_int_equal(lc_check_exposures("imx477", at61, 1, "exposure_us", 61, 670740000, 2028,
                                        1520, why, sizeof why), 0);
    /* limits not reported: nothing to check against */
    assert_int_equal(lc_check_exposures("c", old_bracket, 4, "exposures_us", 0, 0, 1, 1, why,
                                        sizeof why), 0);
    /* the shipped board fits the IMX477 at its size */
    struct fw_board b;
    char err[512];
    assert_int_equal(fw_board_load(tu_path("board/rpi5.conf"), &b, err, sizeof err), 0);
    assert_true(b.n_exposures >= 2);
    assert_int_equal(b.sensor_width_px, 4056);
    if (lc_check_exposures("imx477", b.exposures_us, b.n_exposures, "exposures_us", 114,
                           670740000, b.sensor_width_px, b.sensor_height_px, why, sizeof why))
        fail_msg("board/rpi5.conf: %s", why);
    assert_int_equal(lc_check_gain("imx477", b.analogue_gain, 1.0, 22.26, why, sizeof why), 0);
    assert_int_equal(fw_board_load(tu_path("board/rpi4.conf"), &b, err, sizeof err), 0);
    if (lc_check_exposures("imx477", b.exposures_us, b.n_exposures, "exposures_us", 114,
                           670740000, b.sensor_width_px, b.sensor_height_px, why, sizeof why))
        fail_msg("board/rpi4.conf: %s", why);
    /* gain */
    assert_int_equal(lc_check_gain("imx477", 16.0, 1.0, 22.26, why, sizeof why), 0);
    assert_int_equal(lc_check_gain("imx477", 32.0, 1.0, 22.26, why, sizeof why), -ERANGE);
    assert_string_equal(why, "analogue_gain: 32 is outside the analogue gain range of camera "
                             "'imx477', 1 to 22.26, expected analogue_gain within it");
}

/* The no-camera tests need a machine without one. */
static int camera_present(void)
{
    glob_t g;
    int found = glob("/dev/media*", 0, NULL, &g) == 0 && g.gl_pathc > 0;
    globfree(&g);
    return found;
}

static void test_no_camera_is_a_clear_error(void **state)
{
    (void)state;
    if (camera_present())
        skip();
    struct hal_camera cam = {0};
    struct hal_libcamera_config cfg = {NULL, 4056, 3040, 12, NULL, 0, NULL, 1.0};
    char err[512] = "";
    /* twice: the failed open gave the one CameraManager back */
    for (int i = 0; i < 2; i++) {
        assert_int_equal(hal_libcamera_camera_init(&cam, &cfg, err, sizeof err), -ENODEV);
        assert_string_equal(err, "no camera found; libcamera sees 0 cameras");
        assert_null(cam.api);
    }
    cfg.camera_id = "/base/soc/i2c0mux/i2c@1/imx477@1a";
    assert_int_equal(hal_libcamera_camera_init(&cam, &cfg, err, sizeof err), -ENODEV);
    assert_string_equal(err, "no camera found; libcamera sees 0 cameras");
}

static void test_one_camera_manager_per_process(void **state)
{
    (void)state;
    if (camera_present())
        skip();
    struct hal_camera cam = {0};
    struct hal_libcamera_config cfg = {NULL, 4056, 3040, 12, NULL, 0, NULL, 1.0};
    char err[512] = "";
    hal_libcamera_test_hold_manager(1);
    assert_int_equal(hal_libcamera_camera_init(&cam, &cfg, err, sizeof err), -EBUSY);
    assert_non_null(strstr(err, "a camera is already open in this process"));
    assert_non_null(strstr(err, "one CameraManager per process"));
    hal_libcamera_test_hold_manager(0);
    assert_int_equal(hal_libcamera_camera_init(&cam, &cfg, err, sizeof err), -ENODEV);
}

/* The shipped Pi 5 board, started here: the camera is opened first and fails fast. */
static void test_rpi5_board_fails_fast(void **state)
{
    (void)state;
    if (camera_present())
        skip();
    char errs[2048];
    char *const argv[] = {"phasecam", "run", "--board", (char *)tu_path("board/rpi5.conf"), NULL};
    assert_int_equal(tu_fw_main(argv, errs, sizeof errs), 1);
    assert_string_equal(errs, "phasecam: no camera found; libcamera sees 0 cameras\n");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_csi2p10_golden),
        cmocka_unit_test(test_csi2p12_golden),
        cmocka_unit_test(test_unpacked_containers),
        cmocka_unit_test(test_unpack_refuses),
        cmocka_unit_test(test_layout_rank),
        cmocka_unit_test(test_pi_raw_request),
        cmocka_unit_test(test_pi_returned_formats),
        cmocka_unit_test(test_pi_controls),
        cmocka_unit_test(test_pi_limits),
        cmocka_unit_test(test_no_camera_is_a_clear_error),
        cmocka_unit_test(test_one_camera_manager_per_process),
        cmocka_unit_test(test_rpi5_board_fails_fast),
    };
    return cmocka_run_group_tests_name("hw_libcamera", tests, NULL, NULL);
}
