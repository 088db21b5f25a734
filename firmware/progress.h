/* Progress on a terminal: one line on stderr rewritten in place ("run: exposure 2 of 3, frame
 * 1 of 4, 45 %"), only when that stream is a TTY; nothing at all otherwise (logs, pipes, files). */
#ifndef PROGRESS_H
#define PROGRESS_H

#include <stdint.h>
#include <stdio.h>
#include "measurement.h"

struct fw_tty_progress {
    FILE *fp;
    int on;                       /* fp is a terminal */
    const char *what;             /* "run", "reference", "simulate" */
    uint32_t n_exposures, frames_per_exposure;
    uint32_t pairs_done;
    int processing, shown;
};

/* Shows progress on fp if it is a terminal; hooks the plan's progress and stage (plan may be
 * NULL: photons only). */
void fw_tty_progress_start(struct fw_tty_progress *p, FILE *fp, const char *what,
                           struct fw_capture_plan *plan);
/* For sim_set_photon_progress. */
void fw_tty_progress_photons(void *ctx, uint64_t done, uint64_t total);
/* Ends the line (before results or errors are printed). */
void fw_tty_progress_end(struct fw_tty_progress *p);

#endif
