/* The transition table of fw_state.h. */
#include "fw_state.h"

/* next state + 1: an entry left out (0) is refused; outcomes end either busy state */
#define TO(s) (FW_STATE_##s + 1)
static const unsigned char table[FW_STATES][FW_EVENTS] = {
    [FW_STATE_IDLE] = {
        [FW_EV_MEASURE] = TO(CAPTURING), [FW_EV_CAPTURE_REFERENCE] = TO(CAPTURING),
        [FW_EV_SETTINGS_REFUSED] = TO(FAULT), [FW_EV_RESET] = TO(IDLE),
    },
    [FW_STATE_CAPTURING] = {
        [FW_EV_ABORT] = TO(CAPTURING), [FW_EV_CAPTURES_DONE] = TO(PROCESSING),
        [FW_EV_JOB_SUCCEEDED] = TO(DONE), [FW_EV_JOB_FAILED] = TO(FAULT),
        [FW_EV_JOB_ABORTED] = TO(IDLE),
    },
    [FW_STATE_PROCESSING] = {
        [FW_EV_ABORT] = TO(PROCESSING),
        [FW_EV_JOB_SUCCEEDED] = TO(DONE), [FW_EV_JOB_FAILED] = TO(FAULT),
        [FW_EV_JOB_ABORTED] = TO(IDLE),
    },
    [FW_STATE_DONE] = {
        [FW_EV_MEASURE] = TO(CAPTURING), [FW_EV_CAPTURE_REFERENCE] = TO(CAPTURING),
        [FW_EV_SETTINGS_REFUSED] = TO(FAULT), [FW_EV_RESET] = TO(IDLE),
    },
    [FW_STATE_FAULT] = {
        [FW_EV_MEASURE] = TO(CAPTURING), [FW_EV_CAPTURE_REFERENCE] = TO(CAPTURING),
        [FW_EV_SETTINGS_REFUSED] = TO(FAULT), [FW_EV_RESET] = TO(IDLE),
    },
};
#undef TO

enum fw_state fw_state_next(enum fw_state from, enum fw_event ev, int *refused)
{
    unsigned to = (unsigned)from < FW_STATES && (unsigned)ev < FW_EVENTS ? table[from][ev] : 0;
    if (refused)
        *refused = to == 0;
    return to ? (enum fw_state)(to - 1) : from;
}

enum mb_state fw_state_to_mb(enum fw_state s)
{
    switch (s) {
    case FW_STATE_IDLE: return MB_STATE_IDLE;
    case FW_STATE_CAPTURING: return MB_STATE_CAPTURING;
    case FW_STATE_PROCESSING: return MB_STATE_PROCESSING;
    case FW_STATE_DONE: return MB_STATE_DONE;
    case FW_STATE_FAULT: return MB_STATE_FAULT;
    case FW_STATES: break;
    }
    return MB_STATES;
}

const char *fw_state_name(enum fw_state s)
{
    static const char *const names[FW_STATES] = {
        [FW_STATE_IDLE] = "idle", [FW_STATE_CAPTURING] = "capturing",
        [FW_STATE_PROCESSING] = "processing", [FW_STATE_DONE] = "done", [FW_STATE_FAULT] = "fault",
    };
    return (unsigned)s < FW_STATES ? names[s] : "?";
}

const char *fw_event_name(enum fw_event ev)
{
    static const char *const names[FW_EVENTS] = {
        [FW_EV_MEASURE] = "measure", [FW_EV_CAPTURE_REFERENCE] = "capture_reference",
        [FW_EV_SETTINGS_REFUSED] = "settings refused", [FW_EV_ABORT] = "abort",
        [FW_EV_RESET] = "reset", [FW_EV_CAPTURES_DONE] = "captures done",
        [FW_EV_JOB_SUCCEEDED] = "job succeeded", [FW_EV_JOB_FAILED] = "job failed",
        [FW_EV_JOB_ABORTED] = "job aborted",
    };
    return (unsigned)ev < FW_EVENTS ? names[ev] : "?";
}
