/* Board description: which backends, which sensor, which geometry (board/README.md). */
#ifndef BOARD_H
#define BOARD_H

#include <stddef.h>
#include <stdint.h>
#include "fw_config.h"
#include "fw_util.h"
#include "pc.h"

enum fw_camera_kind { FW_CAMERA_SIM = 0, FW_CAMERA_LIBCAMERA, FW_CAMERA_REPLAY, FW_CAMERA_KINDS };
enum fw_light_kind { FW_LIGHT_SIM = 0, FW_LIGHT_GPIOD, FW_LIGHT_RECORD, FW_LIGHT_DRM, FW_LIGHT_KINDS };
enum fw_clock_kind { FW_CLOCK_SIM = 0, FW_CLOCK_SYSTEM, FW_CLOCK_KINDS };

const char *fw_camera_kind_name(int kind);
const char *fw_light_kind_name(int kind);
const char *fw_clock_kind_name(int kind);

#define FW_LABEL_BYTES 65            /* report.h's FW_LABEL_MAX and the NUL */
#define FW_BOARD_NO_LINE (-1) /* a GPIO line that is not wired */
#define FW_BOARD_KEYS_MAX 48

/* light_colors' colours; their numbers are the pipeline's channels (PC_CH_R, _G, _B) */
#define FW_MAX_LIGHT_COLORS 3
enum { FW_LIGHT_RED = 0, FW_LIGHT_GREEN = 1, FW_LIGHT_BLUE = 2 };
const char *fw_light_color_name(uint32_t c);

struct fw_board {
    char name[64];
    char label[FW_LABEL_BYTES];          /* the sample's name for the results; "" = none */
    int camera, light, clock;            /* fw_*_kind */
    char camera_id[256];                 /* backend-specific; "" = the first camera */
    uint32_t sensor_width_px, sensor_height_px;
    uint32_t bit_depth;
    double depth_mm, pixel_mm;
    uint32_t exposure_us;
    uint32_t exposures_us[FW_MAX_EXPOSURES]; /* a bracket; n_exposures 0: just exposure_us */
    uint32_t n_exposures;
    uint32_t frames_per_exposure;        /* frames averaged per exposure */
    double analogue_gain;
    uint32_t capture_timeout_ms;
    uint32_t bins;
    uint32_t threads;                    /* pipeline threads; 0: the machine's cores */
    int modbus_enabled;                  /* 0: modbus_tcp = off */
    char modbus_host[64];                /* numeric IPv4 or IPv6 address */
    uint32_t modbus_port;
    uint32_t modbus_unit_id;
    char gpio_chip[64];
    int32_t beam_line, trigger_line, status_led_line; /* FW_BOARD_NO_LINE if not wired */
    int beam_active_low;
    double gain_dn_per_e;                /* sensor DN per electron at gain 1; 0: pipeline default */
    uint32_t light_settle_us;            /* wait after switching the light */
    char output_dir[256];
    char light_log[256];                 /* light = record: log of its calls; "" = none */
    char reference_file[256];            /* a saved reference serve and run start with; "" = none */
    /* a projector as the light (light = drm; the sim light takes colour and spot too) */
    char drm_card[64];                   /* "" = the first card with display outputs */
    char drm_connector[32];              /* "" = the first connected */
    char light_color[16];                /* white, red, green, blue or #RRGGBB */
    char light_spot_px[40];              /* "X,Y,R": a lit disc on black; "" = the whole frame */
    /* light_colors: the bracket measured once per colour, in this order; 0 = none */
    uint32_t n_light_colors;
    uint8_t light_colors[FW_MAX_LIGHT_COLORS]; /* FW_LIGHT_RED, _GREEN or _BLUE (= PC_CH_*) */
    int cfa;                             /* cfa: FW_CFA_AUTO (0, the camera's), or 1 + a pc_cfa */
    int hg_fit;                          /* 0: weighted (default), 1: generalised least squares */
    uint32_t key_line[FW_BOARD_KEYS_MAX]; /* line each key was set on, 0 = default */
};

void fw_board_default(struct fw_board *b);
/* Reads a board file. 0, or -EINVAL with "path:LINE: what was wrong, expected ..." in err
 * (-errno if it cannot be read). On error *b holds defaults and whatever came before. */
FW_MUST_CHECK int fw_board_load(const char *path, struct fw_board *b, char *err, size_t err_len);
/* The same from memory; name is used in messages. */
FW_MUST_CHECK int fw_board_parse(const char *text, size_t len, const char *name, struct fw_board *b,
                                 char *err, size_t err_len);

/* The pipeline's settings a board implies (defaults for the rest): the one place they are made. */
void fw_board_settings(const struct fw_board *b, pc_settings *s);

/* The board's light_color and light_spot_px as a projector pattern. 0, or -EINVAL with
 * "KEY: what was wrong, expected ..." in err. */
struct hal_light_pattern;
FW_MUST_CHECK int fw_board_light_pattern(const struct fw_board *b, struct hal_light_pattern *p,
                                         char *err, size_t err_len);

/* The key table, for docs and tests. */
size_t fw_board_key_count(void);
const char *fw_board_key_name(size_t i);

#endif
