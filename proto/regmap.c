/* THE register map. Change it here, then `make regmap` to regenerate registers.csv,
 * commands.csv and REGISTERS.md (a test fails while they are stale); raise MB_MAP_VERSION
 * when an address, a type or a meaning changes. */
#include "regmap.h"

#include <math.h>
#include <string.h>
#include "pc_limits.h"

#define XSTR(x) #x
#define STR(x) XSTR(x)

/* The float registers' bounds must be exact in float32, so a client's value at a bound is
 * what the pipeline checks; the 16-bit ones must fit. The bounds are integer literals
 * (pc_limits.h), exact in float32 up to 2^24 (a static assertion takes no floating point,
 * C11 6.6, and clang holds to it); test_proto checks each in float32 at run time. */
#define EXACT_IN_F32(x) ((x) >= -(1L << 24) && (x) <= (1L << 24))
_Static_assert(EXACT_IN_F32(PC_DEPTH_MM_MIN_EXCL) && EXACT_IN_F32(PC_DEPTH_MM_MAX),
               "depth bounds not exact in float32");
_Static_assert(EXACT_IN_F32(PC_PIXEL_MM_MIN_EXCL) && EXACT_IN_F32(PC_PIXEL_MM_MAX),
               "pixel bounds not exact in float32");
_Static_assert(PC_BINS_MAX <= 65535 && PC_FRAMES_AVERAGED_MAX <= 65535 && PC_EXPOSURES_MAX <= 65535,
               "a uint16 register holds the range");
_Static_assert(PC_EXPOSURE_US_MAX <= 4294967295u, "a uint32 register holds the exposure");

#define TABLE_THETA MB_TABLE_THETA_ADDR
#define TABLE_P MB_TABLE_P_ADDR
#define TABLE_P_ERR MB_TABLE_P_ERR_ADDR
#define TABLE_FLAGS MB_TABLE_FLAGS_ADDR

#define R(id, nm, tbl, addr, n, ty, acc, unit, desc) \
    [id] = {nm, tbl, addr, n, ty, acc, MB_CHECK_NONE, 0, 0, 0, unit, desc}
#define W(id, nm, addr, n, ty, lo, hi, open, unit, desc) \
    [id] = {nm, MB_HOLDING, addr, n, ty, MB_RW, MB_CHECK_RANGE, lo, hi, open, unit, desc}

const struct mb_reg mb_regs[MB_R_COUNT] = {
    R(MB_R_MAGIC, "magic", MB_INPUT, 0, 1, MB_U32, MB_RO, "",
      "0x5043414D (ASCII PCAM): this is a phasecam register map"),
    R(MB_R_MAP_VERSION, "map_version", MB_INPUT, 2, 1, MB_U16, MB_RO, "",
      "version of this register map (" STR(MB_MAP_VERSION) ")"),
    R(MB_R_FW_VERSION, "fw_version", MB_INPUT, 3, 1, MB_U32, MB_RO, "",
      "firmware version: major << 16 | minor << 8 | patch"),
    R(MB_R_MAX_BINS, "max_bins", MB_INPUT, 5, 1, MB_U16, MB_RO, "bins",
      "entries each per-bin table holds (" STR(MB_MAX_BINS) ")"),

    R(MB_R_STATUS, "status", MB_INPUT, 10, 1, MB_U16, MB_RO, "",
      "bits 0-3: state; bit 4 busy, 5 done, 6 fault, 7 reference_valid, 8 result_valid, "
      "9 read_only (see the status table)"),
    R(MB_R_ERROR_CODE, "error_code", MB_INPUT, 11, 1, MB_U16, MB_RO, "",
      "why the last command failed (see the error table); 0 once a command succeeds or on reset"),
    R(MB_R_PROGRESS_PCT, "progress_pct", MB_INPUT, 12, 1, MB_U16, MB_RO, "%",
      "progress of the running measurement, 0 to 100"),
    R(MB_R_COMMAND_ACK, "command_ack", MB_INPUT, 13, 1, MB_U16, MB_RO, "",
      "command_seq of the last command taken"),
    R(MB_R_UPTIME_S, "uptime_s", MB_INPUT, 14, 1, MB_U32, MB_RO, "s",
      "seconds since the server started"),
    R(MB_R_CONNECTIONS, "connections", MB_INPUT, 16, 1, MB_U16, MB_RO, "",
      "Modbus TCP connections open now"),
    R(MB_R_FAULT_TEXT, "fault_text", MB_INPUT, MB_FAULT_TEXT_ADDR, MB_FAULT_TEXT_REGS, MB_ASCII,
      MB_RO, "", "why the last command failed, in words (the server log's line): printable ASCII, "
      "two characters per register, the first in the high byte, NUL-padded, cut at "
      STR(MB_FAULT_TEXT_CHARS) " characters (the log has it whole); all NUL while error_code is 0"),

    R(MB_R_RESULT_SEQ, "result_seq", MB_INPUT, 100, 1, MB_U16, MB_RO, "",
      "raised (mod 65536) each time a new result is published; read it before and after "
      "the tables: equal values mean one whole result"),
    R(MB_R_BINS, "bins", MB_INPUT, 101, 1, MB_U16, MB_RO, "bins",
      "bins in the result; table entries from here on are NaN / 0"),
    R(MB_R_N_VALID, "n_valid", MB_INPUT, 102, 1, MB_U16, MB_RO, "bins", "bins marked valid"),
    R(MB_R_RESULT_INFO, "result_info", MB_INPUT, 103, 1, MB_U16, MB_RO, "",
      "bit 0 fit_ok, 1 st_known, 2 reference_used, 3 absolute_ok (see the result_info table)"),
    R(MB_R_GLOBAL_FLAGS, "global_flags", MB_INPUT, 104, 1, MB_U32, MB_RO, "",
      "the pipeline's global flags (PC_GFLAG_*): 1 no_beam, 2 center_outside, 4 all_saturated, "
      "8 no_halo, 16 fit_failed, 32 too_few_radii, 64 too_clear, 128 too_turbid, 256 ms_thick, "
      "512 ms_corrected, 1024 spot_saturated, 2048 fit_at_bound, 4096 fit_poor, "
      "8192 dark_above_frame, 16384 slant_uncorrected, 32768 dense_defects, "
      "65536 looks_like_mosaic"),
    R(MB_R_HG_G, "hg_g", MB_INPUT, 106, 1, MB_F32, MB_RO, "",
      "fitted Henyey-Greenstein asymmetry g; NaN when the fit failed"),
    R(MB_R_HG_G_ERR, "hg_g_err", MB_INPUT, 108, 1, MB_F32, MB_RO, "",
      "1-sigma uncertainty of hg_g, from the bins' covariance, with the multiple-scattering "
      "correction's systematic when there is one; NaN when the fit failed"),
    R(MB_R_HG_CHI2_RED, "hg_chi2_red", MB_INPUT, 110, 1, MB_F32, MB_RO, "",
      "reduced chi-square of the HG fit; NaN when the fit failed"),
    R(MB_R_ST_PER_MM, "st_per_mm", MB_INPUT, 112, 1, MB_F32, MB_RO, "1/mm",
      "extinction of the medium (beyond water's), measured against the clear-water reference "
      "(result_info bit 1), else NaN"),
    R(MB_R_CENTER_X_PX, "center_x_px", MB_INPUT, 114, 1, MB_F32, MB_RO, "px",
      "beam centre x, pixel-corner frame"),
    R(MB_R_CENTER_Y_PX, "center_y_px", MB_INPUT, 116, 1, MB_F32, MB_RO, "px",
      "beam centre y, pixel-corner frame"),
    R(MB_R_DURATION_MS, "duration_ms", MB_INPUT, 118, 1, MB_U32, MB_RO, "ms",
      "time the measurement took, capture and processing"),
    R(MB_R_SS_PER_MM, "ss_per_mm", MB_INPUT, 120, 1, MB_F32, MB_RO, "1/mm",
      "scattering coefficient from the absolute scale (result_info bit 3), else NaN"),
    /* colour (issue 11): one result per channel of a Bayer sensor; the header and the tables
     * above show one channel at a time, chosen by result_channel (three sets of tables would
     * triple the map, and a mono client would have to learn new addresses) */
    R(MB_R_CHANNELS, "channels", MB_INPUT, 122, 1, MB_U16, MB_RO, "",
      "channels in the result: 1 (mono), 3 (a colour sensor: 0 r, 1 g, 2 b), or one per colour of "
      "the board's light_colors (channel k its k-th colour)"),
    R(MB_R_CHANNEL, "channel", MB_INPUT, 123, 1, MB_U16, MB_RO, "",
      "the channel the result header (100-121) and the tables hold now: result_channel when "
      "channels is more than 1 and it is below channels, else 0"),
    R(MB_R_THETA_DEG, "theta_deg", MB_INPUT, TABLE_THETA, MB_MAX_BINS, MB_F32, MB_RO, "deg",
      "scattering angle of each bin centre; NaN past bins"),
    R(MB_R_P, "p", MB_INPUT, TABLE_P, MB_MAX_BINS, MB_F32, MB_RO, "",
      "phase function of each bin (integral over the sphere 4 pi); NaN past bins"),
    R(MB_R_P_ERR, "p_err", MB_INPUT, TABLE_P_ERR, MB_MAX_BINS, MB_F32, MB_RO, "",
      "1-sigma uncertainty of p: noise and, when ms_corrected, the correction's systematic "
      "(the same sign in every bin) in quadrature; NaN past bins"),
    R(MB_R_FLAGS, "flags", MB_INPUT, TABLE_FLAGS, MB_MAX_BINS, MB_U16, MB_RO, "",
      "per-bin flags (PC_FLAG_*): 1 in_spot, 2 beyond_frame, 4 low_snr, 8 few_pixels, "
      "16 not_positive, 32 saturated, 64 edge_of_fit, 128 unresolved, 512 ms_dominated; 0 past bins"),

    R(MB_R_BUSY, "busy", MB_DISCRETE, 0, 1, MB_BIT, MB_RO, "", "a command is running (status bit 4)"),
    R(MB_R_DONE, "done", MB_DISCRETE, 1, 1, MB_BIT, MB_RO, "", "state is done (status bit 5)"),
    R(MB_R_FAULT, "fault", MB_DISCRETE, 2, 1, MB_BIT, MB_RO, "", "state is fault (status bit 6)"),
    R(MB_R_REFERENCE_VALID, "reference_valid", MB_DISCRETE, 3, 1, MB_BIT, MB_RO, "",
      "a clear-water reference is stored (status bit 7)"),
    R(MB_R_RESULT_VALID, "result_valid", MB_DISCRETE, 4, 1, MB_BIT, MB_RO, "",
      "a result has been published (status bit 8)"),
    R(MB_R_VALID, "valid", MB_DISCRETE, MB_TABLE_VALID_ADDR, MB_MAX_BINS, MB_BIT, MB_RO, "",
      "1: the bin's p is usable; 0 past bins"),

    [MB_R_COMMAND] = {"command", MB_HOLDING, 0, 1, MB_U16, MB_RW, MB_CHECK_COMMAND, 0, 0, 0, "",
                      "write a command code (see commands.csv) to run it; reads the last one taken. "
                      "Write command_seq first or in the same request"},
    [MB_R_COMMAND_SEQ] = {"command_seq", MB_HOLDING, 1, 1, MB_U16, MB_RW, MB_CHECK_NONE, 0, 0, 0,
                          "", "any value; copied to command_ack when the command is taken"},
    R(MB_R_COMMAND_ACK_H, "command_ack_h", MB_HOLDING, 2, 1, MB_U16, MB_RO, "",
      "command_ack again, so one read of holding 0-2 shows command, command_seq, command_ack"),
    W(MB_R_DEPTH_MM, "depth_mm", 10, 1, MB_F32, PC_DEPTH_MM_MIN_EXCL, PC_DEPTH_MM_MAX, 1, "mm",
      "beam path in the medium, top surface to screen (above " STR(PC_DEPTH_MM_MIN_EXCL)
      ", at most " STR(PC_DEPTH_MM_MAX) ")"),
    W(MB_R_PIXEL_MM, "pixel_mm", 12, 1, MB_F32, PC_PIXEL_MM_MIN_EXCL, PC_PIXEL_MM_MAX, 1, "mm",
      "screen length one pixel spans (above " STR(PC_PIXEL_MM_MIN_EXCL) ", at most "
      STR(PC_PIXEL_MM_MAX) ")"),
    W(MB_R_BIN_COUNT, "bin_count", 14, 1, MB_U16, PC_BINS_MIN, PC_BINS_MAX, 0, "bins",
      "annular bins of the next measurement (" STR(PC_BINS_MIN) " to " STR(PC_BINS_MAX) ")"),
    W(MB_R_FRAMES_AVERAGED, "frames_averaged", 15, 1, MB_U16, PC_FRAMES_AVERAGED_MIN,
      MB_MAX_FRAMES_AVERAGED, 0, "frames",
      "dark/frame pairs averaged per exposure (" STR(PC_FRAMES_AVERAGED_MIN) " to "
      STR(MB_MAX_FRAMES_AVERAGED) ")"),
    W(MB_R_EXPOSURE_COUNT, "exposure_count", 16, 1, MB_U16, PC_EXPOSURES_MIN, MB_MAX_EXPOSURES, 0, "",
      "exposures in the bracket (" STR(PC_EXPOSURES_MIN) " to " STR(MB_MAX_EXPOSURES)
      "): exposures_us[0 .. exposure_count-1] are used"),
    W(MB_R_EXPOSURES_US, "exposures_us", 17, MB_MAX_EXPOSURES, MB_U32, PC_EXPOSURE_US_MIN,
      PC_EXPOSURE_US_MAX, 0, "us",
      "exposure bracket, each " STR(PC_EXPOSURE_US_MIN) " to " STR(PC_EXPOSURE_US_MAX)
      " us; the ones used must differ"),
    W(MB_R_LIGHT_COLOR, "light_color", MB_LIGHT_COLOR_ADDR, 1, MB_U32, 1, MB_LIGHT_COLOR_MAX, 0, "",
      "colour the light shows when on, 0xRRGGBB (red in bits 23-16, green 15-8, blue 7-0): "
      "0xFFFFFF white, 0xFF0000 red, 0x00FF00 green, 0x0000FF blue; 1 to 0xFFFFFF (black is "
      "refused). Starts as the board's light_color; applied to the light before the next "
      "measure or capture_reference; a light of one colour (light = gpiod, record) takes only "
      "the board's (another refuses the command with error_code settings); measure refuses a "
      "colour other than the one its reference was taken under (a loaded one: the board's)"),
    [MB_R_LABEL] = {"label", MB_HOLDING, MB_LABEL_ADDR, MB_LABEL_REGS, MB_ASCII, MB_RW,
                    MB_CHECK_TEXT, 0, 0, 0, "",
                    "the sample's name for the next measure's result set (JSON, plot): ASCII as "
                    "fault_text, two characters per register, the first in the high byte, at most "
                    STR(MB_LABEL_CHARS) " characters, NUL-padded to the end of the block (all NUL: "
                    "no label); a byte other than printable ASCII or NUL is refused (exception 03), "
                    "a character after the first NUL refuses measure (error_code settings). Starts "
                    "as the board's label"},

    W(MB_R_RESULT_CHANNEL, "result_channel", MB_RESULT_CHANNEL_ADDR, 1, MB_U16, 0, 2, 0, "",
      "which channel of a colour result the header and tables show (0 r, 1 g, 2 b; a light_colors "
      "result: its k-th colour); takes effect "
      "at once, result_seq unchanged: read channel with the tables to know which one came; a mono "
      "result shows its one channel whatever this says. A selector rather than three sets of "
      "tables: the map keeps its size and a mono PLC's addresses do not move"),
};

unsigned mb_type_words(enum mb_type t) { return t == MB_U32 || t == MB_F32 ? 2u : 1u; }
unsigned mb_reg_span(const struct mb_reg *r) { return r->elements * mb_type_words(r->type); }

const struct mb_reg *mb_reg_at(enum mb_table t, uint32_t address)
{
    for (size_t i = 0; i < MB_R_COUNT; i++) {
        const struct mb_reg *r = &mb_regs[i];
        if (r->table == t && address >= r->address && address < r->address + mb_reg_span(r))
            return r;
    }
    return NULL;
}

uint32_t mb_table_end(enum mb_table t)
{
    uint32_t end = 0;
    for (size_t i = 0; i < MB_R_COUNT; i++)
        if (mb_regs[i].table == t && mb_regs[i].address + mb_reg_span(&mb_regs[i]) > end)
            end = mb_regs[i].address + mb_reg_span(&mb_regs[i]);
    return end;
}

const char *mb_table_name(enum mb_table t)
{
    static const char *const n[MB_TABLES] = {"coil", "discrete", "input", "holding"};
    return (unsigned)t < MB_TABLES ? n[t] : "?";
}

const char *mb_type_name(enum mb_type t)
{
    static const char *const n[] = {"bit", "uint16", "uint32", "float32", "ascii"};
    return (unsigned)t <= MB_ASCII ? n[t] : "?";
}

uint32_t mb_reference(enum mb_table t, uint32_t address)
{
    static const uint32_t base[MB_TABLES] = {1, 100001, 300001, 400001};
    return base[t] + address;
}

const struct mb_named mb_commands[] = {
    {"measure", MB_CMD_MEASURE,
     "capture and process one measurement with the settings in holding 10-66 (latched now); "
     "idle, done or fault -> capturing -> processing -> done (a new result) or fault"},
    {"capture_reference", MB_CMD_CAPTURE_REFERENCE,
     "capture the clear-water reference with the same settings; later measurements subtract it"},
    {"abort", MB_CMD_ABORT,
     "stop the running command at its next capture (light off; state idle, error_code aborted); "
     "without one, nothing happens"},
    {"reset", MB_CMD_RESET, "done or fault -> idle, error_code 0; the last result stays readable"},
};
const size_t mb_command_count = sizeof mb_commands / sizeof mb_commands[0];

const struct mb_named mb_errors[] = {
    {"none", MB_ERR_NONE, "no error"},
    {"settings", MB_ERR_SETTINGS,
     "the settings cannot be measured with (e.g. two equal exposures in the bracket)"},
    {"device", MB_ERR_DEVICE, "the camera, the light or the clock failed in a way no code below names"},
    {"timeout", MB_ERR_TIMEOUT, "a capture took longer than its timeout"},
    {"no_data", MB_ERR_NO_DATA, "no beam found in the frame, or not one valid bin"},
    {"aborted", MB_ERR_ABORTED, "stopped by the abort command or by a shutdown"},
    {"no_reference", MB_ERR_NO_REFERENCE, "the reference could not be captured"},
    {"internal", MB_ERR_INTERNAL, "anything else; the server's log says what"},
    {"storage", MB_ERR_STORAGE,
     "the result is published here but its result set could not be written (a full disk, a "
     "read-only folder: the log says which); the earlier sets on disk are kept"},
    {"short_frame", MB_ERR_SHORT_FRAME, "the camera delivered a frame smaller than configured"},
    {"corrupt_frame", MB_ERR_CORRUPT_FRAME,
     "the camera delivered samples above its bit depth's largest value"},
    {"camera_gone", MB_ERR_CAMERA_GONE, "the camera vanished (unplugged, its driver gone)"},
    {"light_switch", MB_ERR_LIGHT_SWITCH, "the light refused to switch"},
    {"light_readback", MB_ERR_LIGHT_READBACK, "the light switched but reads back the other state"},
};
const size_t mb_error_count = sizeof mb_errors / sizeof mb_errors[0];

const struct mb_named mb_states[] = {
    {"idle", MB_STATE_IDLE, "ready for a command"},
    {"capturing", MB_STATE_CAPTURING, "frames are being captured (busy)"},
    {"processing", MB_STATE_PROCESSING, "the pipeline runs on the captured frames (busy)"},
    {"done", MB_STATE_DONE, "the last command succeeded; a new result or reference is published"},
    {"fault", MB_STATE_FAULT, "the last command failed; error_code says why"},
};
const size_t mb_state_count = sizeof mb_states / sizeof mb_states[0];
_Static_assert(sizeof mb_states / sizeof mb_states[0] == MB_STATES, "one row per state");

const struct mb_named mb_status_bits[] = {
    {"busy", 4, "capturing or processing"},
    {"done", 5, "state is done"},
    {"fault", 6, "state is fault"},
    {"reference_valid", 7, "a clear-water reference is stored"},
    {"result_valid", 8, "a result has been published since the start"},
    {"read_only", 9, "the server refuses every write (serve --read-only)"},
};
const size_t mb_status_bit_count = sizeof mb_status_bits / sizeof mb_status_bits[0];

const struct mb_named mb_result_info_bits[] = {
    {"fit_ok", 0, "the HG fit converged: hg_g, hg_g_err, hg_chi2_red hold numbers"},
    {"st_known", 1, "st_per_mm holds the measured extinction"},
    {"reference_used", 2, "a clear-water reference was used"},
    {"absolute_ok", 3, "the direct spot was measured: ss_per_mm holds the absolute scale"},
};
const size_t mb_result_info_bit_count = sizeof mb_result_info_bits / sizeof mb_result_info_bits[0];

const struct mb_named *mb_command_find(uint16_t code)
{
    for (size_t i = 0; i < mb_command_count; i++)
        if (mb_commands[i].code == code)
            return &mb_commands[i];
    return NULL;
}
