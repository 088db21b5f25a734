/* Command-line parsing for phasecam's subcommands. Parsers see the arguments after the
 * subcommand's name, never exit, and say what was wrong with which flag. */
#ifndef CLI_H
#define CLI_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include "fw_config.h"
#include "fw_util.h"

/* One input file: FILE or FILE:EXPOSURE_US. */
struct fw_input {
    const char *path;
    uint32_t exposure_us;    /* 0: not given */
};
struct fw_input_list {
    struct fw_input item[FW_MAX_INPUTS];
    char path_buf[FW_MAX_INPUTS][512]; /* paths cut before ':EXPOSURE_US' */
    uint32_t n;
};

struct fw_measure_args {
    const char *frame_path, *dark_path; /* the first --frame and --dark */
    struct fw_input_list frames, darks, references; /* every --frame, --dark, --reference */
    const char *reference_in, *reference_out;      /* a saved reference to use / to write */
    const char *tabphase_path, *beta_path;         /* Mitsuba tabphase XML; beta CSV */
    double depth_mm, pixel_mm;
    int center_given;
    double center_px[2];     /* x, y in the pixel-corner frame */
    int bins_given;
    uint32_t bins;
    const char *csv_path, *json_path, *svg_path; /* NULL: not written */
    int st_given;
    double st_per_mm;
    const char *label;       /* the sample's name; NULL: none */
    const char *cfa_name;    /* --cfa as given; NULL: the first frame's CFA pattern (raw), else mono */
    int cfa;                 /* pc_cfa from it (PC_CFA_MONO when not given) */
    int threads_given;
    uint32_t threads;        /* --threads: pipeline threads (not given: the machine's cores) */
    int help;                /* --help seen: print usage, nothing else parsed */
};

/* "mono", "RGGB", "BGGR", "GRBG" or "GBRG" (exactly) to its pc_cfa; -1 for anything else. */
int fw_cfa_parse(const char *name);
#define FW_CFA_EXPECT "mono, RGGB, BGGR, GRBG or GBRG"

/* The commands, as error messages list them. */
#define FW_COMMANDS "measure, simulate, run, reference, serve, light, light-latency"

struct fw_simulate_args {
    const char *scene_path, *out_dir;
    int seed_given;
    uint64_t seed;
    int exposure_given;
    uint32_t exposure_us;       /* replaces the scene's when given */
    int help;
};

struct fw_run_args {
    const char *board_path, *scene_path, *out_dir; /* scene, out: NULL if not given */
    const char *reference_in;     /* a saved reference (phasecam reference) */
    const char *reference_scene;  /* sim: capture the reference from this clear-water scene first */
    int bins_given;
    uint32_t bins;
    const char *label;            /* the sample's name; NULL: none */
    int help;
};

/* 0, or -EINVAL with "--flag 'value': what was wrong, expected ..." in err. Flags take their
 * value as the next argument or after '='. */
FW_MUST_CHECK int fw_cli_parse_measure(int argc, char *const argv[], struct fw_measure_args *a,
                                       char *err, size_t err_len);
FW_MUST_CHECK int fw_cli_parse_simulate(int argc, char *const argv[], struct fw_simulate_args *a,
                                        char *err, size_t err_len);
/* phasecam reference: captures the clear-water reference through the board and saves it. */
struct fw_reference_args {
    const char *board_path, *scene_path, *out_path;
    int help;
};
FW_MUST_CHECK int fw_cli_parse_reference(int argc, char *const argv[], struct fw_reference_args *a,
                                         char *err, size_t err_len);

FW_MUST_CHECK int fw_cli_parse_run(int argc, char *const argv[], struct fw_run_args *a, char *err,
                                   size_t err_len);

/* phasecam serve: the Modbus server (firmware/serve.c). Strings are checked by the parser
 * (proto/mb_server.h's parsers) and parsed again by the server. */
struct fw_serve_args {
    const char *board_path, *scene_path;  /* scene: NULL if not given */
    const char *listen;                   /* ADDR:PORT (port 0: any free one); NULL: the board's */
    const char *rtu_device;               /* NULL: no RTU */
    const char *rtu_baud, *rtu_parity, *rtu_de; /* NULL: 19200, even, auto */
    const char *allow;                    /* client allowlist; NULL: any client */
    const char *reference_in;             /* a saved reference to start with */
    const char *out_dir;                  /* result sets go here; NULL: none written */
    const char *http;                     /* the status page's [ADDR:]PORT; NULL: none */
    int read_only;
    int max_connections_given, idle_timeout_given, byte_timeout_given;
    uint32_t max_connections, idle_timeout_ms, byte_timeout_ms;
    int help;
};
FW_MUST_CHECK int fw_cli_parse_serve(int argc, char *const argv[], struct fw_serve_args *a,
                                     char *err, size_t err_len);

/* Usage of one subcommand ("measure", "simulate", "run"), or of all with NULL. 0, or -EINVAL
 * for an unknown subcommand. */
int fw_cli_usage(FILE *fp, const char *command);

#endif
