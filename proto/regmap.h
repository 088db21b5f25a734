/* The register map, written once as a table (regmap.c). The server validates and answers from
 * it, the generator (proto/gen/gen_regmap.c) writes registers.csv, commands.csv and
 * REGISTERS.md from it, and the tests read those files. Nothing here allocates. */
#ifndef REGMAP_H
#define REGMAP_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include "mb_config.h"

/* Where the per-bin tables start: each float table on a multiple of 3000 so the next fits. */
#define MB_TABLE_THETA_ADDR 1000u
#define MB_TABLE_P_ADDR 4000u
#define MB_TABLE_P_ERR_ADDR 7000u
#define MB_TABLE_FLAGS_ADDR 10000u
#define MB_TABLE_VALID_ADDR 1000u
/* Registers (bits) each table of the image holds: one past its last mapped address. A test
 * checks them against mb_table_end(). */
#define MB_IMAGE_DISCRETE (MB_TABLE_VALID_ADDR + MB_MAX_BINS)
#define MB_IMAGE_INPUT (MB_TABLE_FLAGS_ADDR + MB_MAX_BINS)
#define MB_IMAGE_HOLDING (MB_RESULT_CHANNEL_ADDR + 1u)
/* fault_text (input 20-83): registers, and the characters they hold */
#define MB_FAULT_TEXT_ADDR 20u
#define MB_FAULT_TEXT_REGS 64u
#define MB_FAULT_TEXT_CHARS 128 /* no suffix: it is printed with STR() */
_Static_assert(MB_FAULT_TEXT_CHARS == 2 * MB_FAULT_TEXT_REGS, "two characters per register");
/* light_color (holding 33-34): 0xRRGGBB in a uint32, 0x000001 to 0xFFFFFF (black never lights) */
#define MB_LIGHT_COLOR_ADDR 33u
#define MB_LIGHT_COLOR_MAX 16777215 /* 0xFFFFFF; no suffix: it is printed with STR() */
/* label (holding 35-66): the sample's name, ASCII as fault_text, latched with measure */
#define MB_LABEL_ADDR 35u
#define MB_LABEL_REGS 32u
#define MB_LABEL_CHARS 64 /* no suffix: it is printed with STR() */
_Static_assert(MB_LABEL_CHARS == 2 * MB_LABEL_REGS, "two characters per register");
/* result_channel (holding 67): which channel of a colour result the tables show */
#define MB_RESULT_CHANNEL_ADDR (MB_LABEL_ADDR + MB_LABEL_REGS)

enum mb_table { MB_COIL = 0, MB_DISCRETE, MB_INPUT, MB_HOLDING, MB_TABLES };
/* 32-bit types take two registers, high word first (ABCD); floats are IEEE-754 binary32. */
/* MB_ASCII: text, two characters per register, the first in the high byte, NUL-padded. */
enum mb_type { MB_BIT = 0, MB_U16, MB_U32, MB_F32, MB_ASCII };
enum mb_access { MB_RO = 0, MB_RW };
/* What a write must satisfy beyond its type. */
enum mb_check {
    MB_CHECK_NONE = 0,   /* any value */
    MB_CHECK_RANGE,      /* min <= v <= max (min < v if min_open) */
    MB_CHECK_COMMAND,    /* one of the command codes */
    MB_CHECK_TEXT        /* MB_ASCII: each byte printable ASCII (0x20-0x7E) or NUL */
};

/* Every entry, in table and address order. */
enum mb_reg_id {
    /* input registers: identity */
    MB_R_MAGIC = 0,
    MB_R_MAP_VERSION,
    MB_R_FW_VERSION,
    MB_R_MAX_BINS,
    /* input registers: status */
    MB_R_STATUS,
    MB_R_ERROR_CODE,
    MB_R_PROGRESS_PCT,
    MB_R_COMMAND_ACK,
    MB_R_UPTIME_S,
    MB_R_CONNECTIONS,
    MB_R_FAULT_TEXT,
    /* input registers: result */
    MB_R_RESULT_SEQ,
    MB_R_BINS,
    MB_R_N_VALID,
    MB_R_RESULT_INFO,
    MB_R_GLOBAL_FLAGS,
    MB_R_HG_G,
    MB_R_HG_G_ERR,
    MB_R_HG_CHI2_RED,
    MB_R_ST_PER_MM,
    MB_R_CENTER_X_PX,
    MB_R_CENTER_Y_PX,
    MB_R_DURATION_MS,
    MB_R_SS_PER_MM,
    MB_R_CHANNELS,       /* colour (issue 11): new addresses, a mono client's unchanged */
    MB_R_CHANNEL,
    MB_R_THETA_DEG,
    MB_R_P,
    MB_R_P_ERR,
    MB_R_FLAGS,
    /* discrete inputs */
    MB_R_BUSY,
    MB_R_DONE,
    MB_R_FAULT,
    MB_R_REFERENCE_VALID,
    MB_R_RESULT_VALID,
    MB_R_VALID,
    /* holding registers: command */
    MB_R_COMMAND,
    MB_R_COMMAND_SEQ,
    MB_R_COMMAND_ACK_H,
    /* holding registers: settings */
    MB_R_DEPTH_MM,
    MB_R_PIXEL_MM,
    MB_R_BIN_COUNT,
    MB_R_FRAMES_AVERAGED,
    MB_R_EXPOSURE_COUNT,
    MB_R_EXPOSURES_US,
    MB_R_LIGHT_COLOR,
    MB_R_LABEL,
    MB_R_RESULT_CHANNEL, /* colour (issue 11), after the settings */
    MB_R_COUNT
};

struct mb_reg {
    const char *name;
    enum mb_table table;
    uint16_t address;       /* first register (or bit), 0-based on the wire */
    uint16_t elements;      /* 1 for a value, N for a per-bin table */
    enum mb_type type;
    enum mb_access access;
    enum mb_check check;
    double min, max;        /* MB_CHECK_RANGE */
    int min_open;           /* 1: min itself is refused */
    const char *unit;
    const char *description;
};

extern const struct mb_reg mb_regs[MB_R_COUNT];

/* Registers (or bits) one element takes, and the whole entry. */
unsigned mb_type_words(enum mb_type t);
unsigned mb_reg_span(const struct mb_reg *r);
/* The entry holding this address of this table, or NULL (unmapped). */
const struct mb_reg *mb_reg_at(enum mb_table t, uint32_t address);
/* One past the highest mapped address of a table (0: the table is empty). */
uint32_t mb_table_end(enum mb_table t);

const char *mb_table_name(enum mb_table t);   /* coil, discrete, input, holding */
const char *mb_type_name(enum mb_type t);     /* bit, uint16, uint32, float32, ascii */
/* The 1-based reference integrators know: 000001, 100001, 300001, 400001 + address. */
uint32_t mb_reference(enum mb_table t, uint32_t address);

/* ---- the status register (input 10) ---- */
enum mb_state { MB_STATE_IDLE = 0, MB_STATE_CAPTURING, MB_STATE_PROCESSING, MB_STATE_DONE,
                MB_STATE_FAULT, MB_STATES };
#define MB_STATUS_STATE_MASK 0x000Fu
enum {
    MB_STATUS_BUSY = 1u << 4,
    MB_STATUS_DONE = 1u << 5,
    MB_STATUS_FAULT = 1u << 6,
    MB_STATUS_REFERENCE_VALID = 1u << 7,
    MB_STATUS_RESULT_VALID = 1u << 8,
    MB_STATUS_READ_ONLY = 1u << 9
};
/* result_info (input 103) */
enum {
    MB_RESULT_FIT_OK = 1u << 0,
    MB_RESULT_ST_KNOWN = 1u << 1,
    MB_RESULT_REFERENCE_USED = 1u << 2,
    MB_RESULT_ABSOLUTE_OK = 1u << 3
};

struct mb_named {
    const char *name;
    uint16_t code;          /* a command or error code, a state, or a bit number */
    const char *description;
};

enum mb_command_code { MB_CMD_MEASURE = 1, MB_CMD_CAPTURE_REFERENCE = 2, MB_CMD_ABORT = 3,
                       MB_CMD_RESET = 4 };
enum mb_error_code { MB_ERR_NONE = 0, MB_ERR_SETTINGS = 1, MB_ERR_DEVICE = 2, MB_ERR_TIMEOUT = 3,
                     MB_ERR_NO_DATA = 4, MB_ERR_ABORTED = 5, MB_ERR_NO_REFERENCE = 6,
                     MB_ERR_INTERNAL = 7, MB_ERR_STORAGE = 8, MB_ERR_SHORT_FRAME = 9,
                     MB_ERR_CORRUPT_FRAME = 10, MB_ERR_CAMERA_GONE = 11, MB_ERR_LIGHT_SWITCH = 12,
                     MB_ERR_LIGHT_READBACK = 13 };

extern const struct mb_named mb_commands[];
extern const size_t mb_command_count;
extern const struct mb_named mb_errors[];
extern const size_t mb_error_count;
extern const struct mb_named mb_states[];
extern const size_t mb_state_count;
extern const struct mb_named mb_status_bits[];
extern const size_t mb_status_bit_count;
extern const struct mb_named mb_result_info_bits[];
extern const size_t mb_result_info_bit_count;

/* The command named by code, or NULL. */
const struct mb_named *mb_command_find(uint16_t code);

/* ---- generated files (regmap_doc.c) ---- */
/* registers.csv: one line per entry. 0 or -EIO. */
int mb_write_registers_csv(FILE *fp);
/* commands.csv: name,code */
int mb_write_commands_csv(FILE *fp);
/* REGISTERS.md: the map for integrators */
int mb_write_registers_md(FILE *fp);

#endif
