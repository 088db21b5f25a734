/* Terminal progress (progress.h). */
#include "progress.h"

#include <unistd.h>

static void show(struct fw_tty_progress *p, const char *line)
{
    fprintf(p->fp, "\r\033[K%s: %s", p->what, line);
    fflush(p->fp);
    p->shown = 1;
}

/* The plan's progress hook: called with 0, after each pair (up to 90) and with 100. */
static void on_progress(void *ctx, int pct)
{
    struct fw_tty_progress *p = ctx;
    char line[160];
    if (!p->on || p->processing || pct <= 0 || pct >= 100)
        return;
    uint32_t total = p->n_exposures * p->frames_per_exposure;
    if (p->pairs_done < total)
        p->pairs_done++;
    uint32_t k = p->pairs_done - 1;
    snprintf(line, sizeof line, "exposure %u of %u, frame %u of %u captured (%d %%)",
             k / p->frames_per_exposure + 1, p->n_exposures, k % p->frames_per_exposure + 1,
             p->frames_per_exposure, pct);
    show(p, line);
}

static void on_stage(void *ctx, enum fw_measure_stage stage)
{
    struct fw_tty_progress *p = ctx;
    if (!p->on)
        return;
    if (stage == FW_STAGE_PROCESSING) {
        p->processing = 1;
        show(p, "all frames captured, processing");
    }
}

void fw_tty_progress_start(struct fw_tty_progress *p, FILE *fp, const char *what,
                           struct fw_capture_plan *plan)
{
    *p = (struct fw_tty_progress){fp, fp && isatty(fileno(fp)), what, 1, 1, 0, 0, 0};
    if (!plan || !p->on)
        return;
    p->n_exposures = plan->n_exposures ? plan->n_exposures : 1;
    p->frames_per_exposure = plan->frames_per_exposure ? plan->frames_per_exposure : 1;
    plan->progress = on_progress;
    plan->stage = on_stage;
    plan->progress_ctx = p;
}

void fw_tty_progress_photons(void *ctx, uint64_t done, uint64_t total)
{
    struct fw_tty_progress *p = ctx;
    char line[160];
    if (!p->on || total == 0)
        return;
    snprintf(line, sizeof line, "multiple scattering: %llu of %llu photons (%.0f %%)",
             (unsigned long long)done, (unsigned long long)total, 100.0 * (double)done / (double)total);
    show(p, line);
}

void fw_tty_progress_end(struct fw_tty_progress *p)
{
    if (p->on && p->shown)
        fputs("\r\033[K", p->fp);
    p->shown = 0;
}
