/* Helpers shared by the test suites: golden CSV loading and error metrics. */
#ifndef TESTUTIL_H
#define TESTUTIL_H
#include <stddef.h>
#include <stdint.h>

/* Reads up to `cap` rows of numeric columns from a CSV with a header line. Returns rows read,
 * or -1 if the file is missing or malformed. cols[c][row]. */
int tu_read_csv(const char *path, int ncols, double **cols, int cap);

/* RMS of log(p) - log(truth) over the indices where use[i], after removing the mean
 * (a common scale). Returns the RMS and writes the count used. */
double tu_rms_log_error(const double *p, const double *truth, const uint8_t *use, size_t n, size_t *used);

/* Path of a file under the source tree (tests run from the repository top). */
const char *tu_path(const char *rel);

/* The build folder ($BUILD, else build) and the phasecam to run ($PHASECAM, else
 * BUILD/phasecam: the cross tests set it to a qemu wrapper). */
const char *tu_build_dir(void);
const char *tu_phasecam(void);
/* Reads a file into buf (at most cap - 1 bytes, then a NUL); -1 and "" if it cannot be opened. */
long tu_slurp(const char *path, char *buf, size_t cap);
/* Runs the firmware's main in this process (argv NULL-terminated, argv[0] included); its exit
 * code. Standard output is dropped, standard error lands in errs (NUL-terminated). */
int tu_fw_main(char *const argv[], char *errs, size_t n);
/* The same with its stdout too (outs and errs n bytes each; outs NULL: not kept). */
int tu_fw_main_out(char *const argv[], char *outs, char *errs, size_t n);
/* A fresh folder from a mkdtemp template ("/tmp/name-XXXXXX") into dir; 0, or -1. */
int tu_mkdtemp(char *dir, size_t n, const char *template_path);
/* Writes len bytes of data to dir/name; the path (a static buffer, valid until the next call),
 * or NULL if the file could not be written whole. */
const char *tu_write_file(const char *dir, const char *name, const void *data, size_t len);
/* Removes a folder and all it holds; 0, or -1. */
int tu_rm_rf(const char *dir);
/* The Modbus RTU CRC (polynomial 0xA001, start 0xFFFF), written here apart from proto/'s so the
 * tests check the server against an independent one. */
uint16_t tu_crc16(const uint8_t *p, size_t n);
/* Runs a shell command made with printf's format; its exit status, or 128 + the signal. */
int tu_sh(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

/* ---- one simulated measurement with every knob exposed (tests and make bench) ---- */
#include "pc.h"
struct sim_scene;

typedef struct {
    const char *scene, *reference_scene;   /* reference_scene NULL: no reference */
    uint32_t exposures_us[8], n_exposures; /* 0: the scene's own exposure */
    uint32_t frames;                       /* frames averaged per exposure, 0 = 1 */
    pc_settings settings;                  /* depth and pixel are taken from the scene */
    int st_from_scene;                     /* give the pipeline the scene's st (no reference) */
    int reference_subtraction, ms_correction;
    double lo_deg, hi_deg;                 /* error range; 0, 0: 1.5 to 35 */
    int float_frames;                      /* noise-free: float frames, quantisation dropped */
    void (*edit)(struct sim_scene *);      /* changes to the scene after loading */
} tu_run;

typedef struct {
    int rc;                  /* 0 or -errno */
    double rms;              /* RMS log error, scale removed, over valid bins in range */
    double coverage;         /* valid bins in range / bins in range */
    double center_err_px;
    double theta_min_deg;    /* smallest valid angle */
    double theta_accurate_deg; /* innermost valid angle from which every valid bin out to 10 deg
                                  lies within 3 % (or 3 sigma) of the truth, scale removed; 90 if none */
    double capture_s;        /* what the exposures would take on the bench (dark + frame) */
    double compute_s;
    double g, g_err, ss_per_mm, st_per_mm;
} tu_outcome;

/* The shipped measurement loop (fw_measure_pairs, pc_measurement) on the simulated bench: one
 * noise-free float pair when the scene has no quantisation (ideal scenes), else the run's
 * bracket of 16-bit pairs captured through the HAL. */
/* A small colour bench (300x240 RGGB, HG 0.9 in every channel, 12-bit) and a simulated board of
 * its size and 64 bins, as scene and board file texts. */
extern const char tu_bayer_scene_300x240[];
extern const char tu_sim_board_300x240[];

/* A measurement instance for tests that call the pipeline directly (pc_measure). */
pc_measurement *tu_measurement(void);
int tu_run_scene(const tu_run *run, pc_result *res, tu_outcome *o);
void tu_run_default(tu_run *run, const char *scene);

/* ---- sensor defects written into a rendered frame (tests/test_defects.c, make bench) ---- */
typedef struct {
    double fraction;       /* share of the frame's pixels made defective, 0 to 0.5 */
    double cluster_share;  /* share of those in square clusters (the rest isolated) */
    uint32_t cluster_px;   /* side of a cluster, px (3: 3x3 blocks) */
    uint64_t seed;
    uint16_t maxval;       /* the frame's full scale: stuck pixels read it */
    uint16_t black_dn;     /* the black level: dead pixels read it (no response to light) */
    unsigned kinds;        /* TU_DEFECT_* bits; 0: all four */
} tu_defects;
enum { TU_DEFECT_STUCK = 1, TU_DEFECT_HOT = 2, TU_DEFECT_DEAD_BLACK = 4, TU_DEFECT_DEAD_ZERO = 8 };
typedef struct {
    uint32_t stuck, hot, dead_black, dead_zero, total; /* defective pixels of each kind */
} tu_defect_counts;
/* Each isolated pixel or cluster gets one of the kinds asked for, in equal shares: stuck at
 * maxval, hot (300 to 3000 DN added, clipped at maxval), dead at black, dead at 0. 0, or -1 on
 * bad arguments. */
int tu_add_defects(uint16_t *frame, uint32_t w, uint32_t h, const tu_defects *d, tu_defect_counts *n);
#endif
