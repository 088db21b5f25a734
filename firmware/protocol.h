/* The measurement protocol beyond one frame (PHYSICS.md "Dynamic range", "Absolute
 * scattering", "A reference frame of clear water"): an exposure bracket with frames averaged,
 * merged per bin; the direct spot from the shortest exposure; with a stored clear-water
 * reference, extinction, glare subtraction and absolute scattering. Frames come from a source
 * (the HAL or files), so the same code serves `run`, `serve` and `measure`. */
#ifndef PROTOCOL_H
#define PROTOCOL_H

#include <stddef.h>
#include <stdint.h>
#include "fw_util.h"
#include "measurement.h"
#include "pc.h"

/* A dark/frame pair at an exposure; index counts the frames averaged at that exposure. The
 * views point into buffers the source owns, valid until the next call. */
struct fw_pair_source {
    int (*get)(void *ctx, uint32_t exposure_us, uint32_t index, pc_frame *frame, pc_frame *dark,
               char *err, size_t err_len);
    void *ctx;
};

/* Knobs of the protocol (each one of `make bench`'s accuracy knobs). */
struct fw_protocol {
    uint32_t exposures_us[FW_MAX_EXPOSURES];
    uint32_t n_exposures;            /* >= 1 */
    uint32_t frames_per_exposure;    /* >= 1 */
    int reference_subtraction;       /* subtract T * reference (glare) when a reference is given */
    int ms_correction;               /* remove second-order scattering when moderately thick */
    fw_progress_fn progress;
    void *progress_ctx;
    fw_stage_fn stage;
    const volatile int *abort_flag;
};

void fw_protocol_default(struct fw_protocol *p);
void fw_protocol_from_plan(const struct fw_capture_plan *plan, struct fw_protocol *p);

/* Runs the protocol. With ref_out, the frames are the clear-water reference: the merged profile
 * and the spot go into ref_out and out only reports the spot. 0 or -errno with err set. */
FW_MUST_CHECK int fw_protocol_run(const struct fw_pair_source *src, const struct fw_protocol *p,
                                  const pc_settings *s, const struct fw_reference *ref,
                                  struct fw_reference *ref_out, pc_workspace *ws, pc_result *out,
                                  char *err, size_t err_len);

/* The reference as a text file (written whole or not at all) and back, validated. */
FW_MUST_CHECK int fw_reference_save(const char *path, const struct fw_reference *ref, char *err,
                                    size_t err_len);
FW_MUST_CHECK int fw_reference_load(const char *path, struct fw_reference *ref, char *err,
                                    size_t err_len);

#endif
