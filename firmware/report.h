/* Results out: CSV, JSON, SVG plot (all written atomically) and a table for the terminal.
 * Normalisation: the pipeline reports p = data / fit.scale, so the fitted Henyey-Greenstein model
 * integrates to 4*pi over the sphere; the HG curve beside p is then just pc_hg(g, cos theta).
 * Nothing here prints NaN or Inf: a non-finite number is written as 0 (CSV, JSON arrays, bins
 * then invalid), null (JSON scalars) or "-" (table). */
#ifndef REPORT_H
#define REPORT_H

#include <stdio.h>
#include "fw_util.h"
#include "pc.h"
#include "sha256.h"

/* One input file of a measurement, with its content hash. */
struct fw_report_file {
    const char *role;               /* "frame", "dark", "reference", "reference_file", "scene" */
    const char *path;
    uint32_t exposure_us;           /* 0: none given */
    char sha256[FW_SHA256_HEX_LEN];
};

/* A sample's label: 1 to FW_LABEL_MAX bytes of UTF-8 without control characters. */
#define FW_LABEL_MAX 64
#include "board.h"
_Static_assert(FW_LABEL_BYTES == FW_LABEL_MAX + 1, "board.h's label size out of step");
/* 0, or -EINVAL with what was wrong in err. */
FW_MUST_CHECK int fw_label_check(const char *label, char *err, size_t err_len);
/* The time now as "2026-12-17T15:30:12Z" (at least 21 bytes). */
void fw_report_utc_now(char *buf, size_t n);

/* Where a result came from, for the JSON; any field may be NULL. */
struct fw_report_meta {
    const char *command;            /* "measure" or "run" */
    const char *frame_path, *dark_path;
    const char *board_path, *scene_path;
    uint32_t width_px, height_px;   /* frame size */
    double saturation_dn;
    const char *measurement_id;     /* of a result set (result_set.h); NULL: none */
    const char *label;              /* the sample's name (fw_label_check); NULL: none */
    const char *time_utc;           /* when measured, fw_report_utc_now's form; NULL: when written */
    const struct fw_report_file *files; /* every input file; n_files of them */
    uint32_t n_files;
    const char *board_sha256;       /* of board_path's content; NULL: no board */
};

/* A measurement's results per channel: n 1 (mono, cfa PC_CFA_MONO) or 3 (r, g, b of a Bayer
 * frame, cfa its order; or a light_colors sequence). The _channels writers below write a mono one exactly as the writers
 * above do; a colour one as README.md "Colour sensors" describes. */
struct fw_channels {
    uint32_t n;
    int cfa;
    const pc_result *r[PC_MAX_CHANNELS];
    /* 1: one measurement per light colour (board light_colors), r[ch] under colour channel[ch]
     * (PC_CH_*), which names it; 0: r[ch] is the Bayer channel ch */
    int light_sequence;
    uint8_t channel[PC_MAX_CHANNELS];
    /* n 1 of a colour frame (cfa not mono): the channel measured alone, 1 << PC_CH_* (a light of
     * that colour alone); 0 otherwise */
    uint32_t lit_channels;
};

/* A bin is valid if the pipeline says so and both p and p_err are finite. */
int fw_bin_valid(const pc_result *r, uint32_t i);
/* Name of one flag bit (a power of two), NULL if it has none. */
const char *fw_bin_flag_name(uint32_t bit);
const char *fw_global_flag_name(uint32_t bit);
/* The two-term HG is the model of the exports: it fits clearly better and is determined. */
int fw_tthg_used(const pc_result *r);
/* The names of the bits set in flags, comma-separated ("none" or "-" when none is set). */
void fw_flag_list(char *buf, size_t n, uint32_t flags, int global);
/* The normalisation statement the JSON and the table carry. */
const char *fw_report_normalisation(const pc_result *r);

/* Stream writers (0 or -errno). */
int fw_report_write_csv(FILE *fp, const pc_result *r);
int fw_report_write_json(FILE *fp, const pc_result *r, const pc_settings *s,
                         const struct fw_report_meta *meta);
int fw_report_write_svg(FILE *fp, const pc_result *r, const struct fw_report_meta *meta);
/* The boxes of the texts the last SVG written holds (estimated from their lengths), for tests. */
#define FW_SVG_MAX_BOXES 160
struct fw_svg_box {
    double x0, y0, x1, y1;
    char text[48];
};
unsigned fw_report_svg_boxes(const struct fw_svg_box **boxes);
/* At most max_rows rows (every k-th bin), plus centre, fit and flags. */
void fw_report_table(FILE *fp, const pc_result *r, unsigned max_rows);

/* Atomic files; err names the file. */
FW_MUST_CHECK int fw_report_csv(const char *path, const pc_result *r, char *err, size_t err_len);
FW_MUST_CHECK int fw_report_json(const char *path, const pc_result *r, const pc_settings *s,
                                 const struct fw_report_meta *meta, char *err, size_t err_len);
/* theta_deg,beta_per_mm_sr,beta_err_per_mm_sr,valid; -ENODATA without absolute scattering. */
FW_MUST_CHECK int fw_report_beta_csv(const char *path, const pc_result *r, char *err, size_t err_len);
/* Mitsuba 3 tabphase XML: values uniform in cos(theta), forward at +1, measured bins inside
 * the valid range and the fitted model outside it (said so in a comment). */
FW_MUST_CHECK int fw_report_tabphase(const char *path, const pc_result *r, char *err, size_t err_len);
uint32_t fw_tabphase_nodes(const pc_result *r);
/* The files of a result set (result_set.c), each with meta->measurement_id in it: a first
 * line "# measurement_id=ID" (the CSVs), a comment (SVG, XML), a key (JSON). 0 or -errno. */
enum fw_set_file { FW_SET_CSV, FW_SET_JSON, FW_SET_SVG, FW_SET_TABPHASE, FW_SET_BETA };
int fw_report_write_set_file(FILE *fp, enum fw_set_file which, const pc_result *r,
                             const pc_settings *s, const struct fw_report_meta *meta, char *err,
                             size_t err_len);
FW_MUST_CHECK int fw_report_svg(const char *path, const pc_result *r,
                                const struct fw_report_meta *meta, char *err, size_t err_len);

/* The colour forms (n 1: the mono writers above, byte for byte). CSV: "channel," before the mono
 * columns, a row per channel and bin; JSON: the mono document with the per-measurement keys
 * inside "channels": {"r": {...}, "g": {...}, "b": {...}}; SVG: the three p in their colours;
 * table: r's table, then one summary line per channel; beta CSV: a channel column;
 * tabphase: one <phase type="tabphase"> per channel, each named by an id. */
int fw_report_write_csv_channels(FILE *fp, const struct fw_channels *c);
int fw_report_write_json_channels(FILE *fp, const struct fw_channels *c, const pc_settings *s,
                                  const struct fw_report_meta *meta);
int fw_report_write_svg_channels(FILE *fp, const struct fw_channels *c,
                                 const struct fw_report_meta *meta);
void fw_report_table_channels(FILE *fp, const struct fw_channels *c, unsigned max_rows);
FW_MUST_CHECK int fw_report_csv_channels(const char *path, const struct fw_channels *c, char *err,
                                         size_t err_len);
FW_MUST_CHECK int fw_report_json_channels(const char *path, const struct fw_channels *c,
                                          const pc_settings *s, const struct fw_report_meta *meta,
                                          char *err, size_t err_len);
FW_MUST_CHECK int fw_report_svg_channels(const char *path, const struct fw_channels *c,
                                         const struct fw_report_meta *meta, char *err,
                                         size_t err_len);
FW_MUST_CHECK int fw_report_beta_csv_channels(const char *path, const struct fw_channels *c,
                                              char *err, size_t err_len);
FW_MUST_CHECK int fw_report_tabphase_channels(const char *path, const struct fw_channels *c,
                                              char *err, size_t err_len);
/* fw_report_write_set_file for a colour measurement (the _channels forms). */
int fw_report_write_set_file_channels(FILE *fp, enum fw_set_file which, const struct fw_channels *c,
                                      const pc_settings *s, const struct fw_report_meta *meta,
                                      char *err, size_t err_len);
/* One line per channel: "channel r: g = ... +- ..., chi2_red ..., n_valid ..., flags ...". */
void fw_report_channel_lines(FILE *fp, const struct fw_channels *c);

#endif
