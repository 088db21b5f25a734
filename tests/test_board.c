/* Board files: the shipped sim.conf, every value kind, every refusal with its line number. */
#include <errno.h>
#include <float.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>

#include "board.h"
#include "pc_limits.h"
#include "testutil.h"

#define XSTR(x) #x
#define STR(x) XSTR(x)

static char err[1024];
static struct fw_board b;

/* The required keys: lines 1 to 9. */
static const char base[] = "name = t\n"
                           "camera = sim\n"
                           "light = sim\n"
                           "clock = sim\n"
                           "sensor_width_px = 640\n"
                           "sensor_height_px = 480\n"
                           "bit_depth = 12\n"
                           "depth_mm = 50\n"
                           "pixel_mm = 0.05\n";
#define BASE_LINES 9

static int parse_with(const char *extra)
{
    char text[4096];
    snprintf(text, sizeof text, "%s%s", base, extra);
    err[0] = '\0';
    return fw_board_parse(text, strlen(text), "t.conf", &b, err, sizeof err);
}

/* extra (after the base) must be refused at `line` with `needle` in the message. */
static void refuse(const char *extra, unsigned line, const char *needle)
{
    char where[32];
    if (line)
        snprintf(where, sizeof where, "t.conf:%u: ", line);
    else
        snprintf(where, sizeof where, "t.conf: ");
    int rc = parse_with(extra);
    if (rc != -EINVAL || strncmp(err, where, strlen(where)) != 0 || !strstr(err, needle))
        fail_msg("'%s': got %d '%s', expected -EINVAL '%s...%s'", extra, rc, err, where, needle);
}

/* base with its first `from` replaced by `to`. */
static void replaced(char *out, size_t n, const char *from, const char *to)
{
    const char *at = strstr(base, from);
    assert_non_null(at);
    snprintf(out, n, "%.*s%s%s", (int)(at - base), base, to, at + strlen(from));
}

static void test_sim_conf(void **state)
{
    (void)state;
    assert_int_equal(fw_board_load(tu_path("board/sim.conf"), &b, err, sizeof err), 0);
    assert_string_equal(b.name, "sim");
    assert_int_equal(b.camera, FW_CAMERA_SIM);
    assert_int_equal(b.light, FW_LIGHT_SIM);
    assert_int_equal(b.clock, FW_CLOCK_SIM);
    assert_int_equal(b.sensor_width_px, 2028);
    assert_int_equal(b.sensor_height_px, 1520);
    assert_int_equal(b.bit_depth, 12);
    assert_true(b.depth_mm == 50.0);
    assert_true(b.pixel_mm == 0.05);
    assert_int_equal(b.exposure_us, 1000);
    assert_true(b.analogue_gain == 1.0);
    assert_int_equal(b.bins, 256);
    assert_int_equal(b.modbus_enabled, 1);
    assert_string_equal(b.modbus_host, "127.0.0.1");
    assert_int_equal(b.modbus_port, 1502);
    assert_int_equal(b.modbus_unit_id, 1);
    assert_string_equal(b.output_dir, "out");
}

static void test_defaults(void **state)
{
    (void)state;
    assert_int_equal(parse_with(""), 0);
    assert_int_equal(b.exposure_us, 20000);
    assert_true(b.analogue_gain == 1.0);
    assert_int_equal(b.capture_timeout_ms, 5000);
    assert_int_equal(b.bins, 256);
    assert_int_equal(b.modbus_enabled, 0);
    assert_int_equal(b.modbus_unit_id, 1);
    assert_string_equal(b.gpio_chip, "gpiochip0");
    assert_int_equal(b.beam_line, FW_BOARD_NO_LINE);
    assert_int_equal(b.trigger_line, FW_BOARD_NO_LINE);
    assert_int_equal(b.status_led_line, FW_BOARD_NO_LINE);
    assert_int_equal(b.beam_active_low, 0);
    assert_string_equal(b.camera_id, "");
    assert_string_equal(b.output_dir, "out");
    assert_int_equal(b.key_line[0], 1); /* name, on line 1 */
}

static void test_every_value_kind(void **state)
{
    (void)state;
    assert_int_equal(parse_with("camera_id = /base/soc/i2c0mux/i2c@1/imx477@1a\n"
                                "exposure_us = 1500   # a comment after the value\n"
                                "analogue_gain = 2.5\r\n"
                                "capture_timeout_ms = 100\n"
                                "bins = 8\n"
                                "modbus_tcp = [::1]:502\n"
                                "modbus_unit_id = 247\n"
                                "gpio_chip = /dev/gpiochip4\n"
                                "beam_line = 17\n"
                                "beam_active_low = yes\n"
                                "trigger_line = 0\n"
                                "status_led_line = none\n"
                                "\t gain_dn_per_e\t=\t0.25 \n"
                                "light_settle_us = 0\n"
                                "# a comment line\n"
                                "\n"
                                "output_dir = /var/lib/phasecam\n"),
                     0);
    assert_string_equal(b.camera_id, "/base/soc/i2c0mux/i2c@1/imx477@1a");
    assert_int_equal(b.exposure_us, 1500);
    assert_true(b.analogue_gain == 2.5);
    assert_int_equal(b.capture_timeout_ms, 100);
    assert_int_equal(b.bins, 8);
    assert_int_equal(b.modbus_enabled, 1);
    assert_string_equal(b.modbus_host, "::1");
    assert_int_equal(b.modbus_port, 502);
    assert_int_equal(b.modbus_unit_id, 247);
    assert_string_equal(b.gpio_chip, "/dev/gpiochip4");
    assert_int_equal(b.beam_line, 17);
    assert_int_equal(b.beam_active_low, 1);
    assert_int_equal(b.trigger_line, 0);
    assert_int_equal(b.status_led_line, FW_BOARD_NO_LINE);
    assert_true(b.gain_dn_per_e == 0.25);
    assert_string_equal(b.output_dir, "/var/lib/phasecam");
    assert_int_equal(b.key_line[1], 2);
    assert_int_equal(parse_with("modbus_tcp = off\n"), 0);
    assert_int_equal(b.modbus_enabled, 0);
    assert_int_equal(parse_with("camera = libcamera\nlight = gpiod\n"), -EINVAL); /* repeated */
}

static void test_syntax_errors(void **state)
{
    (void)state;
    refuse("exposure_ms = 100\n", BASE_LINES + 1, "unknown key 'exposure_ms', expected one of: name,");
    refuse("\n\nbins = 64\nbins = 128\n", BASE_LINES + 4, "bins repeated (first set on line 12)");
    refuse("name = again\n", BASE_LINES + 1, "name repeated (first set on line 1)");
    refuse("bins 64\n", BASE_LINES + 1, "is not a setting, expected key = value");
    refuse("= 64\n", BASE_LINES + 1, "no key before '='");
    refuse("bins =\n", BASE_LINES + 1, "bins has no value, expected");
    refuse("bins = # nothing\n", BASE_LINES + 1, "bins has no value");
}

static void test_bad_values(void **state)
{
    (void)state;
    const unsigned L = BASE_LINES + 1;
    refuse("bins = 7\n", L, "bins: '7' is not a whole number from 8 to 1024");
    refuse("bins = 1025\n", L, "from 8 to 1024");
    refuse("bins = -8\n", L, "bins: '-8'");
    refuse("bins = 64.0\n", L, "bins: '64.0'");
    refuse("bins = 0x40\n", L, "bins: '0x40'");
    refuse("exposure_us = 0\n", L, "exposure_us: '0' is not a whole number from 1 to 60000000");
    refuse("exposure_us = 99999999999999999999999\n", L, "exposure_us");
    refuse("analogue_gain = 0.5\n", L, "analogue_gain: '0.5' is not a number from 1 and at most 64");
    refuse("analogue_gain = nan\n", L, "analogue_gain: 'nan'");
    refuse("gain_dn_per_e = 0\n", L, "gain_dn_per_e: '0' is not a number above 0");
    refuse("gain_dn_per_e = inf\n", L, "gain_dn_per_e: 'inf'");
    refuse("modbus_unit_id = 0\n", L, "modbus_unit_id");
    refuse("modbus_unit_id = 248\n", L, "from 1 to 247");
    refuse("beam_line = 1024\n", L, "beam_line: '1024' is not none or a line offset 0 to 1023");
    refuse("beam_line = -1\n", L, "beam_line: '-1'");
    refuse("beam_active_low = maybe\n", L, "beam_active_low: 'maybe' is not a yes/no value");
    refuse("modbus_tcp = 127.0.0.1\n", L, "has no ':PORT'");
    refuse("modbus_tcp = 127.0.0.1:0\n", L, "port '0' is not a number from 1 to 65535");
    refuse("modbus_tcp = 127.0.0.1:65536\n", L, "port '65536'");
    refuse("modbus_tcp = :1502\n", L, "no usable address");
    refuse("modbus_tcp = localhost:1502\n", L, "'localhost' is not a numeric IPv4 address");
    refuse("modbus_tcp = ::1:1502\n", L, "is not a numeric IPv4 address, expected off, or ADDR:PORT");
    refuse("modbus_tcp = [::g]:1502\n", L, "not a numeric IPv6 address");
    refuse("output_dir = a\tb\n", L, "output_dir: byte 0x09 in the value");
    refuse("gpio_chip = 0123456789012345678901234567890123456789012345678901234567890123456789\n", L,
           "gpio_chip: value of 70 bytes is too long");
    /* label: printable ASCII, at most 64 bytes (serve's label register holds 64) */
    refuse("label = Milch \xc3\xa4\n", L, "label: byte 0xc3 in the value, expected the sample's name, "
           "printable ASCII, at most 64 bytes");
    refuse("label = 0123456789012345678901234567890123456789012345678901234567890123x\n", L,
           "label: value of 65 bytes is too long");
    assert_int_equal(parse_with("label = 0123456789012345678901234567890123456789012345678901234567890123\n"), 0);
    assert_int_equal(strlen(b.label), 64);
    assert_int_equal(parse_with("label = Milk 2% <tank B>\n"), 0);
    assert_string_equal(b.label, "Milk 2% <tank B>");
}

/* light_colors: 1 to 3 of red, green, blue, no repeats, in the order given; never beside
 * light_color, and only with a light that shows colours. */
static void test_light_colors(void **state)
{
    (void)state;
    const unsigned L = BASE_LINES + 1;
    assert_int_equal(parse_with(""), 0);
    assert_int_equal(b.n_light_colors, 0);
    assert_int_equal(parse_with("light_colors = red,green,blue\n"), 0);
    assert_int_equal(b.n_light_colors, 3);
    assert_int_equal(b.light_colors[0], FW_LIGHT_RED);
    assert_int_equal(b.light_colors[1], FW_LIGHT_GREEN);
    assert_int_equal(b.light_colors[2], FW_LIGHT_BLUE);
    assert_int_equal(parse_with("light_colors = blue , red\n"), 0);
    assert_int_equal(b.n_light_colors, 2);
    assert_int_equal(b.light_colors[0], FW_LIGHT_BLUE);
    assert_int_equal(b.light_colors[1], FW_LIGHT_RED);
    assert_int_equal(parse_with("light_colors = green\n"), 0);
    assert_int_equal(b.n_light_colors, 1);
    assert_int_equal(b.light_colors[0], FW_LIGHT_GREEN);
    assert_string_equal(fw_light_color_name(FW_LIGHT_BLUE), "blue");
    const char *expect = "expected a comma-separated list of 1 to 3 different colours of red, "
                         "green and blue";
    char want[512];
    snprintf(want, sizeof want, "light_colors: colour 'purple' is not red, green or blue, %s", expect);
    refuse("light_colors = red,purple\n", L, want);
    refuse("light_colors = Red\n", L, "colour 'Red' is not red, green or blue");
    refuse("light_colors = white\n", L, "colour 'white' is not red, green or blue");
    refuse("light_colors = #FF0000\n", L, "colour '#FF0000' is not red, green or blue");
    refuse("light_colors = red,green,red\n", L, "light_colors: colour red is listed twice");
    refuse("light_colors = red,,blue\n", L, "light_colors: 'red,,blue' has an empty or overlong item");
    refuse("light_colors = red,\n", L, "light_colors: 'red,' ends with a comma");
    refuse("light_colors = ,red\n", L, "has an empty or overlong item");
    refuse("light_colors = red;green\n", L, "colour 'red;green' is not red, green or blue");
    refuse("light_colors = red\nlight_colors = blue\n", L + 1, "light_colors");
    refuse("light_color = red\nlight_colors = red,green\n", L + 1,
           "light_color and light_colors are both set, expected one of them");
    refuse("light_colors = red,green\nlight_color = white\n", L + 1,
           "light_color and light_colors are both set");
    refuse("light_colors = red\nreference_file = w.ref\n", L + 1,
           "light_colors with reference_file: one clear-water reference cannot serve several colours");
    char text[1024];
    replaced(text, sizeof text, "light = sim", "light = record");
    snprintf(text + strlen(text), sizeof text - strlen(text), "light_colors = red\n");
    assert_int_equal(fw_board_parse(text, strlen(text), "r.conf", &b, err, sizeof err), -EINVAL);
    assert_string_equal(err, "r.conf:10: light_colors needs a light that shows colours, expected "
                             "light = drm or sim (light = record)");
}

static void test_bad_required_values(void **state)
{
    (void)state;
    char text[1024];
    struct { const char *from, *to, *needle; unsigned line; } cases[] = {
        {"camera = sim", "camera = usb", "camera: 'usb' is not a known backend, expected sim, libcamera or replay", 2},
        {"light = sim", "light = laser", "expected sim, gpiod, record or drm", 3},
        {"clock = sim", "clock = rtc", "expected sim or system", 4},
        {"sensor_width_px = 640", "sensor_width_px = 0", "sensor_width_px: '0' is not a whole number from 1 to 4056", 5},
        {"sensor_width_px = 640", "sensor_width_px = 4057", "from 1 to 4056", 5},
        {"sensor_height_px = 480", "sensor_height_px = 3041", "from 1 to 3040", 6},
        {"bit_depth = 12", "bit_depth = 17", "bit_depth: '17' is not a whole number from 8 to 16", 7},
        {"depth_mm = 50", "depth_mm = 0", "depth_mm: '0' is not a number above 0 and at most 10000", 8},
        {"depth_mm = 50", "depth_mm = -50", "depth_mm: '-50'", 8},
        {"depth_mm = 50", "depth_mm = 5O", "depth_mm: '5O'", 8},
        {"depth_mm = 50", "depth_mm = 1e5", "at most 10000", 8},
        {"pixel_mm = 0.05", "pixel_mm = 0", "pixel_mm: '0' is not a number above 0 and at most 100", 9},
        {"pixel_mm = 0.05", "pixel_mm = 0,05", "pixel_mm: '0,05'", 9},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        replaced(text, sizeof text, cases[i].from, cases[i].to);
        char where[32];
        snprintf(where, sizeof where, "x.conf:%u: ", cases[i].line);
        int rc = fw_board_parse(text, strlen(text), "x.conf", &b, err, sizeof err);
        if (rc != -EINVAL || strncmp(err, where, strlen(where)) || !strstr(err, cases[i].needle))
            fail_msg("'%s': got %d '%s', expected '%s...%s'", cases[i].to, rc, err, where,
                     cases[i].needle);
    }
}

/* base with `key = value` (replacing its line, if any), then extra. */
static int board_with(const char *key, const char *value, const char *extra)
{
    char text[2048];
    size_t n = 0, klen = strlen(key);
    for (const char *l = base; *l;) {
        const char *e = strchr(l, '\n') + 1;
        if (strncmp(l, key, klen) || strncmp(l + klen, " =", 2))
            n += (size_t)snprintf(text + n, sizeof text - n, "%.*s", (int)(e - l), l);
        l = e;
    }
    snprintf(text + n, sizeof text - n, "%s = %s\n%s", key, value, extra);
    err[0] = '\0';
    return fw_board_parse(text, strlen(text), "r.conf", &b, err, sizeof err);
}

static char val[40];
static const char *num(double v)
{
    snprintf(val, sizeof val, "%.17g", v);
    return val;
}

/* Each key at its edges: accepted; just outside: refused, naming the value and the range. */
static void test_range_edges(void **state)
{
    (void)state;
    /* a timeout above the longest exposure */
    const char *slow = "capture_timeout_ms = 600000\n";
    struct { const char *key; double lo, hi; int lo_open, whole; const char *range; } k[] = {
        {"depth_mm", PC_DEPTH_MM_MIN_EXCL, PC_DEPTH_MM_MAX, 1, 0, "above 0 and at most " STR(PC_DEPTH_MM_MAX)},
        {"pixel_mm", PC_PIXEL_MM_MIN_EXCL, PC_PIXEL_MM_MAX, 1, 0, "above 0 and at most " STR(PC_PIXEL_MM_MAX)},
        {"analogue_gain", PC_ANALOGUE_GAIN_MIN, PC_ANALOGUE_GAIN_MAX, 0, 0,
         "from " STR(PC_ANALOGUE_GAIN_MIN) " and at most " STR(PC_ANALOGUE_GAIN_MAX)},
        {"gain_dn_per_e", PC_GAIN_DN_PER_E_MIN_EXCL, PC_GAIN_DN_PER_E_MAX, 1, 0,
         "above 0 and at most " STR(PC_GAIN_DN_PER_E_MAX)},
        {"exposure_us", PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX, 0, 1,
         "from " STR(PC_EXPOSURE_US_MIN) " to " STR(PC_EXPOSURE_US_MAX)},
        {"exposures_us", PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX, 0, 1,
         "from " STR(PC_EXPOSURE_US_MIN) " to " STR(PC_EXPOSURE_US_MAX)},
        {"frames_per_exposure", PC_FRAMES_AVERAGED_MIN, PC_FRAMES_AVERAGED_MAX, 0, 1,
         "from " STR(PC_FRAMES_AVERAGED_MIN) " to " STR(PC_FRAMES_AVERAGED_MAX)},
        {"bins", PC_BINS_MIN, PC_BINS_MAX, 0, 1, "from " STR(PC_BINS_MIN) " to " STR(PC_BINS_MAX)},
        {"bit_depth", PC_BIT_DEPTH_MIN, PC_BIT_DEPTH_MAX, 0, 1,
         "from " STR(PC_BIT_DEPTH_MIN) " to " STR(PC_BIT_DEPTH_MAX)},
        /* the frame buffers' sides, inside the pipeline's sensor range */
        {"sensor_width_px", PC_SENSOR_PX_MIN, FW_MAX_WIDTH_PX, 0, 1, "from 1 to 4056"},
        {"sensor_height_px", PC_SENSOR_PX_MIN, FW_MAX_HEIGHT_PX, 0, 1, "from 1 to 3040"},
    };
    for (size_t i = 0; i < sizeof k / sizeof k[0]; i++) {
        double in[2] = {k[i].lo_open ? DBL_MIN : k[i].lo, k[i].hi};
        double out[2] = {k[i].whole ? k[i].lo - 1 : k[i].lo_open ? k[i].lo : nextafter(k[i].lo, -INFINITY),
                         k[i].whole ? k[i].hi + 1 : nextafter(k[i].hi, INFINITY)};
        for (int e = 0; e < 2; e++) {
            if (board_with(k[i].key, num(in[e]), slow))
                fail_msg("%s = %s: got '%s', expected it accepted", k[i].key, val, err);
            int rc = board_with(k[i].key, num(out[e]), slow);
            char quoted[48];
            snprintf(quoted, sizeof quoted, "'%s'", val);
            if (rc != -EINVAL || !strstr(err, k[i].key) || !strstr(err, quoted) || !strstr(err, k[i].range))
                fail_msg("%s = %s: got %d '%s', expected -EINVAL with '%s'", k[i].key, val, rc, err,
                         k[i].range);
        }
    }
    assert_int_equal(board_with("depth_mm", num(PC_DEPTH_MM_MAX), ""), 0);
    assert_true(b.depth_mm == PC_DEPTH_MM_MAX);
    assert_int_equal(board_with("exposures_us", "1,60000000", slow), 0);
    assert_true(b.n_exposures == 2 && b.exposures_us[0] == PC_EXPOSURE_US_MIN &&
                b.exposures_us[1] == PC_EXPOSURE_US_MAX);
    /* the bracket's length */
    char list[256] = "";
    for (int i = 0; i < PC_EXPOSURES_MAX; i++)
        snprintf(list + strlen(list), sizeof list - strlen(list), "%s%d", i ? "," : "", 100 + i);
    assert_int_equal(board_with("exposures_us", list, ""), 0);
    assert_int_equal(b.n_exposures, PC_EXPOSURES_MAX);
    strcat(list, ",999");
    assert_int_equal(board_with("exposures_us", list, ""), -EINVAL);
    assert_non_null(strstr(err, "more than " STR(PC_EXPOSURES_MAX) " exposures, expected a "
                                "comma-separated bracket of 1 to " STR(PC_EXPOSURES_MAX)));
    /* the pipeline takes gain_dn_per_e times analogue_gain: the product is bounded too */
    assert_int_equal(board_with("gain_dn_per_e", num((double)PC_GAIN_DN_PER_E_MAX / PC_ANALOGUE_GAIN_MAX),
                                "analogue_gain = " STR(PC_ANALOGUE_GAIN_MAX) "\n"), 0);
    pc_settings s;
    fw_board_settings(&b, &s);
    assert_true(s.gain_dn_per_e == PC_GAIN_DN_PER_E_MAX);
    assert_int_equal(pc_settings_check(&s, NULL, 0), PC_OK);
    assert_int_equal(board_with("gain_dn_per_e", "16", "analogue_gain = 64\n"), -EINVAL);
    assert_string_equal(err, "r.conf:11: gain_dn_per_e = 16 times analogue_gain = 64 is 1024 DN per "
                             "electron, expected a product of at most 1000");
}

static void test_missing_required(void **state)
{
    (void)state;
    const char *text = "name = t\ncamera = sim\nlight = sim\nclock = sim\n";
    assert_int_equal(fw_board_parse(text, strlen(text), "m.conf", &b, err, sizeof err), -EINVAL);
    assert_string_equal(err, "m.conf: sensor_width_px is missing, expected a line sensor_width_px = <pixels>");
    assert_int_equal(fw_board_parse("", 0, "e.conf", &b, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "e.conf: name is missing"));
}

static void test_cross_checks(void **state)
{
    (void)state;
    refuse("exposure_us = 200000\ncapture_timeout_ms = 200\n", BASE_LINES + 2,
           "capture_timeout_ms = 200 is not longer than exposure_us = 200000");
    refuse("capture_timeout_ms = 20\n", BASE_LINES + 1, "capture_timeout_ms = 20 is not longer than exposure_us = 20000");
    refuse("beam_line = 4\ntrigger_line = 5\nstatus_led_line = 4\n", BASE_LINES + 3,
           "beam_line and status_led_line are both line 4, expected different lines");
    /* light = gpiod without its line: the error points at the light line */
    char text[1024];
    replaced(text, sizeof text, "light = sim", "light = gpiod");
    assert_int_equal(fw_board_parse(text, strlen(text), "g.conf", &b, err, sizeof err), -EINVAL);
    assert_string_equal(err, "g.conf:3: light = gpiod needs beam_line, expected a line offset for the beam's switch");
    /* the full IMX477 fits the buffers */
    const char *big = "name = t\ncamera = sim\nlight = sim\nclock = sim\nsensor_width_px = 4056\n"
                      "sensor_height_px = 3040\nbit_depth = 12\ndepth_mm = 50\npixel_mm = 0.05\n";
    assert_int_equal(fw_board_parse(big, strlen(big), "big.conf", &b, err, sizeof err), 0);
}

/* hg_fit picks the pipeline's HG fit; anything else is refused naming the two */
static void test_hg_fit(void **state)
{
    (void)state;
    pc_settings s;
    assert_int_equal(parse_with(""), 0);
    fw_board_settings(&b, &s);
    assert_int_equal(s.fit_gls, 0);
    assert_int_equal(parse_with("hg_fit = generalised\n"), 0);
    fw_board_settings(&b, &s);
    assert_int_equal(s.fit_gls, 1);
    assert_int_equal(parse_with("hg_fit = weighted\n"), 0);
    fw_board_settings(&b, &s);
    assert_int_equal(s.fit_gls, 0);
    refuse("hg_fit = gls\n", BASE_LINES + 1, "weighted or generalised");
}

static void test_hostile_text(void **state)
{
    (void)state;
    char text[2100];
    memset(text, 'a', sizeof text);
    memcpy(text, base, sizeof base - 1);
    text[sizeof text - 1] = '\n';
    assert_int_equal(fw_board_parse(text, sizeof text, "long.conf", &b, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "long.conf:10: line longer than 1023 bytes"));
    const char nul[] = "name = t\nca\0mera = sim\n";
    assert_int_equal(fw_board_parse(nul, sizeof nul - 1, "nul.conf", &b, err, sizeof err), -EINVAL);
    assert_string_equal(err, "nul.conf:2: NUL byte, expected a text file");
    /* no final newline is fine */
    char nonl[512];
    snprintf(nonl, sizeof nonl, "%sbins = 64", base);
    assert_int_equal(fw_board_parse(nonl, strlen(nonl), "n.conf", &b, err, sizeof err), 0);
    assert_int_equal(b.bins, 64);
    /* mutated bytes: refused or accepted, never a crash */
    uint32_t x = 7;
    char m[sizeof base];
    for (int it = 0; it < 5000; it++) {
        memcpy(m, base, sizeof base);
        for (int k = 0; k < 4; k++) {
            x = x * 1664525u + 1013904223u;
            m[(x >> 8) % (sizeof base - 1)] = (char)(x >> 24);
        }
        int rc = fw_board_parse(m, sizeof base - 1, "f.conf", &b, err, sizeof err);
        assert_true(rc == 0 || (rc == -EINVAL && strncmp(err, "f.conf", 6) == 0));
    }
}

static void test_missing_file(void **state)
{
    (void)state;
    assert_int_equal(fw_board_load("/nonexistent/x.conf", &b, err, sizeof err), -ENOENT);
    assert_non_null(strstr(err, "cannot open board file /nonexistent/x.conf"));
}

/* Every key in the table is documented in board/README.md's key table. */
static void test_readme_documents_every_key(void **state)
{
    (void)state;
    FILE *fp = fopen(tu_path("board/README.md"), "r");
    assert_non_null(fp);
    static char doc[32768];
    size_t n = fread(doc, 1, sizeof doc - 1, fp);
    fclose(fp);
    doc[n] = '\0';
    for (size_t i = 0; i < fw_board_key_count(); i++) {
        char row[80];
        snprintf(row, sizeof row, "| `%s` |", fw_board_key_name(i));
        if (!strstr(doc, row))
            fail_msg("board/README.md has no row for %s", fw_board_key_name(i));
    }
    assert_null(fw_board_key_name(fw_board_key_count()));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sim_conf),
        cmocka_unit_test(test_defaults),
        cmocka_unit_test(test_every_value_kind),
        cmocka_unit_test(test_syntax_errors),
        cmocka_unit_test(test_bad_values),
        cmocka_unit_test(test_light_colors),
        cmocka_unit_test(test_bad_required_values),
        cmocka_unit_test(test_range_edges),
        cmocka_unit_test(test_missing_required),
        cmocka_unit_test(test_cross_checks),
        cmocka_unit_test(test_hg_fit),
        cmocka_unit_test(test_hostile_text),
        cmocka_unit_test(test_missing_file),
        cmocka_unit_test(test_readme_documents_every_key),
    };
    return cmocka_run_group_tests_name("board", tests, NULL, NULL);
}
