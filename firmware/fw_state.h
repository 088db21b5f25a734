/* The Modbus server's measurement state machine as data: one table of (state, event) -> state
 * (fw_state.c). Pure: no threads, no I/O; serve.c holds the state and acts on the answers. */
#ifndef FW_STATE_H
#define FW_STATE_H

#include "regmap.h"

enum fw_state {
    FW_STATE_IDLE,
    FW_STATE_CAPTURING,  /* a job is queued or capturing frames (abort acts at the next capture) */
    FW_STATE_PROCESSING, /* every frame is captured and binned; the inversion runs */
    FW_STATE_DONE,
    FW_STATE_FAULT,
    FW_STATES
};

enum fw_event {
    FW_EV_MEASURE,           /* command measure, settings latched */
    FW_EV_CAPTURE_REFERENCE, /* command capture_reference, settings latched */
    FW_EV_SETTINGS_REFUSED,  /* measure or capture_reference whose settings cannot be latched */
    FW_EV_ABORT,             /* command abort */
    FW_EV_RESET,             /* command reset */
    FW_EV_CAPTURES_DONE,     /* the measurement's FW_STAGE_PROCESSING */
    FW_EV_JOB_SUCCEEDED,
    FW_EV_JOB_FAILED,
    FW_EV_JOB_ABORTED,
    FW_EVENTS
};

/* The state after ev in from. An event the table does not allow there (or a value out of
 * range) is refused: from comes back and *refused is 1; else *refused is 0. refused may be NULL. */
enum fw_state fw_state_next(enum fw_state from, enum fw_event ev, int *refused);

/* The register map's state published for s (MB_STATES for a value out of range). */
enum mb_state fw_state_to_mb(enum fw_state s);

/* Names for log lines: "idle", "measure", ...; "?" out of range. */
const char *fw_state_name(enum fw_state s);
const char *fw_event_name(enum fw_event ev);

#endif
