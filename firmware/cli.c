/* Option tables and one parser for all subcommands. */
#include "cli.h"
#include "light_latency.h"

#include <errno.h>
#include <stdint.h>
#include <string.h>
#include "fw_config.h"
#include "mb_server.h"
#include "pc.h"
#include "pc_config.h"
#include "pc_limits.h"
#include "report.h"

enum opt_type { O_PATH, O_POS_DOUBLE, O_NONNEG_DOUBLE, O_U32, O_U64, O_POINT, O_INPUTS, O_FLAG };

struct opt {
    const char *name;       /* without the leading "--" */
    enum opt_type type;
    size_t off;             /* value field in the args struct */
    size_t given_off;       /* int flag set when given, or NO_FLAG */
    int required;
    double lo, hi;          /* numbers: O_POS_DOUBLE lo < v <= hi, others lo <= v <= hi */
    const char *expect;
};

#define NO_FLAG SIZE_MAX
#define XSTR(x) #x
#define STR(x) XSTR(x)
#define BINS_EXPECT "a whole number of annular bins, " STR(PC_BINS_MIN) " to " STR(PC_BINS_MAX)
#define MAX_OPTS 20

#define LABEL_EXPECT "the sample's name, 1 to " STR(FW_LABEL_MAX) " bytes of printable UTF-8"
#define EXPOSURE_RANGE PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX
#define INPUT_EXPECT(what)                                                                         \
    what ": FILE or FILE:EXPOSURE_US (a binary PGM, 16-bit PNG or DNG; exposure " STR(PC_EXPOSURE_US_MIN) " to "      \
         STR(PC_EXPOSURE_US_MAX) " us), repeatable"
static const struct opt measure_opts[] = {
    {"frame", O_INPUTS, offsetof(struct fw_measure_args, frames), NO_FLAG, 1, EXPOSURE_RANGE,
     INPUT_EXPECT("a frame (light on)")},
    {"dark", O_INPUTS, offsetof(struct fw_measure_args, darks), NO_FLAG, 1, EXPOSURE_RANGE,
     INPUT_EXPECT("a dark (light off) of the frames' size and maxval")},
    {"reference", O_INPUTS, offsetof(struct fw_measure_args, references), NO_FLAG, 0, EXPOSURE_RANGE,
     INPUT_EXPECT("a clear-water frame under the same beam")},
    {"reference-in", O_PATH, offsetof(struct fw_measure_args, reference_in), NO_FLAG, 0, 0, 0,
     "a reference file written by --reference-out or phasecam reference"},
    {"reference-out", O_PATH, offsetof(struct fw_measure_args, reference_out), NO_FLAG, 0, 0, 0,
     "an output file for the reference built from --reference"},
    {"tabphase", O_PATH, offsetof(struct fw_measure_args, tabphase_path), NO_FLAG, 0, 0, 0,
     "an output file: a Mitsuba 3 tabphase phase function (XML)"},
    {"beta-csv", O_PATH, offsetof(struct fw_measure_args, beta_path), NO_FLAG, 0, 0, 0,
     "an output file: theta_deg,beta_per_mm_sr,beta_err_per_mm_sr,valid"},
    {"depth-mm", O_POS_DOUBLE, offsetof(struct fw_measure_args, depth_mm), NO_FLAG, 1,
     PC_DEPTH_MM_MIN_EXCL, PC_DEPTH_MM_MAX,
     "the beam's depth in the medium in mm, above " STR(PC_DEPTH_MM_MIN_EXCL) " and at most "
     STR(PC_DEPTH_MM_MAX)},
    {"pixel-mm", O_POS_DOUBLE, offsetof(struct fw_measure_args, pixel_mm), NO_FLAG, 1,
     PC_PIXEL_MM_MIN_EXCL, PC_PIXEL_MM_MAX,
     "the screen length of one pixel in mm, above " STR(PC_PIXEL_MM_MIN_EXCL) " and at most "
     STR(PC_PIXEL_MM_MAX)},
    {"center", O_POINT, offsetof(struct fw_measure_args, center_px),
     offsetof(struct fw_measure_args, center_given), 0, 0, PC_CENTER_PX_ABS_MAX,
     "X,Y: the beam centre in pixels, two numbers 0 to " STR(PC_CENTER_PX_ABS_MAX)
     " (pixel-corner frame)"},
    {"bins", O_U32, offsetof(struct fw_measure_args, bins), offsetof(struct fw_measure_args, bins_given),
     0, PC_BINS_MIN, PC_BINS_MAX, BINS_EXPECT},
    {"csv", O_PATH, offsetof(struct fw_measure_args, csv_path), NO_FLAG, 0, 0, 0, "an output file"},
    {"json", O_PATH, offsetof(struct fw_measure_args, json_path), NO_FLAG, 0, 0, 0, "an output file"},
    {"svg", O_PATH, offsetof(struct fw_measure_args, svg_path), NO_FLAG, 0, 0, 0, "an output file"},
    {"st-per-mm", O_NONNEG_DOUBLE, offsetof(struct fw_measure_args, st_per_mm),
     offsetof(struct fw_measure_args, st_given), 0, PC_ST_PER_MM_MIN, PC_ST_PER_MM_MAX,
     "the medium's extinction per mm, " STR(PC_ST_PER_MM_MIN) " to " STR(PC_ST_PER_MM_MAX)},
    {"label", O_PATH, offsetof(struct fw_measure_args, label), NO_FLAG, 0, 0, 0, LABEL_EXPECT},
    {"cfa", O_PATH, offsetof(struct fw_measure_args, cfa_name), NO_FLAG, 0, 0, 0,
     "the sensor's colour filter order, " FW_CFA_EXPECT},
    {"threads", O_U32, offsetof(struct fw_measure_args, threads),
     offsetof(struct fw_measure_args, threads_given), 0, 1, PC_MAX_THREADS,
     "threads of the binning and the centre search, 1 (the one-thread reference) to "
     STR(PC_MAX_THREADS)},
};

static const struct opt simulate_opts[] = {
    {"scene", O_PATH, offsetof(struct fw_simulate_args, scene_path), NO_FLAG, 1, 0, 0,
     "a scene file"},
    {"out", O_PATH, offsetof(struct fw_simulate_args, out_dir), NO_FLAG, 1, 0, 0,
     "an output directory (created if missing)"},
    {"seed", O_U64, offsetof(struct fw_simulate_args, seed),
     offsetof(struct fw_simulate_args, seed_given), 0, 0, 0, "a whole number from 0 to 18446744073709551615"},
    {"exposure-us", O_U32, offsetof(struct fw_simulate_args, exposure_us),
     offsetof(struct fw_simulate_args, exposure_given), 0, EXPOSURE_RANGE,
     "an exposure in microseconds, " STR(PC_EXPOSURE_US_MIN) " to " STR(PC_EXPOSURE_US_MAX)},
};

static const struct opt run_opts[] = {
    {"board", O_PATH, offsetof(struct fw_run_args, board_path), NO_FLAG, 1, 0, 0,
     "a board file (board/README.md)"},
    {"scene", O_PATH, offsetof(struct fw_run_args, scene_path), NO_FLAG, 0, 0, 0,
     "a scene file for the sim backends"},
    {"out", O_PATH, offsetof(struct fw_run_args, out_dir), NO_FLAG, 0, 0, 0,
     "an output directory (created if missing)"},
    {"bins", O_U32, offsetof(struct fw_run_args, bins), offsetof(struct fw_run_args, bins_given), 0,
     PC_BINS_MIN, PC_BINS_MAX, BINS_EXPECT},
    {"reference", O_PATH, offsetof(struct fw_run_args, reference_in), NO_FLAG, 0, 0, 0,
     "a reference file written by phasecam reference"},
    {"reference-scene", O_PATH, offsetof(struct fw_run_args, reference_scene), NO_FLAG, 0, 0, 0,
     "a clear-water scene for the sim backends, captured as the reference first"},
    {"label", O_PATH, offsetof(struct fw_run_args, label), NO_FLAG, 0, 0, 0, LABEL_EXPECT},
};

static const struct opt reference_opts[] = {
    {"board", O_PATH, offsetof(struct fw_reference_args, board_path), NO_FLAG, 1, 0, 0,
     "a board file (board/README.md)"},
    {"scene", O_PATH, offsetof(struct fw_reference_args, scene_path), NO_FLAG, 0, 0, 0,
     "a clear-water scene file for the sim backends"},
    {"out", O_PATH, offsetof(struct fw_reference_args, out_path), NO_FLAG, 1, 0, 0,
     "the reference file to write"},
};

static const struct opt serve_opts[] = {
    {"board", O_PATH, offsetof(struct fw_serve_args, board_path), NO_FLAG, 1, 0, 0,
     "a board file (board/README.md)"},
    {"scene", O_PATH, offsetof(struct fw_serve_args, scene_path), NO_FLAG, 0, 0, 0,
     "a scene file for the sim backends"},
    {"listen", O_PATH, offsetof(struct fw_serve_args, listen), NO_FLAG, 0, 0, 0,
     "ADDR:PORT, a numeric IPv4 address or [IPv6] and a port 0 to 65535 (0: any free port)"},
    {"rtu", O_PATH, offsetof(struct fw_serve_args, rtu_device), NO_FLAG, 0, 0, 0,
     "a serial device for Modbus RTU"},
    {"rtu-baud", O_PATH, offsetof(struct fw_serve_args, rtu_baud), NO_FLAG, 0, 0, 0,
     "a standard rate, 1200 to 230400"},
    {"rtu-parity", O_PATH, offsetof(struct fw_serve_args, rtu_parity), NO_FLAG, 0, 0, 0,
     "none, even or odd"},
    {"rtu-de", O_PATH, offsetof(struct fw_serve_args, rtu_de), NO_FLAG, 0, 0, 0,
     "auto, none, rs485, rts, rts-low, gpio:LINE or gpio:CHIP:LINE"},
    {"allow", O_PATH, offsetof(struct fw_serve_args, allow), NO_FLAG, 0, 0, 0,
     "client addresses or CIDR blocks, comma-separated"},
    {"reference", O_PATH, offsetof(struct fw_serve_args, reference_in), NO_FLAG, 0, 0, 0,
     "a reference file written by phasecam reference"},
    {"out", O_PATH, offsetof(struct fw_serve_args, out_dir), NO_FLAG, 0, 0, 0,
     "a directory for the result sets"},
    {"http", O_PATH, offsetof(struct fw_serve_args, http), NO_FLAG, 0, 0, 0,
     "[ADDR:]PORT for the status page (a port alone: 127.0.0.1)"},
    {"read-only", O_FLAG, offsetof(struct fw_serve_args, read_only), NO_FLAG, 0, 0, 0,
     "no value"},
    {"max-connections", O_U32, offsetof(struct fw_serve_args, max_connections),
     offsetof(struct fw_serve_args, max_connections_given), 0, 1, MB_MAX_CONNECTIONS,
     "a whole number of TCP connections, 1 to " STR(MB_MAX_CONNECTIONS)},
    {"idle-timeout-ms", O_U32, offsetof(struct fw_serve_args, idle_timeout_ms),
     offsetof(struct fw_serve_args, idle_timeout_given), 0, 1, 86400000,
     "milliseconds, 1 to 86400000"},
    {"byte-timeout-ms", O_U32, offsetof(struct fw_serve_args, byte_timeout_ms),
     offsetof(struct fw_serve_args, byte_timeout_given), 0, 1, 60000, "milliseconds, 1 to 60000"},
};

#define NOPTS(t) (sizeof t / sizeof t[0])
_Static_assert(NOPTS(measure_opts) <= MAX_OPTS, "raise MAX_OPTS");

/* Quotes at most 60 bytes of a hostile value, escaping what is not printable. */
static const char *shown(char *buf, size_t n, const char *v)
{
    size_t used = 0, i = 0;
    for (; i < 60 && used + 5 < n && v[i]; i++) {
        unsigned char c = (unsigned char)v[i];
        if (c >= 0x20 && c < 0x7f)
            buf[used++] = (char)c;
        else
            used += (size_t)snprintf(buf + used, n - used, "\\x%02x", c);
    }
    if (v[i] && used + 4 < n) {
        memcpy(buf + used, "...", 3);
        used += 3;
    }
    buf[used] = '\0';
    return buf;
}

static int convert(const struct opt *o, const char *cmd, const char *v, char *base, char *err,
                   size_t err_len)
{
    char sv[256];
    void *dst = base + o->off;
    uint64_t u;
    double d, xy[2];
    switch (o->type) {
    case O_PATH:
        if (!*v)
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s is empty, expected %s", cmd,
                           o->name, o->expect);
        *(const char **)dst = v;
        return 0;
    case O_POS_DOUBLE:
    case O_NONNEG_DOUBLE: {
        int rc = fw_parse_double(v, &d);
        if (rc)
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s '%s' is not %s, expected %s",
                           cmd, o->name, shown(sv, sizeof sv, v),
                           rc == -ERANGE ? "a finite number" : "a number", o->expect);
        int low = o->type == O_POS_DOUBLE ? d <= o->lo : d < o->lo;
        if (low || d > o->hi)
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s %s is out of range, expected %s",
                           cmd, o->name, shown(sv, sizeof sv, v), o->expect);
        *(double *)dst = d;
        return 0;
    }
    case O_U32:
    case O_U64: {
        uint64_t max = o->type == O_U32 ? (uint64_t)o->hi : UINT64_MAX;
        int rc = fw_parse_u64(v, max, &u);
        if (rc || (o->type == O_U32 && (double)u < o->lo))
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s '%s' is %s, expected %s", cmd,
                           o->name, shown(sv, sizeof sv, v),
                           rc == -EINVAL ? "not a whole number" : "out of range", o->expect);
        if (o->type == O_U32)
            *(uint32_t *)dst = (uint32_t)u;
        else
            *(uint64_t *)dst = u;
        return 0;
    }
    case O_INPUTS: {
        struct fw_input_list *l = dst;
        if (!*v)
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s is empty, expected %s", cmd,
                           o->name, o->expect);
        if (l->n >= FW_MAX_INPUTS)
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: more than %d --%s, expected at most %d",
                           cmd, FW_MAX_INPUTS, o->name, FW_MAX_INPUTS);
        struct fw_input *in = &l->item[l->n];
        in->path = v;
        in->exposure_us = 0;
        const char *colon = strrchr(v, ':');
        if (colon && colon[1] && strspn(colon + 1, "0123456789") == strlen(colon + 1)) {
            if (fw_parse_u64(colon + 1, (uint64_t)o->hi, &u) || (double)u < o->lo)
                return fw_errf(-EINVAL, err, err_len,
                               "phasecam %s: --%s '%s': exposure '%s' is out of range, expected %s", cmd,
                               o->name, shown(sv, sizeof sv, v), colon + 1, o->expect);
            in->exposure_us = (uint32_t)u;
            /* the path is the part before the colon: kept in the list's own storage */
            size_t n = (size_t)(colon - v);
            if (n == 0 || n >= sizeof l->path_buf[0])
                return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s '%s' has no file before ':'",
                               cmd, o->name, shown(sv, sizeof sv, v));
            memcpy(l->path_buf[l->n], v, n);
            l->path_buf[l->n][n] = '\0';
            in->path = l->path_buf[l->n];
        }
        l->n++;
        return 0;
    }
    case O_FLAG:
        return 0; /* handled in parse() */
    case O_POINT: {
        const char *comma = strchr(v, ',');
        char first[128];
        size_t n = comma ? (size_t)(comma - v) : 0;
        if (!comma || n >= sizeof first)
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s '%s' has no comma, expected %s",
                           cmd, o->name, shown(sv, sizeof sv, v), o->expect);
        memcpy(first, v, n);
        first[n] = '\0';
        if (fw_parse_double(first, &xy[0]) || fw_parse_double(comma + 1, &xy[1]))
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s '%s' is not two numbers, expected %s",
                           cmd, o->name, shown(sv, sizeof sv, v), o->expect);
        if (xy[0] < o->lo || xy[1] < o->lo || xy[0] > o->hi || xy[1] > o->hi)
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s %s is out of range, expected %s",
                           cmd, o->name, shown(sv, sizeof sv, v), o->expect);
        memcpy(dst, xy, sizeof xy);
        return 0;
    }
    }
    return fw_errf(-EINVAL, err, err_len, "internal: option type %d", (int)o->type);
}

static int parse(int argc, char *const argv[], const char *cmd, const struct opt *opts, size_t nopts,
                 char *base, int *help, char *err, size_t err_len)
{
    char sv[256], names[400] = "", flag[40];
    int given[MAX_OPTS] = {0};
    for (size_t i = 0; i < nopts; i++) {
        snprintf(flag, sizeof flag, "--%s", opts[i].name);
        fw_join(names, sizeof names, ", ", flag);
    }
    for (int i = 0; i < argc; i++) {
        const char *arg = argv[i];
        if (!arg)
            break;
        if (!strcmp(arg, "--help") || !strcmp(arg, "-h")) {
            *help = 1;
            return 0;
        }
        if (strncmp(arg, "--", 2) != 0 || arg[2] == '\0')
            return fw_errf(-EINVAL, err, err_len,
                           "phasecam %s: unexpected argument '%s', expected an option: %s", cmd,
                           shown(sv, sizeof sv, arg), names);
        const char *name = arg + 2, *eq = strchr(name, '=');
        size_t name_len = eq ? (size_t)(eq - name) : strlen(name);
        size_t k = 0;
        while (k < nopts && !(strlen(opts[k].name) == name_len &&
                              !strncmp(opts[k].name, name, name_len)))
            k++;
        if (k == nopts)
            return fw_errf(-EINVAL, err, err_len,
                           "phasecam %s: unknown option '%s', expected one of: %s", cmd,
                           shown(sv, sizeof sv, arg), names);
        const struct opt *o = &opts[k];
        const char *v;
        if (o->type == O_FLAG) { /* a switch: takes no value */
            if (eq)
                return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s takes no value", cmd,
                               o->name);
            *(int *)(base + o->off) = 1;
            given[k] = 1;
            continue;
        }
        if (eq) {
            v = eq + 1;
        } else if (i + 1 < argc && argv[i + 1] && strncmp(argv[i + 1], "--", 2) != 0) {
            v = argv[++i];
        } else {
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s needs a value%s%s, expected %s",
                           cmd, o->name, (i + 1 < argc && argv[i + 1]) ? ", got the option " : "",
                           (i + 1 < argc && argv[i + 1]) ? shown(sv, sizeof sv, argv[i + 1]) : "",
                           o->expect);
        }
        if (given[k] && o->type != O_INPUTS)
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s given twice, expected it once",
                           cmd, o->name);
        given[k] = 1;
        int rc = convert(o, cmd, v, base, err, err_len);
        if (rc)
            return rc;
        if (o->given_off != NO_FLAG)
            *(int *)(base + o->given_off) = 1;
    }
    for (size_t k = 0; k < nopts; k++)
        if (opts[k].required && !given[k])
            return fw_errf(-EINVAL, err, err_len, "phasecam %s: --%s is missing, expected %s", cmd,
                           opts[k].name, opts[k].expect);
    return 0;
}

int fw_cfa_parse(const char *name)
{
    for (int c = PC_CFA_MONO; name && c <= PC_CFA_LAST; c++)
        if (!strcmp(name, pc_cfa_name(c))) return c;
    return -1;
}

/* --label: text for the plot and the JSON, refused with its reason */
static int check_label(const char *cmd, const char *label, char *err, size_t err_len)
{
    char why[160], sv[256];
    if (label && fw_label_check(label, why, sizeof why))
        return fw_errf(-EINVAL, err, err_len, "phasecam %s: --label '%s': %s", cmd,
                       shown(sv, sizeof sv, label), why);
    return 0;
}

int fw_cli_parse_measure(int argc, char *const argv[], struct fw_measure_args *a, char *err,
                         size_t err_len)
{
    memset(a, 0, sizeof *a);
    int rc = parse(argc, argv, "measure", measure_opts, NOPTS(measure_opts), (char *)a, &a->help,
                   err, err_len);
    if (rc || a->help) return rc;
    if ((rc = check_label("measure", a->label, err, err_len))) return rc;
    a->cfa = PC_CFA_MONO;
    if (a->cfa_name && (a->cfa = fw_cfa_parse(a->cfa_name)) < 0) {
        char sv[256];
        return fw_errf(-EINVAL, err, err_len, "phasecam measure: --cfa '%s': not a colour filter "
                       "order, expected " FW_CFA_EXPECT, shown(sv, sizeof sv, a->cfa_name));
    }
    a->frame_path = a->frames.item[0].path;
    a->dark_path = a->darks.item[0].path;
    if (a->reference_out && a->references.n == 0)
        return fw_errf(-EINVAL, err, err_len,
                       "phasecam measure: --reference-out needs --reference frames to build it from");
    if (a->reference_in && a->references.n > 0)
        return fw_errf(-EINVAL, err, err_len,
                       "phasecam measure: --reference and --reference-in both given, expected one");
    return 0;
}

int fw_cli_parse_reference(int argc, char *const argv[], struct fw_reference_args *a, char *err,
                           size_t err_len)
{
    memset(a, 0, sizeof *a);
    return parse(argc, argv, "reference", reference_opts, NOPTS(reference_opts), (char *)a,
                 &a->help, err, err_len);
}

int fw_cli_parse_serve(int argc, char *const argv[], struct fw_serve_args *a, char *err,
                       size_t err_len)
{
    memset(a, 0, sizeof *a);
    int rc = parse(argc, argv, "serve", serve_opts, NOPTS(serve_opts), (char *)a, &a->help, err,
                   err_len);
    if (rc || a->help)
        return rc;
    /* the server's own parsers, so a bad value is refused here with the flag's name */
    char msg[256], host[64], sv[256];
    uint16_t port;
    uint32_t baud;
    char parity;
    struct mb_server_config c;
    struct mb_allow_entry allow[MB_MAX_ALLOW];
    unsigned n;
    const char *flag = NULL, *val = NULL;
    if (a->listen && mb_parse_host_port(a->listen, 1, host, &port, msg, sizeof msg))
        flag = "listen", val = a->listen;
    else if (a->rtu_baud && mb_parse_baud(a->rtu_baud, &baud, msg, sizeof msg))
        flag = "rtu-baud", val = a->rtu_baud;
    else if (a->rtu_parity && mb_parse_parity(a->rtu_parity, &parity, msg, sizeof msg))
        flag = "rtu-parity", val = a->rtu_parity;
    else if (a->rtu_de && mb_parse_de(a->rtu_de, &c, msg, sizeof msg))
        flag = "rtu-de", val = a->rtu_de;
    else if (a->allow && mb_parse_allowlist(a->allow, allow, &n, msg, sizeof msg))
        flag = "allow", val = a->allow;
    if (flag)
        return fw_errf(-EINVAL, err, err_len, "phasecam serve: --%s '%s': %s", flag,
                       shown(sv, sizeof sv, val), msg);
    if (!a->rtu_device && (a->rtu_baud || a->rtu_parity || a->rtu_de))
        return fw_errf(-EINVAL, err, err_len,
                       "phasecam serve: --rtu-baud, --rtu-parity and --rtu-de need --rtu DEVICE");
    return 0;
}

int fw_cli_parse_simulate(int argc, char *const argv[], struct fw_simulate_args *a, char *err,
                          size_t err_len)
{
    memset(a, 0, sizeof *a);
    return parse(argc, argv, "simulate", simulate_opts, NOPTS(simulate_opts), (char *)a, &a->help,
                 err, err_len);
}

int fw_cli_parse_run(int argc, char *const argv[], struct fw_run_args *a, char *err, size_t err_len)
{
    memset(a, 0, sizeof *a);
    int rc = parse(argc, argv, "run", run_opts, NOPTS(run_opts), (char *)a, &a->help, err, err_len);
    if (rc || a->help)
        return rc;
    return check_label("run", a->label, err, err_len);
}

static const char usage_head[] =
    "phasecam " FW_VERSION ": a liquid's scattering phase function from one camera image\n"
    "\n"
    "usage: phasecam COMMAND [OPTIONS]   (phasecam help COMMAND for one command)\n";

static const char usage_measure[] =
    "phasecam measure --frame F.pgm[:US] --dark D.pgm[:US] --depth-mm Z --pixel-mm P\n"
    "                 [--center X,Y] [--bins N] [--csv OUT] [--json OUT] [--svg OUT]\n"
    "                 [--st-per-mm S] [--reference W.pgm[:US]]... [--reference-in REF.txt]\n"
    "                 [--reference-out REF.txt] [--tabphase OUT.xml] [--beta-csv OUT]\n"
    "                 [--label TEXT] [--cfa mono|RGGB|BGGR|GRBG|GBRG] [--threads N]\n"
    "  Measures p(theta) from frames (light on) and darks (light off) of the same size: binary\n"
    "  PGM, 8- or 16-bit greyscale PNG or camera raw (DNG; JPEG is not linear and is refused).\n"
    "  A sample at maxval (PNG: 2^sBIT - 1; raw: the white level) counts as saturated.\n"
    "  Without --center the beam is found in the frame. --frame may repeat: FILE:EXPOSURE_US makes a bracket (each bin takes\n"
    "  the longest exposure where it is unsaturated), the same exposure twice is averaged; each\n"
    "  exposure needs a --dark FILE:US (or one dark without exposure for all). --reference gives\n"
    "  clear-water frames (extinction, glare, absolute scattering). --label names the sample in\n"
    "  the plot and the JSON. Prints a table; writes the files asked for. --cfa ORDER measures a\n"
    "  colour sensor's raw Bayer frame per channel r, g, b (the 2x2 cell's colours row by row from\n"
    "  pixel 0,0): the CSV gets a channel column, the JSON a channels object. Default: a camera\n"
    "  raw file's own CFA pattern (DNG), mono for PGM and PNG; --cfa mono forces mono.\n"
    "  --threads N (default: the machine's cores, at most " STR(PC_MAX_THREADS) ") runs the binning and\n"
    "  the centre search on N threads; 1 is the one-thread reference path.\n";

static const char usage_simulate[] =
    "phasecam simulate --scene S --out DIR [--seed N] [--exposure-us US]\n"
    "  Renders a dark and a frame through the simulated bench and writes DIR/frame.pgm,\n"
    "  DIR/dark.pgm (maxval 2^bit_depth - 1) and DIR/truth.csv (theta_deg,p of the scene).\n"
    "  --exposure-us replaces the scene's exposure (to make a bracket: one directory per exposure).\n";

static const char usage_run[] =
    "phasecam run --board B.conf [--scene S] [--out DIR] [--bins N] [--reference REF.txt]\n"
    "             [--reference-scene CLEAR.scene] [--label TEXT]\n"
    "  The whole measurement through the board's devices (board/README.md), with the board's\n"
    "  exposure bracket and frames averaged. --scene is needed by the sim backends;\n"
    "  --reference-scene captures a clear-water reference first (sim). Writes a result set,\n"
    "  DIR/<UTC time>-<seq>/ with result.csv, result.json, result.svg, result.tabphase.xml,\n"
    "  result_beta.csv (with absolute scattering) and result.state, whole or not at all;\n"
    "  DIR/latest points at the newest (default DIR: the board's output_dir).\n";

static const char usage_reference[] =
    "phasecam reference --board B.conf [--scene CLEAR.scene] --out REF.txt\n"
    "  Captures the clear-water reference (same beam, tank of clear water) with the board's\n"
    "  exposure bracket and writes it: its profile, direct-spot total and aperture. Later\n"
    "  measurements use it for extinction, glare and absolute scattering.\n";

static const char usage_serve[] =
    "phasecam serve --board B.conf [--scene S] [--listen ADDR:PORT] [--rtu DEVICE]\n"
    "               [--rtu-baud N] [--rtu-parity none|even|odd] [--rtu-de MODE]\n"
    "               [--allow CIDR,...] [--read-only] [--max-connections N]\n"
    "               [--idle-timeout-ms MS] [--byte-timeout-ms MS] [--reference REF.txt]\n"
    "               [--out DIR] [--http [ADDR:]PORT]\n"
    "  Runs the instrument as a Modbus server (proto/REGISTERS.md): TCP on the board's\n"
    "  modbus_tcp or --listen (port 0: any free port, printed), RTU on --rtu (default 19200\n"
    "  8E1; --rtu-de: auto, none, rs485, rts, rts-low, gpio:[CHIP:]LINE). Measurements run\n"
    "  while it keeps answering. --out: each result also written as a result set in DIR (as\n"
    "  run writes them), and the newest set there reloaded at start. --http: a read-only\n"
    "  status page (state, last result, history, register map; a port alone: 127.0.0.1),\n"
    "  under the same --allow. SIGINT or SIGTERM: light\n"
    "  off, sockets closed, exit 0.\n";

static const char usage_light[] =
    "phasecam light off --board B.conf\n"
    "  Switches the board's beam off and releases its lines (light = gpiod), or shows black on\n"
    "  the projector and releases the display (light = drm); other lights have nothing to\n"
    "  switch. What the systemd unit runs when the service stops.\n";

static const char usage_tail[] =
    "\n"
    "phasecam help | --help       this text\n"
    "phasecam --version           the version\n"
    "Options take their value as the next argument or after '=' (--bins=128).\n"
    "Exit status: 0 ok, 2 bad usage or bad input (flags, files, board, scene),\n"
    "             1 device or internal failure.\n";

int fw_cli_usage(FILE *fp, const char *command)
{
    if (!command) {
        fprintf(fp, "%s\n%s\n%s\n%s\n%s\n%s\n%s\n%s%s", usage_head, usage_measure, usage_simulate,
                usage_run, usage_reference, usage_serve, usage_light, fw_light_latency_usage,
                usage_tail);
        return 0;
    }
    if (!strcmp(command, "measure"))
        fputs(usage_measure, fp);
    else if (!strcmp(command, "simulate"))
        fputs(usage_simulate, fp);
    else if (!strcmp(command, "run"))
        fputs(usage_run, fp);
    else if (!strcmp(command, "reference"))
        fputs(usage_reference, fp);
    else if (!strcmp(command, "serve"))
        fputs(usage_serve, fp);
    else if (!strcmp(command, "light"))
        fputs(usage_light, fp);
    else if (!strcmp(command, "light-latency"))
        fputs(fw_light_latency_usage, fp);
    else
        return -EINVAL;
    return 0;
}
