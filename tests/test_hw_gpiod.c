/* The gpiod light and output line on a machine without a GPIO chip: libgpiod 1.6's real failure
 * paths, alone and through the whole firmware (run, serve --rtu-de gpio:LINE). Every failed open
 * must leave nothing held, so the same open fails the same way again (not with "already held"). */
/* posix_openpt */
#define _GNU_SOURCE
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <errno.h>
#include <fcntl.h>
#include <glob.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "commands.h"
#include "gpiod/gpiod_light.h"
#include "gpiod/gpiod_output.h"
#include "testutil.h"

static int chips_present(void)
{
    glob_t g;
    int found = glob("/dev/gpiochip*", 0, NULL, &g) == 0 && g.gl_pathc > 0;
    globfree(&g);
    return found;
}

static struct hal_gpiod_config cfg(const char *chip)
{
    return (struct hal_gpiod_config){chip, 17, 0, 27, 22, NULL};
}

static void test_missing_chip_named_every_way(void **state)
{
    (void)state;
    if (chips_present())
        skip();
    /* name, label (the Pi 5's header chip), /dev path, number */
    const char *chips[] = {"gpiochip0", "pinctrl-rp1", "/dev/gpiochip4", "4"};
    char err[512], want[512];
    for (size_t i = 0; i < sizeof chips / sizeof chips[0]; i++)
        for (int again = 0; again < 2; again++) {
            struct hal_light light = {0};
            struct hal_gpiod_config c = cfg(chips[i]);
            assert_int_equal(hal_gpiod_light_init(&light, &c, err, sizeof err), -ENOENT);
            snprintf(want, sizeof want,
                     "gpio chip '%s': cannot open it: No such file or directory; GPIO chips here: "
                     "none, expected gpio_chip to be one of them (name, /dev path, label or number)",
                     chips[i]);
            assert_string_equal(err, want);
            assert_null(light.api);
        }
}

static void test_not_a_chip(void **state)
{
    (void)state;
    struct hal_light light = {0};
    struct hal_gpiod_config c = cfg("/dev/null");
    char err[512];
    int rc = hal_gpiod_light_init(&light, &c, err, sizeof err);
    assert_true(rc < 0);
    assert_non_null(strstr(err, "gpio chip '/dev/null': cannot open it: "));
    assert_null(light.api);
}

static void test_bad_config(void **state)
{
    (void)state;
    struct hal_light light = {0};
    char err[256];
    struct hal_gpiod_config c = cfg("");
    assert_int_equal(hal_gpiod_light_init(&light, &c, err, sizeof err), -EINVAL);
    assert_string_equal(err, "gpiod: no GPIO chip named, expected gpio_chip");
    c = cfg("gpiochip0");
    c.beam_line = HAL_GPIOD_NO_LINE;
    assert_int_equal(hal_gpiod_light_init(&light, &c, err, sizeof err), -EINVAL);
    assert_string_equal(err, "gpiod: no beam line, expected beam_line");
}

/* A recorded camera (opens fine) with the gpiod light: the light's error reaches the user, and
 * the camera opened before it is closed again (the second run is not "already open"). */
static void test_firmware_fails_fast_on_the_light(void **state)
{
    (void)state;
    if (chips_present())
        skip();
    char dir[] = "/tmp/phasecam-gpiod-XXXXXX";
    assert_non_null(mkdtemp(dir));
    char path[512], board[512];
    snprintf(path, sizeof path, "%s/f.pgm", dir);
    FILE *fp = fopen(path, "wb");
    assert_non_null(fp);
    fputs("P5 4 4 255\n", fp);
    for (int i = 0; i < 16; i++)
        fputc(i, fp);
    fclose(fp);
    snprintf(path, sizeof path, "%s/index.txt", dir);
    fp = fopen(path, "w");
    fputs("f.pgm off 1000\nf.pgm on 1000\n", fp);
    fclose(fp);
    snprintf(board, sizeof board, "%s/b.conf", dir);
    fp = fopen(board, "w");
    fprintf(fp, "name = t\ncamera = replay\ncamera_id = %s\nlight = gpiod\nclock = system\n"
                "sensor_width_px = 4\nsensor_height_px = 4\nbit_depth = 8\ndepth_mm = 50\n"
                "pixel_mm = 0.05\nexposure_us = 1000\ngpio_chip = gpiochip0\nbeam_line = 17\n"
                "beam_active_low = 1\n", dir);
    fclose(fp);
    char errs[2048];
    char *const argv[] = {"phasecam", "run", "--board", board, "--out", dir, NULL};
    for (int i = 0; i < 2; i++) {
        assert_int_equal(tu_fw_main(argv, errs, sizeof errs), 2);
        assert_non_null(strstr(errs, "phasecam: gpio chip 'gpiochip0': cannot open it: No such "
                                     "file or directory; GPIO chips here: none"));
    }
    assert_int_equal(tu_rm_rf(dir), 0);
}

static const char *const de_source =
    "--rtu-de gpio:CHIP:LINE (without CHIP, the board's gpio_chip)";

static void test_output_missing_chip(void **state)
{
    (void)state;
    if (chips_present())
        skip();
    const char *chips[] = {"gpiochip0", "pinctrl-rp1", "/dev/gpiochip4", "4"};
    char err[512], want[512];
    for (size_t i = 0; i < sizeof chips / sizeof chips[0]; i++)
        for (int again = 0; again < 2; again++) {
            struct hal_gpiod_output o;
            struct hal_gpiod_output_config c = {chips[i], 5, 0, "RS-485 driver enable", de_source,
                                                NULL};
            assert_int_equal(hal_gpiod_output_open(&o, &c, err, sizeof err), -ENOENT);
            snprintf(want, sizeof want,
                     "RS-485 driver enable: gpio chip '%s' (line 5): cannot open it: No such file "
                     "or directory; GPIO chips here: none, expected one of them (name, /dev path, "
                     "label or number) in %s", chips[i], de_source);
            assert_string_equal(err, want);
            assert_null(o.chip);
            assert_int_equal(hal_gpiod_output_set(&o, 1), -ENODEV);
            hal_gpiod_output_close(&o); /* harmless */
        }
    struct hal_gpiod_output o;
    struct hal_gpiod_output_config c = {"/dev/null", 5, 0, "RS-485 driver enable", de_source, NULL};
    assert_true(hal_gpiod_output_open(&o, &c, err, sizeof err) < 0);
    assert_non_null(strstr(err, "RS-485 driver enable: gpio chip '/dev/null' (line 5): cannot open "
                                "it: "));
    c.chip = "";
    assert_int_equal(hal_gpiod_output_open(&o, &c, err, sizeof err), -EINVAL);
    assert_string_equal(err, "gpiod output: no chip named, expected a chip, the line's job and "
                             "where they were set");
}

/* serve with a GPIO driver-enable line on a chip that is not there: exit 2 before serving,
 * the chip and line named, twice the same. */
static void test_serve_fails_fast_on_the_de_line(void **state)
{
    (void)state;
    if (chips_present())
        skip();
    int pty = posix_openpt(O_RDWR | O_NOCTTY);
    assert_true(pty >= 0);
    assert_int_equal(grantpt(pty), 0);
    assert_int_equal(unlockpt(pty), 0);
    char tty[64];
    snprintf(tty, sizeof tty, "%s", ptsname(pty));
    const char *des[] = {"gpio:5", "gpio:gpiochip4:7"};
    const char *chip[] = {"gpiochip0", "gpiochip4"};
    const unsigned line[] = {5, 7};
    char errs[2048], want[512];
    for (size_t i = 0; i < 2; i++)
        for (int again = 0; again < 2; again++) {
            char *const argv[] = {"phasecam", "serve", "--board", "board/sim.conf", "--scene",
                                  "tests/scenes/hg09_12bit.scene", "--listen", "127.0.0.1:0",
                                  "--rtu", tty, "--rtu-de", (char *)des[i], NULL};
            assert_int_equal(tu_fw_main(argv, errs, sizeof errs), 2);
            snprintf(want, sizeof want, "phasecam serve: RS-485 driver enable: gpio chip '%s' "
                     "(line %u): cannot open it: No such file or directory; GPIO chips here: "
                     "none, expected one of them (name, /dev path, label or number) in %s\n",
                     chip[i], line[i], de_source);
            assert_string_equal(errs, want);
        }
    close(pty);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_missing_chip_named_every_way),
        cmocka_unit_test(test_not_a_chip),
        cmocka_unit_test(test_bad_config),
        cmocka_unit_test(test_firmware_fails_fast_on_the_light),
        cmocka_unit_test(test_output_missing_chip),
        cmocka_unit_test(test_serve_fails_fast_on_the_de_line),
    };
    return cmocka_run_group_tests_name("hw_gpiod", tests, NULL, NULL);
}
