/* The libcamera backend's lifecycle through a real libcamera: libcamera 0.4's software-only
 * `virtual` pipeline handler (Debian 13), configured by
 * /usr/share/libcamera/pipeline/virtual/virtual.yaml with one camera, Virtual0, NV12 at 640x480
 * and 1920x1080 (tests/virtual.yaml; .ci/run installs it in its Debian 13 root and runs this
 * program there). Not a suite of `make test`: Debian 12's libcamera 0.0.3 has no virtual
 * pipeline. Checked through the library: the manager and enumeration, the camera asked by id,
 * acquire and release (each failed open leaves nothing held: the same open fails the same way
 * again), a configuration validate() adjusts (R8 asked, NV12 given) accepted and read as given,
 * a size it adjusts refused naming the board keys, the missing exposure control refused, and
 * buffer allocation: without /dev/udmabuf or /dev/dma_heap (this machine, CI) its failure
 * reported clearly; with one, 100 captures, each stopped and started. The virtual camera has no
 * raw formats and no exposure control; the test options of lc_camera.h let its NV12 luma stand
 * in for 8-bit mono, and its missing ExposureTime pass, only where a test says so. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>
#include "libcamera/lc_camera.h"

static uint16_t frame[1920 * 1080];

static struct hal_libcamera_config virt(const char *id, uint32_t w, uint32_t h, uint32_t bits)
{
    static const uint32_t exposures[] = {1000, 20000};
    return (struct hal_libcamera_config){id, w, h, bits, exposures, 2, "exposures_us", 1.0};
}

static int open_with(const struct hal_libcamera_test_options *o, struct hal_libcamera_config c,
                     struct hal_camera *cam, char *err, size_t n)
{
    hal_libcamera_test_set_options(o);
    memset(cam, 0, sizeof *cam);
    err[0] = '\0';
    return hal_libcamera_camera_init(cam, &c, err, n);
}

static void test_enumeration_and_no_raw_format(void **state)
{
    (void)state;
    struct hal_camera cam;
    char err[512];
    for (int again = 0; again < 2; again++) {
        /* the first camera, then by its id: acquired, refused, released */
        const char *id = again ? "Virtual0" : NULL;
        assert_int_equal(open_with(NULL, virt(id, 640, 480, 12), &cam, err, sizeof err), -ENOTSUP);
        assert_string_equal(err, "camera 'Virtual0' offers no raw format this backend unpacks at 12 "
                                 "bits; it offers: NV12");
        assert_null(cam.api);
    }
    assert_int_equal(open_with(NULL, virt("imx477", 640, 480, 12), &cam, err, sizeof err), -ENODEV);
    assert_string_equal(err, "no camera 'imx477'; libcamera sees 1 camera(s): Virtual0, expected "
                             "one of these as camera_id");
}

/* R8 asked, validate() gives NV12 (Adjusted): taken as returned (its luma as 8-bit mono, the
 * test option), configured, and then refused for the exposure control it lacks. */
static void test_adjusted_configuration_then_missing_controls(void **state)
{
    (void)state;
    struct hal_libcamera_test_options o = {"R8", 1, 0};
    struct hal_camera cam;
    char err[512];
    for (int again = 0; again < 2; again++) {
        assert_int_equal(open_with(&o, virt(NULL, 640, 480, 8), &cam, err, sizeof err), -ENOTSUP);
        assert_string_equal(err, "camera 'Virtual0' has no manual exposure (controls::ExposureTime), "
                                 "expected a sensor whose exposure libcamera can set");
    }
    /* without the luma option the adjusted NV12 is refused for what it is */
    o.luma_as_mono8 = 0;
    assert_int_equal(open_with(&o, virt(NULL, 640, 480, 8), &cam, err, sizeof err), -ENOTSUP);
    assert_string_equal(err, "camera 'Virtual0' gives NV12 for the R8 asked, which this backend "
                             "cannot unpack, expected an uncompressed raw or mono format");
    hal_libcamera_test_set_options(NULL);
}

/* A size that is no mode: validate() moves it, the backend says which keys to change. */
static void test_adjusted_size_refused(void **state)
{
    (void)state;
    struct hal_libcamera_test_options o = {NULL, 1, 1};
    struct hal_camera cam;
    char err[512];
    assert_int_equal(open_with(&o, virt(NULL, 1000, 700, 8), &cam, err, sizeof err), -EINVAL);
    const char *head = "camera 'Virtual0' cannot deliver 1000x700: validate() proposes ";
    const char *tail = "; it offers: NV12 up to 1920x1080, expected sensor_width_px and "
                       "sensor_height_px of a sensor mode";
    if (strncmp(err, head, strlen(head)) || !strstr(err, tail))
        fail_msg("'%s'", err);
    fprintf(stderr, "lc_virtual: %s\n", err);
    hal_libcamera_test_set_options(NULL);
}

static int have_dmabuf_provider(void)
{
    return access("/dev/udmabuf", R_OK | W_OK) == 0 ||
           access("/dev/dma_heap/system", R_OK | W_OK) == 0 ||
           access("/dev/dma_heap/linux,cma", R_OK | W_OK) == 0;
}

/* Everything the virtual camera can do: buffers, then captures where a DMA-buf provider exists. */
static void test_allocation_and_captures(void **state)
{
    (void)state;
    struct hal_libcamera_test_options o = {NULL, 1, 1};
    struct hal_camera cam;
    char err[512];
    int rc = open_with(&o, virt(NULL, 640, 480, 8), &cam, err, sizeof err);
    if (!have_dmabuf_provider()) {
        if (rc >= 0 || !strstr(err, "camera 'Virtual0': cannot allocate buffers: ") ||
            !strstr(err, "(libcamera needs a DMA heap, /dev/dma_heap/*, or /dev/udmabuf, which the "
                         "user can open)"))
            fail_msg("rc %d '%s', expected the allocation failure said", rc, err);
        assert_null(cam.api);
        fprintf(stderr, "lc_virtual: %s\n", err);
        /* released: the same open fails the same way, not "cannot acquire" */
        assert_int_equal(open_with(&o, virt(NULL, 640, 480, 8), &cam, err, sizeof err), rc);
        assert_non_null(strstr(err, "cannot allocate buffers"));
        fprintf(stderr, "lc_virtual: no /dev/udmabuf or /dev/dma_heap here: the 100 captures are "
                        "not run\n");
        hal_libcamera_test_set_options(NULL);
        return;
    }
    if (rc)
        fail_msg("open: %s", err);
    assert_int_equal(hal_camera_set_exposure_us(&cam, 1000), 0);
    uint32_t last = 0;
    for (int i = 0; i < 100; i++) {
        struct hal_frame_info fi;
        rc = hal_camera_capture(&cam, frame, sizeof frame, 2000, &fi);
        if (rc)
            fail_msg("capture %d: %d %s", i, rc, hal_libcamera_last_error(&cam));
        assert_int_equal(fi.width, 640);
        assert_int_equal(fi.height, 480);
        assert_true(i == 0 || fi.sequence >= last);
        last = fi.sequence;
    }
    hal_camera_close(&cam);
    /* stopped and released: it opens again */
    assert_int_equal(open_with(&o, virt(NULL, 640, 480, 8), &cam, err, sizeof err), 0);
    hal_camera_close(&cam);
    hal_libcamera_test_set_options(NULL);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_enumeration_and_no_raw_format),
        cmocka_unit_test(test_adjusted_configuration_then_missing_controls),
        cmocka_unit_test(test_adjusted_size_refused),
        cmocka_unit_test(test_allocation_and_captures),
    };
    return cmocka_run_group_tests_name("lc_virtual", tests, NULL, NULL);
}
