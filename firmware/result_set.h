/* Result sets: each measurement in its own folder DIR/<UTC time>-<seq>/ (20261217T153012Z-0042),
 * whole or absent. A set is built as DIR/.building-<id>.<pid>, every file fsynced, then renamed
 * in one step and DIR fsynced; DIR/latest is a symlink to the newest, replaced by rename.
 * Every file of a set carries its measurement id (the folder's name). Writers and the clean-up
 * hold an flock on DIR/.lock, so whatever temporary the clean-up finds belongs to a writer that
 * died (a kill, a power loss). */
#ifndef RESULT_SET_H
#define RESULT_SET_H

#include <stddef.h>
#include <stdint.h>
#include "fw_util.h"
#include "pc.h"
#include "report.h"

#define FW_SET_ID_MAX 48
#define FW_SET_STATE_FILE "result.state"
#define FW_SET_LATEST "latest"

/* What a set holds beside the files report.c writes. */
struct fw_set_meta {
    uint64_t seq;
    int reference_used;
    uint32_t duration_ms;
    uint32_t channels;                  /* 1 (mono), or a colour set's 2 or 3 */
    uint8_t channel[PC_MAX_CHANNELS];   /* channel k's colour (PC_CH_*), which names it */
};

struct fw_set_content {
    const pc_result *r;
    const pc_settings *s;
    struct fw_report_meta report;   /* its measurement_id is filled in by the writer */
    int reference_used;
    uint32_t duration_ms;
    int tabphase, beta;             /* write result.tabphase.xml, result_beta.csv */
    const struct fw_channels *channels; /* a colour measurement's (r is r above); NULL: mono */
};

/* Removes what interrupted writes left in dir (.building-* folders, .latest.* links, files
 * named *.tmp.<pid>). A dir that does not exist has nothing to clean. 0 or -errno. */
FW_MUST_CHECK int fw_sets_clean(const char *dir, unsigned *removed, char *err, size_t err_len);

/* The newest set in dir (highest sequence number): its id. -ENOENT if there is none. */
FW_MUST_CHECK int fw_sets_newest(const char *dir, char *id, size_t id_len, uint64_t *seq);

/* Parses an id: 0 and its sequence number, or -EINVAL. */
FW_MUST_CHECK int fw_set_id_parse(const char *id, uint64_t *seq);

/* Writes a set into dir (created if missing), numbered one above the newest on disk and at
 * least min_seq. id gets its name, seq its number. On failure nothing of it stays, the other
 * sets are untouched, and err says why with the errno's own words. */
FW_MUST_CHECK int fw_set_write(const char *dir, uint64_t min_seq, const struct fw_set_content *c,
                               char *id, size_t id_len, uint64_t *seq, char *err, size_t err_len);

/* Reads dir/id/result.state back into r (the fields the Modbus registers carry) and m,
 * validating every line. 0 or -errno (-EINVAL: a malformed line, named in err). A colour set's
 * state (version 2: every channel) gives its first channel in r. */
FW_MUST_CHECK int fw_set_load(const char *dir, const char *id, pc_result *r, struct fw_set_meta *m,
                              char *err, size_t err_len);
/* The same, a colour set's further channels (m->channels - 1 of them) into more. */
FW_MUST_CHECK int fw_set_load_channels(const char *dir, const char *id, pc_result *r,
                                       pc_result more[PC_MAX_CHANNELS - 1], struct fw_set_meta *m,
                                       char *err, size_t err_len);

#endif
