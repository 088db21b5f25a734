/* Board files: `key = value` lines, `#` comments, every key in one table below. */
#include "board.h"

#include <arpa/inet.h>
#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include "fw_config.h"
#include "pc_config.h"
#include "pc_limits.h"
#include "drm/light_pattern.h"

#define XSTR(x) #x
#define STR(x) XSTR(x)

_Static_assert(FW_MAX_WIDTH_PX <= PC_SENSOR_PX_MAX && FW_MAX_HEIGHT_PX <= PC_SENSOR_PX_MAX,
               "the frame buffers exceed the pipeline's sensor range");

static const char *const camera_names[] = {"sim", "libcamera", "replay", NULL};
static const char *const light_names[] = {"sim", "gpiod", "record", "drm", NULL};
static const char *const clock_names[] = {"sim", "system", NULL};
/* cfa: auto, then 1 + pc_cfa (measurement.h FW_CFA_AUTO) */
static const char *const cfa_names[] = {"auto", "mono", "RGGB", "BGGR", "GRBG", "GBRG", NULL};
static const char *const hg_fit_names[] = {"weighted", "generalised", NULL};

static const char *const light_color_names[] = {"red", "green", "blue"};
const char *fw_light_color_name(uint32_t c) { return c < 3 ? light_color_names[c] : "?"; }

const char *fw_camera_kind_name(int k) { return k >= 0 && k < FW_CAMERA_KINDS ? camera_names[k] : "?"; }
const char *fw_light_kind_name(int k) { return k >= 0 && k < FW_LIGHT_KINDS ? light_names[k] : "?"; }
const char *fw_clock_kind_name(int k) { return k >= 0 && k < FW_CLOCK_KINDS ? clock_names[k] : "?"; }

enum value_kind { V_STR, V_ENUM, V_U32, V_GPIO_LINE, V_DOUBLE, V_BOOL, V_ADDR_PORT, V_EXPOSURES, V_COLORS };

struct key {
    const char *name;
    enum value_kind kind;
    size_t off, size;     /* field in struct fw_board */
    double lo, hi;        /* range of numbers; V_DOUBLE: lo < v <= hi if lo_open */
    int lo_open;
    const char *const *names; /* V_ENUM */
    int required;
    const char *expect;   /* what a good value looks like, for messages */
};

#define F(field) offsetof(struct fw_board, field), sizeof(((struct fw_board *)0)->field)

static const struct key keys[] = {
    {"name", V_STR, F(name), 0, 0, 0, NULL, 1, "a board name, printable ASCII, under 64 bytes"},
    {"camera", V_ENUM, F(camera), 0, 0, 0, camera_names, 1, "sim, libcamera or replay"},
    {"camera_id", V_STR, F(camera_id), 0, 0, 0, NULL, 0, "a camera identifier, printable ASCII"},
    {"light", V_ENUM, F(light), 0, 0, 0, light_names, 1, "sim, gpiod, record or drm"},
    {"clock", V_ENUM, F(clock), 0, 0, 0, clock_names, 1, "sim or system"},
    {"sensor_width_px", V_U32, F(sensor_width_px), PC_SENSOR_PX_MIN, FW_MAX_WIDTH_PX, 0, NULL, 1,
     "pixels"},
    {"sensor_height_px", V_U32, F(sensor_height_px), PC_SENSOR_PX_MIN, FW_MAX_HEIGHT_PX, 0, NULL, 1,
     "pixels"},
    {"bit_depth", V_U32, F(bit_depth), PC_BIT_DEPTH_MIN, PC_BIT_DEPTH_MAX, 0, NULL, 1,
     "bits per sample"},
    {"depth_mm", V_DOUBLE, F(depth_mm), PC_DEPTH_MM_MIN_EXCL, PC_DEPTH_MM_MAX, 1, NULL, 1,
     "a depth in mm"},
    {"pixel_mm", V_DOUBLE, F(pixel_mm), PC_PIXEL_MM_MIN_EXCL, PC_PIXEL_MM_MAX, 1, NULL, 1,
     "a screen length per pixel in mm"},
    {"exposure_us", V_U32, F(exposure_us), PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX, 0, NULL, 0,
     "microseconds"},
    {"exposures_us", V_EXPOSURES, F(exposures_us), PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX, 0, NULL, 0,
     "a comma-separated bracket of " STR(PC_EXPOSURES_MIN) " to " STR(PC_EXPOSURES_MAX)
     " different exposures in microseconds"},
    {"frames_per_exposure", V_U32, F(frames_per_exposure), PC_FRAMES_AVERAGED_MIN,
     PC_FRAMES_AVERAGED_MAX, 0, NULL, 0, "frames averaged per exposure"},
    {"analogue_gain", V_DOUBLE, F(analogue_gain), PC_ANALOGUE_GAIN_MIN, PC_ANALOGUE_GAIN_MAX, 0, NULL,
     0, "a gain factor"},
    {"capture_timeout_ms", V_U32, F(capture_timeout_ms), 1, 600000, 0, NULL, 0, "milliseconds"},
    {"bins", V_U32, F(bins), PC_BINS_MIN, PC_BINS_MAX, 0, NULL, 0, "annular bins"},
    {"threads", V_U32, F(threads), 1, PC_MAX_THREADS, 0, NULL, 0,
     "threads of the binning and the centre search, 1 (the one-thread reference) to "
     STR(PC_MAX_THREADS)},
    {"modbus_tcp", V_ADDR_PORT, 0, 0, 0, 0, 0, NULL, 0,
     "off, or ADDR:PORT with a numeric IPv4 address or [IPv6] and a port 1 to 65535"},
    {"modbus_unit_id", V_U32, F(modbus_unit_id), 1, 247, 0, NULL, 0, "a Modbus unit id"},
    {"gpio_chip", V_STR, F(gpio_chip), 0, 0, 0, NULL, 0, "a GPIO chip name or /dev path"},
    {"beam_line", V_GPIO_LINE, F(beam_line), 0, 1023, 0, NULL, 0, "none or a line offset"},
    {"beam_active_low", V_BOOL, F(beam_active_low), 0, 0, 0, NULL, 0, "0, 1, true, false, yes or no"},
    {"trigger_line", V_GPIO_LINE, F(trigger_line), 0, 1023, 0, NULL, 0, "none or a line offset"},
    {"status_led_line", V_GPIO_LINE, F(status_led_line), 0, 1023, 0, NULL, 0, "none or a line offset"},
    {"gain_dn_per_e", V_DOUBLE, F(gain_dn_per_e), PC_GAIN_DN_PER_E_MIN_EXCL, PC_GAIN_DN_PER_E_MAX, 1,
     NULL, 0, "DN per electron at gain 1"},
    {"light_settle_us", V_U32, F(light_settle_us), 0, 10000000, 0, NULL, 0, "microseconds"},
    {"output_dir", V_STR, F(output_dir), 0, 0, 0, NULL, 0, "a directory path, printable ASCII"},
    {"light_log", V_STR, F(light_log), 0, 0, 0, NULL, 0, "a file path, printable ASCII"},
    {"label", V_STR, F(label), 0, 0, 0, NULL, 0, "the sample's name, printable ASCII, at most 64 bytes"},
    {"reference_file", V_STR, F(reference_file), 0, 0, 0, NULL, 0,
     "the path of a reference file (phasecam reference --out), printable ASCII"},
    {"drm_card", V_STR, F(drm_card), 0, 0, 0, NULL, 0, "a DRM card's /dev path (/dev/dri/card1)"},
    {"drm_connector", V_STR, F(drm_connector), 0, 0, 0, NULL, 0, "a connector name (HDMI-A-1)"},
    {"light_color", V_STR, F(light_color), 0, 0, 0, NULL, 0, HAL_LIGHT_COLOR_EXPECT},
    {"light_spot_px", V_STR, F(light_spot_px), 0, 0, 0, NULL, 0, HAL_LIGHT_SPOT_EXPECT},
    {"light_colors", V_COLORS, F(light_colors), 0, 0, 0, NULL, 0,
     "a comma-separated list of 1 to 3 different colours of red, green and blue"},
    {"cfa", V_ENUM, F(cfa), 0, 0, 0, cfa_names, 0,
     "auto (the camera's raw format), mono, RGGB, BGGR, GRBG or GBRG"},
    {"hg_fit", V_ENUM, F(hg_fit), 0, 0, 0, hg_fit_names, 0, "weighted or generalised"},
};
#define NKEYS (sizeof keys / sizeof keys[0])
_Static_assert(NKEYS <= FW_BOARD_KEYS_MAX, "raise FW_BOARD_KEYS_MAX");

size_t fw_board_key_count(void) { return NKEYS; }
const char *fw_board_key_name(size_t i) { return i < NKEYS ? keys[i].name : NULL; }

static int key_index(const char *name)
{
    for (size_t i = 0; i < NKEYS; i++)
        if (strcmp(keys[i].name, name) == 0)
            return (int)i;
    return -1;
}

void fw_board_default(struct fw_board *b)
{
    memset(b, 0, sizeof *b);
    b->camera = FW_CAMERA_SIM;
    b->light = FW_LIGHT_SIM;
    b->clock = FW_CLOCK_SIM;
    b->bit_depth = 12;
    b->exposure_us = 20000;
    b->frames_per_exposure = 1;
    b->analogue_gain = 1.0;
    b->capture_timeout_ms = 5000;
    b->bins = 256;
    b->modbus_enabled = 0;
    b->modbus_unit_id = 1;
    snprintf(b->gpio_chip, sizeof b->gpio_chip, "gpiochip0");
    b->beam_line = b->trigger_line = b->status_led_line = FW_BOARD_NO_LINE;
    b->gain_dn_per_e = 0.0;
    snprintf(b->output_dir, sizeof b->output_dir, "out");
    snprintf(b->light_color, sizeof b->light_color, "white");
}

/* One value into its field; msg gets "what was wrong" (the caller adds path, line, expect). */
/* The next item of the comma list v at *c into item (cap bytes), spaces trimmed, in *t; *c moves
 * past it and its comma. An empty or overlong item, or a trailing comma, is an error. */
static int next_item(const char **c, const char *v, char *item, size_t cap, char **t, char *msg,
                     size_t n)
{
    size_t len = strcspn(*c, ",");
    if (len == 0 || len >= cap)
        return fw_errf(-EINVAL, msg, n, "'%s' has an empty or overlong item", v);
    memcpy(item, *c, len);
    item[len] = '\0';
    *t = item;
    while (**t == ' ') (*t)++;
    for (size_t e = strlen(*t); e && (*t)[e - 1] == ' '; e--) (*t)[e - 1] = '\0';
    *c += len;
    if (**c == ',') {
        (*c)++;
        if (!**c) return fw_errf(-EINVAL, msg, n, "'%s' ends with a comma", v);
    }
    return 0;
}

static int set_value(struct fw_board *b, const struct key *k, const char *v, char *msg, size_t n)
{
    char *field = (char *)b + k->off;
    uint64_t u;
    double d;
    switch (k->kind) {
    case V_STR: {
        size_t len = strlen(v);
        if (len >= k->size)
            return fw_errf(-EINVAL, msg, n, "value of %zu bytes is too long", len);
        for (const char *c = v; *c; c++)
            if ((unsigned char)*c < 0x20 || (unsigned char)*c > 0x7e)
                return fw_errf(-EINVAL, msg, n, "byte 0x%02x in the value",
                               (unsigned)(unsigned char)*c);
        memcpy(field, v, len + 1);
        return 0;
    }
    case V_ENUM:
        for (int i = 0; k->names[i]; i++)
            if (strcmp(k->names[i], v) == 0) {
                *(int *)field = i;
                return 0;
            }
        return fw_errf(-EINVAL, msg, n, "'%s' is not a known backend", v);
    case V_U32:
        if (fw_parse_u64(v, UINT32_MAX, &u) || (double)u < k->lo || (double)u > k->hi)
            return fw_errf(-EINVAL, msg, n, "'%s' is not a whole number from %.0f to %.0f", v, k->lo,
                           k->hi);
        *(uint32_t *)field = (uint32_t)u;
        return 0;
    case V_GPIO_LINE:
        if (strcmp(v, "none") == 0) {
            *(int32_t *)field = FW_BOARD_NO_LINE;
            return 0;
        }
        if (fw_parse_u64(v, (uint64_t)k->hi, &u))
            return fw_errf(-EINVAL, msg, n, "'%s' is not none or a line offset 0 to %.0f", v, k->hi);
        *(int32_t *)field = (int32_t)u;
        return 0;
    case V_DOUBLE:
        if (fw_parse_double(v, &d) || d > k->hi || (k->lo_open ? d <= k->lo : d < k->lo))
            return fw_errf(-EINVAL, msg, n, "'%s' is not a number %s %g and at most %g", v,
                           k->lo_open ? "above" : "from", k->lo, k->hi);
        *(double *)field = d;
        return 0;
    case V_BOOL:
        if (!strcmp(v, "1") || !strcmp(v, "true") || !strcmp(v, "yes"))
            *(int *)field = 1;
        else if (!strcmp(v, "0") || !strcmp(v, "false") || !strcmp(v, "no"))
            *(int *)field = 0;
        else
            return fw_errf(-EINVAL, msg, n, "'%s' is not a yes/no value", v);
        return 0;
    case V_EXPOSURES: {
        uint32_t list[FW_MAX_EXPOSURES], count = 0;
        const char *c = v;
        while (*c) {
            char item[32], *t;
            int rc = next_item(&c, v, item, sizeof item, &t, msg, n);
            if (rc) return rc;
            if (fw_parse_u64(t, UINT32_MAX, &u) || (double)u < k->lo || (double)u > k->hi)
                return fw_errf(-EINVAL, msg, n, "'%s' is not a whole number from %.0f to %.0f", t,
                               k->lo, k->hi);
            if (count == FW_MAX_EXPOSURES)
                return fw_errf(-EINVAL, msg, n, "more than %d exposures", FW_MAX_EXPOSURES);
            for (uint32_t i = 0; i < count; i++)
                if (list[i] == (uint32_t)u)
                    return fw_errf(-EINVAL, msg, n, "exposure %s is listed twice", t);
            list[count++] = (uint32_t)u;
        }
        if (count == 0)
            return fw_errf(-EINVAL, msg, n, "no exposure given");
        memcpy(b->exposures_us, list, count * sizeof list[0]);
        b->n_exposures = count;
        return 0;
    }
    case V_COLORS: {
        uint8_t list[FW_MAX_LIGHT_COLORS];
        uint32_t count = 0;
        const char *c = v;
        while (*c) {
            char item[16], *t;
            int rc = next_item(&c, v, item, sizeof item, &t, msg, n);
            if (rc) return rc;
            int which = -1;
            for (int i = 0; i < 3; i++)
                if (strcmp(t, light_color_names[i]) == 0) which = i;
            if (which < 0)
                return fw_errf(-EINVAL, msg, n, "colour '%s' is not red, green or blue", t);
            for (uint32_t i = 0; i < count; i++)
                if (list[i] == which)
                    return fw_errf(-EINVAL, msg, n, "colour %s is listed twice", t);
            if (count == FW_MAX_LIGHT_COLORS)
                return fw_errf(-EINVAL, msg, n, "more than %d colours", FW_MAX_LIGHT_COLORS);
            list[count++] = (uint8_t)which;
        }
        if (count == 0)
            return fw_errf(-EINVAL, msg, n, "no colour given");
        memcpy(b->light_colors, list, count);
        b->n_light_colors = count;
        return 0;
    }
    case V_ADDR_PORT: {
        if (strcmp(v, "off") == 0) {
            b->modbus_enabled = 0;
            b->modbus_host[0] = '\0';
            b->modbus_port = 0;
            return 0;
        }
        char host[64];
        const char *colon = strrchr(v, ':');
        if (!colon)
            return fw_errf(-EINVAL, msg, n, "'%s' has no ':PORT'", v);
        size_t hl = (size_t)(colon - v);
        int af = AF_INET;
        const char *h = v;
        if (hl >= 2 && v[0] == '[' && v[hl - 1] == ']') {
            af = AF_INET6;
            h = v + 1;
            hl -= 2;
        }
        if (hl == 0 || hl >= sizeof host)
            return fw_errf(-EINVAL, msg, n, "'%s' has no usable address before the ':'", v);
        memcpy(host, h, hl);
        host[hl] = '\0';
        unsigned char addr[16];
        if (inet_pton(af, host, addr) != 1)
            return fw_errf(-EINVAL, msg, n, "'%s' is not a numeric %s address", host,
                           af == AF_INET ? "IPv4" : "IPv6");
        if (fw_parse_u64(colon + 1, 65535, &u) || u == 0)
            return fw_errf(-EINVAL, msg, n, "port '%s' is not a number from 1 to 65535", colon + 1);
        b->modbus_enabled = 1;
        memcpy(b->modbus_host, host, hl + 1);
        b->modbus_port = (uint32_t)u;
        return 0;
    }
    }
    return fw_errf(-EINVAL, msg, n, "internal: key kind %d", (int)k->kind);
}

static char *trim(char *s)
{
    while (*s == ' ' || *s == '\t')
        s++;
    size_t n = strlen(s);
    while (n && (s[n - 1] == ' ' || s[n - 1] == '\t' || s[n - 1] == '\r'))
        s[--n] = '\0';
    return s;
}

/* One line (comment already cut). 0, or an error naming the line. */
static int parse_line(struct fw_board *b, char *line, const char *name, unsigned lineno, char *err,
                      size_t err_len)
{
    char *s = trim(line);
    if (!*s)
        return 0;
    char *eq = strchr(s, '=');
    if (!eq)
        return fw_errf(-EINVAL, err, err_len, "%s:%u: '%.40s' is not a setting, expected key = value",
                       name, lineno, s);
    *eq = '\0';
    char *key = trim(s), *val = trim(eq + 1);
    if (!*key)
        return fw_errf(-EINVAL, err, err_len, "%s:%u: no key before '=', expected key = value", name,
                       lineno);
    int ki = key_index(key);
    if (ki < 0) {
        char list[600] = "";
        for (size_t i = 0; i < NKEYS; i++)
            fw_join(list, sizeof list, ", ", keys[i].name);
        return fw_errf(-EINVAL, err, err_len, "%s:%u: unknown key '%.40s', expected one of: %s", name,
                       lineno, key, list);
    }
    const struct key *k = &keys[ki];
    if (b->key_line[ki])
        return fw_errf(-EINVAL, err, err_len,
                       "%s:%u: %s repeated (first set on line %u), expected each key once", name,
                       lineno, k->name, b->key_line[ki]);
    if (!*val)
        return fw_errf(-EINVAL, err, err_len, "%s:%u: %s has no value, expected %s", name, lineno,
                       k->name, k->expect);
    char msg[256];
    if (set_value(b, k, val, msg, sizeof msg))
        return fw_errf(-EINVAL, err, err_len, "%s:%u: %s: %s, expected %s", name, lineno, k->name,
                       msg, k->expect);
    b->key_line[ki] = lineno;
    return 0;
}

static unsigned line_of(const struct fw_board *b, const char *key)
{
    int i = key_index(key);
    return i < 0 ? 0 : b->key_line[i];
}

/* Checks that involve more than one key; the error names the later line. */
static int check_board(const struct fw_board *b, const char *name, char *err, size_t err_len)
{
    for (size_t i = 0; i < NKEYS; i++)
        if (keys[i].required && !b->key_line[i])
            return fw_errf(-EINVAL, err, err_len, "%s: %s is missing, expected a line %s = <%s>",
                           name, keys[i].name, keys[i].name, keys[i].expect);
    unsigned lw = line_of(b, "sensor_width_px"), lh = line_of(b, "sensor_height_px");
    if ((size_t)b->sensor_width_px * b->sensor_height_px > FW_FRAME_MAX_SAMPLES)
        return fw_errf(-EINVAL, err, err_len,
                       "%s:%u: sensor %ux%u is larger than the frame buffers, expected at most %zu "
                       "pixels (%ux%u)", name, lw > lh ? lw : lh, b->sensor_width_px,
                       b->sensor_height_px, FW_FRAME_MAX_SAMPLES, FW_MAX_WIDTH_PX, FW_MAX_HEIGHT_PX);
    unsigned le = line_of(b, "exposure_us"), lt = line_of(b, "capture_timeout_ms");
    if ((uint64_t)b->capture_timeout_ms * 1000u <= b->exposure_us)
        return fw_errf(-EINVAL, err, err_len,
                       "%s:%u: capture_timeout_ms = %u is not longer than exposure_us = %u, expected "
                       "a timeout above the exposure", name, le > lt ? le : lt, b->capture_timeout_ms,
                       b->exposure_us);
    for (uint32_t i = 0; i < b->n_exposures; i++)
        if ((uint64_t)b->capture_timeout_ms * 1000u <= b->exposures_us[i]) {
            unsigned lb = line_of(b, "exposures_us");
            return fw_errf(-EINVAL, err, err_len,
                           "%s:%u: capture_timeout_ms = %u is not longer than the bracket's exposure "
                           "%u us, expected a timeout above every exposure", name,
                           lb > lt ? lb : lt, b->capture_timeout_ms, b->exposures_us[i]);
        }
    /* the pipeline gets the product (fw_board_settings) */
    if (b->gain_dn_per_e * b->analogue_gain > PC_GAIN_DN_PER_E_MAX) {
        unsigned lg = line_of(b, "gain_dn_per_e"), la = line_of(b, "analogue_gain");
        return fw_errf(-EINVAL, err, err_len,
                       "%s:%u: gain_dn_per_e = %g times analogue_gain = %g is %g DN per electron, "
                       "expected a product of at most " STR(PC_GAIN_DN_PER_E_MAX), name,
                       lg > la ? lg : la, b->gain_dn_per_e, b->analogue_gain,
                       b->gain_dn_per_e * b->analogue_gain);
    }
    if (b->light == FW_LIGHT_GPIOD && b->beam_line == FW_BOARD_NO_LINE)
        return fw_errf(-EINVAL, err, err_len, "%s:%u: light = gpiod needs beam_line, expected a "
                       "line offset for the beam's switch", name, line_of(b, "light"));
    /* the projector's pattern (light = drm or sim; the spot is checked against the mode at open) */
    struct hal_light_pattern pattern;
    if (fw_board_light_pattern(b, &pattern, err, err_len)) {
        char why[FW_ERR_MAX];
        snprintf(why, sizeof why, "%s", err);
        const char *k = strstr(why, "light_spot_px") == why ? "light_spot_px" : "light_color";
        return fw_errf(-EINVAL, err, err_len, "%s:%u: %s", name, line_of(b, k), why);
    }
    if (b->n_light_colors && line_of(b, "light_color"))
        return fw_errf(-EINVAL, err, err_len, "%s:%u: light_color and light_colors are both set, "
                       "expected one of them (light_colors sets the colour of each measurement)",
                       name, line_of(b, "light_color") > line_of(b, "light_colors")
                                 ? line_of(b, "light_color") : line_of(b, "light_colors"));
    if (b->n_light_colors && b->reference_file[0])
        return fw_errf(-EINVAL, err, err_len, "%s:%u: light_colors with reference_file: one clear-"
                       "water reference cannot serve several colours, expected one of them", name,
                       line_of(b, "reference_file") > line_of(b, "light_colors")
                           ? line_of(b, "reference_file") : line_of(b, "light_colors"));
    if (b->n_light_colors && b->light != FW_LIGHT_DRM && b->light != FW_LIGHT_SIM)
        return fw_errf(-EINVAL, err, err_len, "%s:%u: light_colors needs a light that shows "
                       "colours, expected light = drm or sim (light = %s)", name,
                       line_of(b, "light_colors"), fw_light_kind_name(b->light));
    const char *ln[3] = {"beam_line", "trigger_line", "status_led_line"};
    int32_t lv[3] = {b->beam_line, b->trigger_line, b->status_led_line};
    for (int i = 0; i < 3; i++)
        for (int j = i + 1; j < 3; j++)
            if (lv[i] != FW_BOARD_NO_LINE && lv[i] == lv[j])
                return fw_errf(-EINVAL, err, err_len,
                               "%s:%u: %s and %s are both line %d, expected different lines", name,
                               line_of(b, ln[j]) > line_of(b, ln[i]) ? line_of(b, ln[j])
                                                                      : line_of(b, ln[i]),
                               ln[i], ln[j], (int)lv[i]);
    return 0;
}

static int parse_stream(FILE *fp, const char *name, struct fw_board *b, char *err, size_t err_len)
{
    fw_board_default(b);
    char line[FW_BOARD_LINE_MAX];
    unsigned lineno = 0;
    for (;;) {
        size_t n = 0;
        int c, comment = 0, any = 0, value_start = 0; /* value_start: '=' and blanks only */
        while ((c = getc(fp)) != EOF && c != '\n') {
            any = 1;
            if (c == '\0')
                return fw_errf(-EINVAL, err, err_len, "%s:%u: NUL byte, expected a text file", name,
                               lineno + 1);
            /* '#' starts a comment, except as a value's first character with no blank after it
             * (light_color = #FF8000) */
            int next = c == '#' && value_start && !comment ? getc(fp) : EOF;
            if (next != EOF)
                ungetc(next, fp);
            if (c == '#' && !(next != EOF && next != ' ' && next != '\t' && next != '\n' &&
                              next != '\r'))
                comment = 1;
            value_start = !comment && (c == '=' || (value_start && (c == ' ' || c == '\t')));
            if (comment)
                continue;
            if (n + 1 >= sizeof line)
                return fw_errf(-EINVAL, err, err_len, "%s:%u: line longer than %d bytes", name,
                               lineno + 1, FW_BOARD_LINE_MAX - 1);
            line[n++] = (char)c;
        }
        if (c == EOF && !any)
            break;
        line[n] = '\0';
        if (++lineno > FW_BOARD_MAX_LINES)
            return fw_errf(-EINVAL, err, err_len, "%s: more than %d lines, expected a board file",
                           name, FW_BOARD_MAX_LINES);
        int rc = parse_line(b, line, name, lineno, err, err_len);
        if (rc)
            return rc;
        if (c == EOF)
            break;
    }
    if (ferror(fp))
        return fw_errf(-EIO, err, err_len, "%s: read error after line %u", name, lineno);
    return check_board(b, name, err, err_len);
}

int fw_board_load(const char *path, struct fw_board *b, char *err, size_t err_len)
{
    FILE *fp = fopen(path, "r");
    if (!fp) {
        int e = errno;
        fw_board_default(b);
        return fw_errf(-e, err, err_len, "cannot open board file %s: %s", path, strerror(e));
    }
    struct stat st;
    if (fstat(fileno(fp), &st) == 0 && S_ISDIR(st.st_mode)) {
        fclose(fp);
        fw_board_default(b);
        return fw_errf(-EISDIR, err, err_len, "board file %s is a directory, expected a file", path);
    }
    int rc = parse_stream(fp, path, b, err, err_len);
    fclose(fp);
    return rc;
}

int fw_board_parse(const char *text, size_t len, const char *name, struct fw_board *b, char *err,
                   size_t err_len)
{
    if (len == 0) {
        /* fmemopen refuses an empty buffer; an empty file still misses its required keys */
        fw_board_default(b);
        return check_board(b, name, err, err_len);
    }
    FILE *fp = fmemopen((void *)text, len, "r");
    if (!fp) {
        int e = errno;
        fw_board_default(b);
        return fw_errf(-e, err, err_len, "%s: cannot read from memory: %s", name, strerror(e));
    }
    int rc = parse_stream(fp, name, b, err, err_len);
    fclose(fp);
    return rc;
}

int fw_board_light_pattern(const struct fw_board *b, struct hal_light_pattern *p, char *err,
                           size_t err_len)
{
    char msg[200];
    hal_light_pattern_default(p);
    if (hal_light_color_parse(b->light_color, p, msg, sizeof msg))
        return fw_errf(-EINVAL, err, err_len, "light_color: %s, expected " HAL_LIGHT_COLOR_EXPECT,
                       msg);
    if (b->light_spot_px[0] && hal_light_spot_parse(b->light_spot_px, p, msg, sizeof msg))
        return fw_errf(-EINVAL, err, err_len, "light_spot_px: %s, expected " HAL_LIGHT_SPOT_EXPECT,
                       msg);
    return 0;
}

void fw_board_settings(const struct fw_board *b, pc_settings *s)
{
    pc_settings_default(s);
    s->depth_mm = b->depth_mm;
    s->pixel_mm = b->pixel_mm;
    s->bins = b->bins;
    /* auto: mono until the camera's first frame says otherwise (measurement.c) */
    s->cfa = b->cfa > 0 && b->cfa - 1 <= PC_CFA_LAST ? b->cfa - 1 : PC_CFA_MONO;
    s->fit_gls = b->hg_fit == 1;
    if (b->gain_dn_per_e > 0.0)
        s->gain_dn_per_e = b->gain_dn_per_e * b->analogue_gain;
}
