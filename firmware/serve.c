/* phasecam serve: the Modbus server and its measurement worker. Every state change is one
 * event through fw_state.c's table: a command (measure, capture_reference, abort, reset) or a
 * refusal of its settings from the loop, captures done (the measurement's stage callback) and
 * the job's outcome from the worker. idle, done or fault -> capturing -> processing -> done,
 * fault, or idle when aborted; reset -> idle. A command the table refuses is answered busy.
 * Two threads and one mutex:
 *  - the calling thread runs the Modbus loop (proto/mb_server.c) and owns the register image;
 *    it takes commands (hooks below) and publishes state and results into the image between
 *    two requests;
 *  - the worker waits for a job, runs it through the HAL and the pipeline without the lock,
 *    and publishes the outcome under the lock.
 * Results and references are double-buffered: the worker writes the back one and swaps under
 * the lock, the loop encodes the front one, so a request never sees half a result. Every
 * buffer is static; the thread is created once. */
#include "serve.h"
#include "thread_pool.h"

#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>
#include "backends.h"
#include "board.h"
#include "drm/light_pattern.h"
#include "fw_config.h"
#include "fw_state.h"
#include "mb_server.h"
#include "measurement.h"
#include "reference_file.h"
#include "regmap.h"
#include "report.h"
#include "result_set.h"
#include "sd_notify.h"
#include "status_page.h"


/* Longest wait of one loop turn: the loop checks its stop flag at least this often. */
#define TURN_MS 100
/* The worker's nice value: the pipeline's computation yields the CPU to the Modbus loop. */
#define WORKER_NICE 10
/* A capture phase with no progress for twice a pair's longest (two captures' timeouts and light
 * settles) plus this has hung: the watchdog pings stop (sd_notify.h). */
#define STALL_MARGIN_MS 10000u

_Static_assert(MB_MAX_EXPOSURES == FW_MAX_EXPOSURES, "the map's bracket is the firmware's");
_Static_assert(MB_MAX_FRAMES_AVERAGED == FW_MAX_FRAMES_PER_EXPOSURE,
               "the map's frames_averaged range is the firmware's");
_Static_assert(MB_LABEL_CHARS == FW_LABEL_BYTES - 1, "the map's label holds the board's");

struct job {
    int command;                     /* MB_CMD_MEASURE or MB_CMD_CAPTURE_REFERENCE */
    pc_settings settings;
    struct fw_capture_plan plan;
    uint8_t light_rgb[3];            /* the colour the light shows when on (light_color) */
    char label[MB_LABEL_CHARS + 1];  /* the sample's name (label); "": none */
};

struct serve {
    pthread_mutex_t lock;
    pthread_cond_t wake;
    /* under lock */
    enum fw_state state;
    uint16_t error_code, progress_pct;
    int pending;                     /* a job waits for the worker */
    int quit;
    struct job job;
    uint64_t result_seq;             /* of results[front]: its set's number (register: mod 65536) */
    int front, have_result;
    int ref_front, ref_valid;
    uint8_t ref_rgb[3];              /* the light's colour when the reference was taken */
    uint32_t duration_ms;
    int reference_used;
    char fault_text[MB_FAULT_TEXT_CHARS + 1]; /* error_code's message; "" with error_code 0 */
    /* the worker's own: the colour the light shows when on now */
    uint8_t light_rgb[3];
    /* the board's colour, and whether the light can show another (hal_light_set_color) */
    uint8_t board_rgb[3];
    int light_recolors;
    /* set by the loop (under lock too), polled by the worker between captures without it */
    atomic_int abort_flag;
    /* the worker's last progress while it captures (0: not capturing), and how long a pair may
     * take; read by the loop for the watchdog */
    atomic_ullong capture_beat_ms;
    atomic_ullong capture_stall_ms;
    /* the loop's own */
    uint64_t encoded_seq;
    int encoded;
    uint16_t encoded_channel;        /* the channel the registers hold */
    uint16_t command_ack;
    int read_only;
    const struct fw_board *board;
    const char *board_path;
    const char *out_dir;             /* result sets; NULL: none */
    struct fw_session *ses;
    FILE *log;
};

static pc_result results[2];
/* a colour result's g and b beside results[] (r), and each buffer's channel count */
static pc_result results_gb[2][PC_MAX_CHANNELS - 1];
static uint32_t result_channels[2] = {1, 1};
/* each buffer's channel k's colour (PC_CH_*, its name): r g b, or a light sequence's order */
static uint8_t result_colour[2][PC_MAX_CHANNELS] = {{0, 1, 2}, {0, 1, 2}};
static pc_reference refs[2];
static struct mb_server server;
static struct fw_session session;
static struct fw_board board;
static struct serve sv;
static volatile sig_atomic_t stop_signal;

static void on_signal(int sig) { stop_signal = sig; }

static uint64_t mono_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000u + (uint64_t)ts.tv_nsec / 1000000u;
}

/* Under lock: error_code and its message (fault_text); the message cut to the register's length. */
static void set_error(struct serve *s, uint16_t code, const char *text)
{
    s->error_code = code;
    size_t n = code != MB_ERR_NONE && text ? strnlen(text, MB_FAULT_TEXT_CHARS) : 0;
    memcpy(s->fault_text, text ? text : "", n);
    s->fault_text[n] = '\0';
}

/* Under lock: the state after ev; -EBUSY and the state unchanged if the table refuses it. */
static int step(struct serve *s, enum fw_event ev)
{
    int refused;
    s->state = fw_state_next(s->state, ev, &refused);
    return refused ? -EBUSY : 0;
}

static void log_refused(const struct serve *s, enum fw_event ev)
{
    fprintf(s->log, "phasecam serve: internal: event '%s' refused in state %s, expected the state "
            "table to allow it\n", fw_event_name(ev), fw_state_name(s->state));
}

static uint16_t error_for(int rc, int command, enum fw_fault fault)
{
    switch (fault) {
    case FW_FAULT_CAMERA_TIMEOUT: return MB_ERR_TIMEOUT;
    case FW_FAULT_SHORT_FRAME: return MB_ERR_SHORT_FRAME;
    case FW_FAULT_CORRUPT_FRAME: return MB_ERR_CORRUPT_FRAME;
    case FW_FAULT_CAMERA_GONE: return MB_ERR_CAMERA_GONE;
    case FW_FAULT_LIGHT_SWITCH: return MB_ERR_LIGHT_SWITCH;
    case FW_FAULT_LIGHT_READBACK: return MB_ERR_LIGHT_READBACK;
    case FW_FAULT_DEVICE: return rc == -ECANCELED ? MB_ERR_ABORTED : MB_ERR_DEVICE;
    case FW_FAULT_NONE: break;
    }
    switch (-rc) {
    case 0: return MB_ERR_NONE;
    case EINVAL: return MB_ERR_SETTINGS;
    case ETIMEDOUT: return MB_ERR_TIMEOUT;
    case ENODATA: return command == MB_CMD_CAPTURE_REFERENCE ? MB_ERR_NO_REFERENCE : MB_ERR_NO_DATA;
    case ECANCELED: return MB_ERR_ABORTED;
    case EIO: case EPROTO: case ENODEV: case ENXIO: case EBUSY: case ENOENT: case EPIPE:
    case ENOSYS: case EACCES: case EPERM: case ENOTSUP:
        return MB_ERR_DEVICE;
    default: return MB_ERR_INTERNAL;
    }
}

/* ---- the worker ---- */
static void on_progress(void *ctx, int pct)
{
    struct serve *s = ctx;
    if (atomic_load(&s->capture_beat_ms))
        atomic_store(&s->capture_beat_ms, mono_ms());
    pthread_mutex_lock(&s->lock);
    /* 100 only once published: the result set is still to be written (worker_main) */
    s->progress_pct = (uint16_t)(pct < 0 ? 0 : pct > 99 ? 99 : pct);
    pthread_mutex_unlock(&s->lock);
}

static void on_stage(void *ctx, enum fw_measure_stage stage)
{
    struct serve *s = ctx;
    if (stage != FW_STAGE_PROCESSING)
        return;
    atomic_store(&s->capture_beat_ms, 0); /* computing: no device to hang */
    pthread_mutex_lock(&s->lock);
    if (step(s, FW_EV_CAPTURES_DONE))
        log_refused(s, FW_EV_CAPTURES_DONE);
    pthread_mutex_unlock(&s->lock);
}

static void *worker_main(void *arg)
{
    struct serve *s = arg;
    char err[FW_ERR_MAX];
    /* Linux: nice is per thread; this thread only (and any it starts) */
    if (setpriority(PRIO_PROCESS, (id_t)syscall(SYS_gettid), WORKER_NICE) != 0)
        fprintf(s->log, "phasecam serve: cannot lower the measurement thread's priority: %s\n",
                strerror(errno));
    pthread_mutex_lock(&s->lock);
    for (;;) {
        while (!s->pending && !s->quit)
            pthread_cond_wait(&s->wake, &s->lock);
        if (s->quit)
            break;
        struct job job = s->job;
        enum fw_fault fault = FW_FAULT_NONE;
        job.plan.fault = &fault;
        uint64_t next_seq = s->result_seq + 1;
        int back = 1 - s->front, ref_back = 1 - s->ref_front;
        const pc_reference *ref = s->ref_valid ? &refs[s->ref_front] : NULL;
        s->pending = 0;
        pthread_mutex_unlock(&s->lock);

        uint64_t t0 = mono_ms();
        atomic_store(&s->capture_stall_ms, 2u * ((uint64_t)job.plan.timeout_ms +
                                                 job.plan.light_settle_us / 1000u) +
                                               STALL_MARGIN_MS);
        atomic_store(&s->capture_beat_ms, t0);
        int rc = 0;
        err[0] = '\0';
        /* light_color: the light takes the latched colour before the captures (it is off) */
        if (memcmp(job.light_rgb, s->light_rgb, 3)) {
            rc = hal_light_set_color(&s->ses->dev.light, job.light_rgb);
            if (rc)
                rc = fw_errf(rc, err, sizeof err, "light '%s': cannot show light_color 0x%02X%02X%02X: "
                             "%s", s->ses->dev.light.name ? s->ses->dev.light.name : "?",
                             job.light_rgb[0], job.light_rgb[1], job.light_rgb[2], strerror(-rc));
            else
                memcpy(s->light_rgb, job.light_rgb, 3);
        }
        struct fw_channels chs = {1, PC_CFA_MONO, {&results[back], NULL, NULL}, 0, {0, 1, 2}, 0};
        if (rc) {
            /* nothing captured */
        } else if (job.command == MB_CMD_MEASURE) {
            rc = fw_measure_devices(&s->ses->dev, &job.plan, &job.settings, ref, &results[back],
                                    err, sizeof err);
            /* a colour result: g and b into this buffer too (the worker owns the back one) */
            struct fw_channels got;
            fw_channels_of(&results[back], &got);
            result_channels[back] = !rc && got.n > 1 ? got.n : 1;
            for (uint32_t ch = 1; ch < result_channels[back]; ch++) {
                results_gb[back][ch - 1] = *got.r[ch];
                chs.r[ch] = &results_gb[back][ch - 1];
            }
            chs.n = result_channels[back];
            chs.cfa = got.cfa;
            chs.light_sequence = got.light_sequence;
            chs.lit_channels = got.lit_channels;
            memcpy(chs.channel, got.channel, sizeof chs.channel);
            for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++)
                result_colour[back][ch] = (uint8_t)(got.light_sequence ? got.channel[ch] : ch);
            /* light_colors: the light was left showing the last colour, not the latched one */
            if (job.plan.n_light_colors)
                memset(s->light_rgb, 0, sizeof s->light_rgb);
        } else {
            memset(&refs[ref_back], 0, sizeof refs[ref_back]);
            rc = fw_reference_devices(&s->ses->dev, &job.plan, &job.settings, &refs[ref_back], err,
                                      sizeof err);
            if (!rc && !refs[ref_back].valid)
                rc = fw_errf(-ENODATA, err, sizeof err, "the reference capture gave no reference");
        }
        uint64_t dt = mono_ms() - t0;
        uint32_t dt_ms = dt > UINT32_MAX ? UINT32_MAX : (uint32_t)dt;
        /* a device fault: the beam must be off; said in the failure's log line */
        char light[FW_ERR_MAX] = "";
        if (rc && fault != FW_FAULT_NONE && fault != FW_FAULT_DEVICE) {
            char why[FW_ERR_MAX / 2];
            int off = fw_light_confirm_off(&s->ses->dev, why, sizeof why);
            snprintf(light, sizeof light, "; fault %s, %s", fw_fault_name(fault),
                     off ? why : "light off (read back)");
        }
        /* the result set on disk first (no lock held): the registers then show what is on disk */
        char set_id[FW_SET_ID_MAX] = "", set_err[FW_ERR_MAX] = "";
        int stored = 0, store_tried = 0;
        if (!rc && job.command == MB_CMD_MEASURE && s->out_dir) {
            struct fw_set_content c = {
                .r = &results[back], .s = &job.settings,
                .report = {.command = "serve", .board_path = s->board_path,
                           .label = job.label[0] ? job.label : NULL,
                           .width_px = job.plan.width_px, .height_px = job.plan.height_px,
                           .saturation_dn = (double)((1u << job.plan.bit_depth) - 1u)},
                .reference_used = ref != NULL, .duration_ms = dt_ms,
                .tabphase = results[back].fit.ok, .beta = results[back].absolute_ok,
                .channels = &chs,
            };
            for (uint32_t ch = 1; ch < chs.n; ch++) {
                c.tabphase = c.tabphase && chs.r[ch]->fit.ok;
                c.beta = c.beta && chs.r[ch]->absolute_ok;
            }
            uint64_t written;
            store_tried = 1;
            stored = fw_set_write(s->out_dir, next_seq, &c, set_id, sizeof set_id, &written,
                                  set_err, sizeof set_err);
            if (set_id[0])
                next_seq = written; /* in place (latest or the folder's sync may have failed) */
        }
        atomic_store(&s->capture_beat_ms, 0);

        /* what the log line and fault_text say */
        char why[2 * FW_ERR_MAX];
        if (rc)
            snprintf(why, sizeof why, "%s%s",
                     rc == -ECANCELED ? err : fw_session_explain(s->ses, err, sizeof err), light);
        else
            snprintf(why, sizeof why, "%s", stored ? set_err : "");

        pthread_mutex_lock(&s->lock);
        enum fw_event outcome = !rc ? FW_EV_JOB_SUCCEEDED
                              : rc == -ECANCELED ? FW_EV_JOB_ABORTED : FW_EV_JOB_FAILED;
        if (step(s, outcome))
            log_refused(s, outcome);
        if (!rc) {
            if (job.command == MB_CMD_MEASURE) {
                s->front = back;
                s->result_seq = next_seq;
                s->have_result = 1;
                s->duration_ms = dt_ms;
                s->reference_used = ref != NULL;
            } else {
                s->ref_front = ref_back;
                s->ref_valid = 1;
                memcpy(s->ref_rgb, job.light_rgb, 3);
            }
            set_error(s, stored ? MB_ERR_STORAGE : MB_ERR_NONE, why);
            s->progress_pct = 100;
        } else if (rc == -ECANCELED) {
            set_error(s, MB_ERR_ABORTED, why);
        } else {
            set_error(s, error_for(rc, job.command, fault), why);
        }
        uint64_t seq = s->result_seq;
        uint16_t code = s->error_code;
        pthread_mutex_unlock(&s->lock);
        if (rc)
            fprintf(s->log, "phasecam serve: %s failed (error_code %u): %s\n",
                    job.command == MB_CMD_MEASURE ? "measure" : "capture_reference", code, why);
        else if (job.command == MB_CMD_MEASURE && stored)
            fprintf(s->log, "phasecam serve: result %u published (%llu ms), error_code %u: %s\n",
                    (unsigned)(uint16_t)seq, (unsigned long long)dt, code, why);
        else if (job.command == MB_CMD_MEASURE && store_tried)
            fprintf(s->log, "phasecam serve: result %u published (%llu ms), result set %s/%s\n",
                    (unsigned)(uint16_t)seq, (unsigned long long)dt, s->out_dir, set_id);
        else if (job.command == MB_CMD_MEASURE)
            fprintf(s->log, "phasecam serve: result %u published (%llu ms)\n",
                    (unsigned)(uint16_t)seq, (unsigned long long)dt);
        else
            fprintf(s->log, "phasecam serve: reference captured (%llu ms)\n",
                    (unsigned long long)dt);
        pthread_mutex_lock(&s->lock);
    }
    pthread_mutex_unlock(&s->lock);
    return NULL;
}

/* ---- settings: the holding registers, latched when a command starts ---- */
static uint32_t rgb_u32(const uint8_t rgb[3])
{
    return (uint32_t)rgb[0] << 16 | (uint32_t)rgb[1] << 8 | rgb[2];
}

static void settings_to_image(struct mb_image *img, const struct fw_board *b, const uint8_t rgb[3])
{
    mb_image_set_f32(img, MB_R_DEPTH_MM, 0, b->depth_mm);
    mb_image_set_f32(img, MB_R_PIXEL_MM, 0, b->pixel_mm);
    mb_image_set_u16(img, MB_R_BIN_COUNT, 0, (uint16_t)b->bins);
    mb_image_set_u16(img, MB_R_FRAMES_AVERAGED, 0,
                     (uint16_t)(b->frames_per_exposure ? b->frames_per_exposure : 1));
    if (b->n_exposures > 0) {
        mb_image_set_u16(img, MB_R_EXPOSURE_COUNT, 0, (uint16_t)b->n_exposures);
        for (uint32_t i = 0; i < MB_MAX_EXPOSURES; i++)
            mb_image_set_u32(img, MB_R_EXPOSURES_US, i,
                             i < b->n_exposures ? b->exposures_us[i] : b->exposure_us);
    } else {
        mb_image_set_u16(img, MB_R_EXPOSURE_COUNT, 0, 1);
        for (uint32_t i = 0; i < MB_MAX_EXPOSURES; i++)
            mb_image_set_u32(img, MB_R_EXPOSURES_US, i, b->exposure_us);
    }
    mb_image_set_u32(img, MB_R_LIGHT_COLOR, 0, rgb_u32(rgb));
    mb_image_set_text(img, MB_R_LABEL, b->label);
}

/* A float register still holding the board's value gives the board's double back (0.05 mm is
 * not exact in binary32). */
static double latched(const struct mb_image *img, enum mb_reg_id id, double board_value)
{
    float f = mb_image_get_f32(img, id, 0);
    return f == (float)board_value ? board_value : (double)f;
}

static int latch_job(const struct serve *s, const struct mb_image *img, int command,
                     struct job *job, char *err, size_t err_len)
{
    const struct fw_board *b = s->board;
    memset(job, 0, sizeof *job);
    job->command = command;
    fw_board_settings(b, &job->settings);
    job->settings.depth_mm = latched(img, MB_R_DEPTH_MM, b->depth_mm);
    job->settings.pixel_mm = latched(img, MB_R_PIXEL_MM, b->pixel_mm);
    job->settings.bins = mb_image_get_u16(img, MB_R_BIN_COUNT, 0);
    char msg[256];
    if (pc_settings_check(&job->settings, msg, sizeof msg) != PC_OK)
        return fw_errf(-EINVAL, err, err_len, "settings: %s", msg);

    struct fw_capture_plan *p = &job->plan;
    fw_capture_plan_from_board(b, p);
    uint32_t n = mb_image_get_u16(img, MB_R_EXPOSURE_COUNT, 0), longest = 0;
    for (uint32_t i = 0; i < n; i++) {
        p->exposures_us[i] = mb_image_get_u32(img, MB_R_EXPOSURES_US, i);
        for (uint32_t j = 0; j < i; j++)
            if (p->exposures_us[j] == p->exposures_us[i])
                return fw_errf(-EINVAL, err, err_len, "exposures_us[%u] and [%u] are both %u us, "
                               "expected %u different exposures", j, i, p->exposures_us[i], n);
        if (p->exposures_us[i] > longest)
            longest = p->exposures_us[i];
    }
    p->n_exposures = n > 1 ? n : 0;
    p->exposure_us = p->exposures_us[0];
    p->frames_per_exposure = mb_image_get_u16(img, MB_R_FRAMES_AVERAGED, 0);

    /* light_color: the map allows 1 to 0xFFFFFF; a light of one colour shows the board's only */
    uint32_t c = mb_image_get_u32(img, MB_R_LIGHT_COLOR, 0);
    job->light_rgb[0] = (uint8_t)(c >> 16);
    job->light_rgb[1] = (uint8_t)(c >> 8);
    job->light_rgb[2] = (uint8_t)c;
    p->lit_channels = fw_lit_channels(job->light_rgb);
    if (memcmp(job->light_rgb, s->board_rgb, 3) && !s->light_recolors)
        return fw_errf(-EINVAL, err, err_len, "light_color 0x%06X: the light '%s' (light = %s) has "
                       "one colour, expected 0x%06X (the board's light_color)", (unsigned)c,
                       s->ses->dev.light.name ? s->ses->dev.light.name : "?",
                       fw_light_kind_name(b->light), (unsigned)rgb_u32(s->board_rgb));
    /* a reference holds under the colour it was taken in (a loaded one: the board's) */
    if (command == MB_CMD_MEASURE && s->ref_valid && memcmp(job->light_rgb, s->ref_rgb, 3))
        return fw_errf(-EINVAL, err, err_len, "light_color 0x%06X: the reference was taken under "
                       "0x%06X, expected the same colour (or capture_reference again under this "
                       "one)", (unsigned)c, (unsigned)rgb_u32(s->ref_rgb));
    /* label: printable ASCII or NUL per byte (the map), NUL-padded */
    int n_label = mb_image_get_text(img, MB_R_LABEL, job->label, sizeof job->label);
    if (n_label < 0) {
        unsigned at = (unsigned)(-1 - n_label);
        uint16_t w = img->holding[MB_LABEL_ADDR + at / 2];
        return fw_errf(-EINVAL, err, err_len, "label (holding %u-%u): character '%c' at byte %u "
                       "(register %u) follows a NUL, expected the text NUL-padded to the end of "
                       "the block", MB_LABEL_ADDR, MB_LABEL_ADDR + MB_LABEL_REGS - 1,
                       (char)(at % 2 ? w & 0xFFu : w >> 8), at, MB_LABEL_ADDR + at / 2);
    }
    /* the board's timeout is the headroom over the longest exposure */
    p->timeout_ms = b->capture_timeout_ms + longest / 1000u;
    p->progress = on_progress;
    p->progress_ctx = (void *)s;
    p->stage = on_stage;
    p->abort_flag = &s->abort_flag;
    return 0;
}

/* ---- the server's hooks (the loop's thread) ---- */
static void hook_refresh(void *ctx, struct mb_image *img)
{
    struct serve *s = ctx;
    pthread_mutex_lock(&s->lock);
    enum mb_state state = fw_state_to_mb(s->state);
    uint16_t flags = 0, error = s->error_code, progress = s->progress_pct;
    if (s->ref_valid)
        flags |= MB_STATUS_REFERENCE_VALID;
    if (s->have_result)
        flags |= MB_STATUS_RESULT_VALID;
    mb_image_set_text(img, MB_R_FAULT_TEXT, s->fault_text);
    /* a colour result shows the channel result_channel asks for (a mono one its one) */
    const uint32_t chans = result_channels[s->front];
    const uint16_t asked = mb_image_get_u16(img, MB_R_RESULT_CHANNEL, 0);
    const uint16_t channel = chans > 1 && asked < chans ? asked : 0;
    if (s->have_result && (!s->encoded || s->encoded_seq != s->result_seq ||
                           s->encoded_channel != channel)) {
        /* the worker never writes the front buffer: encoding it under the lock is brief */
        struct mb_result_meta m = {(uint16_t)s->result_seq, s->reference_used, s->duration_ms,
                                   (uint16_t)chans, channel};
        mb_image_put_result(img, channel ? &results_gb[s->front][channel - 1] : &results[s->front],
                            &m);
        s->encoded_seq = s->result_seq;
        s->encoded_channel = channel;
        s->encoded = 1;
    }
    pthread_mutex_unlock(&s->lock);
    if (s->read_only)
        flags |= MB_STATUS_READ_ONLY;
    mb_image_put_status(img, state, flags, error, progress, s->command_ack);
}

/* Does the write cover holding register id? Then its value from the request. */
static int covers(const struct mb_request *rq, enum mb_reg_id id, uint16_t *value)
{
    unsigned a = mb_regs[id].address;
    if (a < rq->address || a >= (unsigned)rq->address + rq->quantity)
        return 0;
    const uint8_t *v = rq->values + 2 * (a - rq->address);
    *value = (uint16_t)(v[0] << 8 | v[1]);
    return 1;
}

/* A command code's event; the map's validation lets only the four codes through. */
static enum fw_event command_event(uint16_t code)
{
    switch (code) {
    case MB_CMD_MEASURE: return FW_EV_MEASURE;
    case MB_CMD_CAPTURE_REFERENCE: return FW_EV_CAPTURE_REFERENCE;
    case MB_CMD_ABORT: return FW_EV_ABORT;
    default: return FW_EV_RESET;
    }
}

static int hook_check_write(void *ctx, const struct mb_image *img, const struct mb_request *rq)
{
    (void)img;
    struct serve *s = ctx;
    uint16_t code;
    /* abort is never busy: with nothing running it does nothing */
    if (!covers(rq, MB_R_COMMAND, &code) || code == MB_CMD_ABORT)
        return MB_EX_NONE;
    int refused;
    pthread_mutex_lock(&s->lock);
    (void)fw_state_next(s->state, command_event(code), &refused);
    pthread_mutex_unlock(&s->lock);
    return refused ? MB_EX_BUSY : MB_EX_NONE;
}

static void hook_written(void *ctx, struct mb_image *img, const struct mb_request *rq)
{
    struct serve *s = ctx;
    uint16_t code;
    if (!covers(rq, MB_R_COMMAND, &code))
        return;
    uint16_t seq = mb_image_get_u16(img, MB_R_COMMAND_SEQ, 0);
    const struct mb_named *cmd = mb_command_find(code);
    char err[FW_ERR_MAX];
    struct job job;
    enum fw_event ev = command_event(code);
    pthread_mutex_lock(&s->lock);
    if (ev == FW_EV_MEASURE || ev == FW_EV_CAPTURE_REFERENCE) {
        int bad = latch_job(s, img, code, &job, err, sizeof err);
        enum fw_event got = bad ? FW_EV_SETTINGS_REFUSED : ev;
        /* check_write answered busy for a refused command; the worker cannot make one refused */
        if (step(s, got)) {
            log_refused(s, got);
        } else if (bad) {
            set_error(s, MB_ERR_SETTINGS, err);
            fprintf(s->log, "phasecam serve: %s refused: %s\n", cmd->name, err);
        } else {
            s->job = job;
            s->pending = 1;
            atomic_store_explicit(&s->abort_flag, 0, memory_order_relaxed);
            set_error(s, MB_ERR_NONE, NULL);
            s->progress_pct = 0;
            pthread_cond_signal(&s->wake);
        }
    } else if (step(s, ev)) {
        if (ev != FW_EV_ABORT) /* abort with nothing running: nothing happens */
            log_refused(s, ev);
    } else if (ev == FW_EV_ABORT) {
        atomic_store_explicit(&s->abort_flag, 1, memory_order_relaxed);
    } else {
        set_error(s, MB_ERR_NONE, NULL);
        s->progress_pct = 0;
    }
    pthread_mutex_unlock(&s->lock);
    s->command_ack = seq;
    hook_refresh(s, img); /* the answer is out; the next request sees the command taken */
}

/* ---- the result sets: leftovers removed, the newest reloaded, at start ---- */
static void reload_newest(struct serve *s, FILE *log)
{
    char err[FW_ERR_MAX], id[FW_SET_ID_MAX];
    unsigned removed = 0;
    if (fw_sets_clean(s->out_dir, &removed, err, sizeof err))
        fprintf(log, "phasecam serve: warning: %s\n", err);
    else if (removed)
        fprintf(log, "phasecam serve: removed %u leftover%s of interrupted writes in %s\n",
                removed, removed == 1 ? "" : "s", s->out_dir);
    uint64_t seq;
    if (fw_sets_newest(s->out_dir, id, sizeof id, &seq))
        return; /* no set yet */
    struct fw_set_meta m;
    result_channels[0] = 1;
    int rc = fw_set_load_channels(s->out_dir, id, &results[0], results_gb[0], &m, err, sizeof err);
    if (rc) {
        /* numbering goes on above it; the registers start without a result */
        fprintf(log, "phasecam serve: cannot reload the newest result set: %s; starting without "
                "a result\n", err);
        s->result_seq = seq;
        return;
    }
    s->front = 0;
    s->have_result = 1;
    result_channels[0] = m.channels; /* a colour set: every channel, as it was published */
    for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++)
        result_colour[0][ch] = (uint8_t)(ch < m.channels ? m.channel[ch] : ch);
    s->result_seq = m.seq;
    s->reference_used = m.reference_used;
    s->duration_ms = m.duration_ms;
    fprintf(log, "phasecam serve: reloaded result set %s/%s (result_seq %u)\n", s->out_dir, id,
            (unsigned)(uint16_t)m.seq);
}

/* ---- serve --http: the status page (status_page.c) ---- */
static struct http_server http;
static struct fw_status_page status_page;

/* The HTTP server's thread: what the page shows, copied under the lock. */
static void status_snapshot(void *ctx, struct fw_status_view *v, pc_result *r)
{
    struct serve *s = ctx;
    pthread_mutex_lock(&s->lock);
    v->state = fw_state_to_mb(s->state);
    v->error_code = s->error_code;
    v->progress_pct = s->progress_pct;
    memcpy(v->fault_text, s->fault_text, sizeof v->fault_text);
    v->reference_valid = s->ref_valid;
    v->read_only = s->read_only;
    v->have_result = s->have_result;
    v->result_seq = s->result_seq;
    v->duration_ms = s->duration_ms;
    v->reference_used = s->reference_used;
    v->channels = s->have_result ? result_channels[s->front] : 1;
    memcpy(v->channel, result_colour[s->front], sizeof v->channel);
    if (s->have_result) {
        memcpy(&r[0], &results[s->front], sizeof r[0]);
        for (uint32_t ch = 1; ch < v->channels && ch < PC_MAX_CHANNELS; ch++)
            memcpy(&r[ch], &results_gb[s->front][ch - 1], sizeof r[ch]);
    }
    pthread_mutex_unlock(&s->lock);
}

/* --http PORT (on 127.0.0.1) or ADDR:PORT; the Modbus server's allowlist. */
static int http_config(const char *v, const struct mb_server_config *mb, struct http_server_config *c,
                       char *err, size_t err_len)
{
    http_server_config_default(c);
    char with_host[96];
    if (!strchr(v, ':') && strlen(v) < 16) {
        snprintf(with_host, sizeof with_host, "127.0.0.1:%s", v);
        v = with_host;
    }
    char msg[FW_ERR_MAX];
    if (mb_parse_host_port(v, 1, c->host, &c->port, msg, sizeof msg))
        return fw_errf(-EINVAL, err, err_len, "--http: %s (or a port alone: 127.0.0.1)", msg);
    memcpy(c->allow, mb->allow, sizeof c->allow);
    c->n_allow = mb->n_allow;
    return 0;
}

/* ---- the subcommand ---- */
static int fail(FILE *errs, int code, const char *msg)
{
    fprintf(errs, "phasecam serve: %s\n", msg);
    return code;
}

static uint32_t version_number(const char *v)
{
    unsigned a = 0, b = 0, c = 0;
    if (sscanf(v, "%u.%u.%u", &a, &b, &c) < 1)
        return 0;
    return (uint32_t)(a & 0xFFFF) << 16 | (uint32_t)(b & 0xFF) << 8 | (c & 0xFF);
}

/* The server's settings from the board and the flags (the flags were checked by the parser). */
static int server_config(const struct fw_serve_args *a, const struct fw_board *b,
                         struct mb_server_config *c, char *err, size_t err_len)
{
    mb_server_config_default(c);
    if (a->listen) {
        c->tcp = 1;
        if (mb_parse_host_port(a->listen, 1, c->tcp_host, &c->tcp_port, err, err_len))
            return -EINVAL;
    } else if (b->modbus_enabled) {
        c->tcp = 1;
        snprintf(c->tcp_host, sizeof c->tcp_host, "%s", b->modbus_host);
        c->tcp_port = (uint16_t)b->modbus_port;
    }
    if (a->rtu_device) {
        if (strlen(a->rtu_device) >= sizeof c->rtu_device)
            return fw_errf(-EINVAL, err, err_len, "--rtu: device path too long");
        snprintf(c->rtu_device, sizeof c->rtu_device, "%s", a->rtu_device);
        snprintf(c->rtu_de_gpio_chip, sizeof c->rtu_de_gpio_chip, "%s", b->gpio_chip);
        if ((a->rtu_baud && mb_parse_baud(a->rtu_baud, &c->rtu_baud, err, err_len)) ||
            (a->rtu_parity && mb_parse_parity(a->rtu_parity, &c->rtu_parity, err, err_len)) ||
            (a->rtu_de && mb_parse_de(a->rtu_de, c, err, err_len)))
            return -EINVAL;
    }
    if (!c->tcp && !c->rtu_device[0])
        return fw_errf(-EINVAL, err, err_len, "%s has modbus_tcp = off and neither --listen nor "
                       "--rtu was given, expected at least one place to serve", a->board_path);
    if (a->allow && mb_parse_allowlist(a->allow, c->allow, &c->n_allow, err, err_len))
        return -EINVAL;
    c->unit_id = (uint8_t)b->modbus_unit_id;
    c->read_only = a->read_only;
    if (a->max_connections_given)
        c->max_connections = a->max_connections;
    if (a->idle_timeout_given)
        c->idle_timeout_ms = a->idle_timeout_ms;
    if (a->byte_timeout_given)
        c->byte_timeout_ms = a->byte_timeout_ms;
    snprintf(c->revision, sizeof c->revision, "%s", FW_VERSION);
    c->fw_version = version_number(FW_VERSION);
    return 0;
}

static const char *parity_text(char p) { return p == 'N' ? "N" : p == 'E' ? "E" : "O"; }

int fw_cmd_serve(const struct fw_serve_args *a, FILE *out, FILE *errs)
{
    char err[FW_ERR_MAX];
    int rc = fw_board_load(a->board_path, &board, err, sizeof err);
    if (rc)
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    if (fw_pool_start(board.threads, err, sizeof err))
        fprintf(errs, "phasecam: %s; the pipeline runs on one thread\n", err);
    struct mb_server_config cfg;
    if ((rc = server_config(a, &board, &cfg, err, sizeof err)))
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    pc_settings check;
    fw_board_settings(&board, &check);
    char msg[256];
    if (pc_settings_check(&check, msg, sizeof msg) != PC_OK) {
        snprintf(err, sizeof err, "%s: settings: %s", a->board_path, msg);
        return fail(errs, FW_EXIT_USAGE, err);
    }

    memset(&sv, 0, sizeof sv);
    memset(refs, 0, sizeof refs);
    /* --reference, else the board's reference_file (what the systemd unit runs with) */
    const char *ref_path = a->reference_in ? a->reference_in
                         : board.reference_file[0] ? board.reference_file : NULL;
    if (ref_path) {
        if ((rc = fw_reference_load(ref_path, &refs[0], err, sizeof err))) {
            if (!a->reference_in)
                fprintf(errs, "phasecam serve: %s names reference_file = %s\n", a->board_path,
                        ref_path);
            return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
        }
        sv.ref_valid = refs[0].valid;
        fprintf(errs, "phasecam serve: reference from %s%s\n", ref_path,
                sv.ref_valid ? "" : " (not valid: measurements run without one)");
    }
    struct fw_backend_env env = {a->board_path, a->scene_path, 0, 0};
    if ((rc = fw_devices_open(&board, &env, &session, err, sizeof err)))
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    if ((rc = fw_rtu_de_open(&session, &cfg, err, sizeof err))) {
        fw_devices_close(&session);
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    }
    /* a stopped server leaves the light off, whatever state it was started in */
    if ((rc = hal_light_set(&session.dev.light, 0))) {
        snprintf(err, sizeof err, "light '%s': cannot switch off at start: %s (%d); the beam may "
                 "be on", session.dev.light.name ? session.dev.light.name : "?", strerror(-rc), rc);
        fw_devices_close(&session);
        return fail(errs, FW_EXIT_FAIL, err);
    }

    sv.board = &board;
    sv.board_path = a->board_path;
    sv.out_dir = a->out_dir;
    if (a->out_dir)
        reload_newest(&sv, errs);
    sv.ses = &session;
    sv.log = errs;
    sv.read_only = a->read_only;
    sv.state = FW_STATE_IDLE;
    struct hal_light_pattern pattern; /* the colour the light was opened with (checked at load) */
    if ((rc = fw_board_light_pattern(&board, &pattern, err, sizeof err))) {
        fw_devices_close(&session);
        return fail(errs, FW_EXIT_USAGE, err);
    }
    memcpy(sv.board_rgb, pattern.rgb, 3);
    memcpy(sv.light_rgb, pattern.rgb, 3);
    memcpy(sv.ref_rgb, pattern.rgb, 3);
    sv.light_recolors = session.dev.light.api && session.dev.light.api->set_color;
    cfg.log = errs;
    struct mb_hooks hooks = {&sv, hook_refresh, hook_check_write, hook_written};
    if ((rc = mb_server_open(&server, &cfg, &hooks, err, sizeof err))) {
        fw_devices_close(&session);
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    }
    settings_to_image(mb_server_image(&server), &board, sv.board_rgb);
    hook_refresh(&sv, mb_server_image(&server));

    pthread_t worker;
    pthread_mutex_init(&sv.lock, NULL);
    pthread_cond_init(&sv.wake, NULL);
    struct http_server_config hcfg;
    memset(&http, 0, sizeof http);
    if (a->http) {
        status_page = (struct fw_status_page){status_snapshot, &sv, board.name, a->board_path,
                                              a->out_dir};
        rc = http_config(a->http, &cfg, &hcfg, err, sizeof err);
        hcfg.log = errs;
        if (!rc)
            rc = http_server_start(&http, &hcfg, fw_status_route, &status_page, err, sizeof err);
        if (rc) {
            mb_server_close(&server);
            fw_devices_close(&session);
            return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
        }
    }
    if ((rc = pthread_create(&worker, NULL, worker_main, &sv)) != 0) {
        http_server_stop(&http);
        mb_server_close(&server);
        fw_devices_close(&session);
        snprintf(err, sizeof err, "cannot start the measurement thread: %s", strerror(rc));
        return fail(errs, FW_EXIT_FAIL, err);
    }

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal; /* no SA_RESTART: poll() returns at once */
    sigemptyset(&sa.sa_mask);
    stop_signal = 0;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    if (a->http) /* before the Modbus lines: a client waiting for those has this one too */
        fprintf(out, "phasecam serve: http status page on http://%s%s%s:%u/\n",
                strchr(hcfg.host, ':') ? "[" : "", hcfg.host, strchr(hcfg.host, ':') ? "]" : "",
                (unsigned)http.port);
    if (cfg.tcp)
        fprintf(out, "phasecam serve: modbus tcp on %s%s%s:%u, unit %u%s\n",
                strchr(cfg.tcp_host, ':') ? "[" : "", cfg.tcp_host,
                strchr(cfg.tcp_host, ':') ? "]" : "", (unsigned)mb_server_tcp_port(&server),
                (unsigned)cfg.unit_id, cfg.read_only ? ", read-only" : "");
    if (cfg.rtu_device[0])
        fprintf(out, "phasecam serve: modbus rtu on %s, %u 8%s%d, unit %u, driver enable %s\n",
                cfg.rtu_device, cfg.rtu_baud, parity_text(cfg.rtu_parity), cfg.rtu_stop_bits,
                (unsigned)cfg.unit_id, mb_de_name(server.rtu.de_used));
    fflush(out);

    /* systemd (Type=notify): ready now; the watchdog pinged while the loop turns and no capture
     * has hung */
    struct fw_notify notify;
    fw_notify_open(&notify, errs);
    fw_notify_send(&notify, "READY=1\nSTATUS=serving");
    int code = FW_EXIT_OK, stalled = 0;
    while (!stop_signal) {
        if ((rc = mb_server_step(&server, TURN_MS))) {
            snprintf(err, sizeof err, "poll failed: %s", strerror(-rc));
            code = fail(errs, FW_EXIT_FAIL, err);
            break;
        }
        uint64_t now = mono_ms(), beat = atomic_load(&sv.capture_beat_ms);
        uint64_t limit = atomic_load(&sv.capture_stall_ms);
        int hung = beat && now > beat && now - beat > limit;
        if (hung && !stalled)
            fprintf(errs, "phasecam serve: a capture has made no progress for %llu s, expected "
                    "a dark/frame pair within %llu s; the watchdog pings stop (systemd restarts "
                    "the service)\n", (unsigned long long)((now - beat) / 1000u),
                    (unsigned long long)(limit / 1000u));
        stalled = hung;
        fw_notify_tick(&notify, now, !hung);
    }
    fw_notify_send(&notify, "STOPPING=1");
    fw_notify_close(&notify);

    /* stop: abort a running job at its next capture, wait for the worker, light off */
    pthread_mutex_lock(&sv.lock);
    sv.quit = 1;
    atomic_store_explicit(&sv.abort_flag, 1, memory_order_relaxed);
    pthread_cond_signal(&sv.wake);
    pthread_mutex_unlock(&sv.lock);
    pthread_join(worker, NULL);
    http_server_stop(&http);
    int off = hal_light_set(&session.dev.light, 0);
    struct mb_server_stats st = server.stats;
    unsigned conns = server.n_conns;
    mb_server_close(&server);
    fw_devices_close(&session);
    pthread_cond_destroy(&sv.wake);
    pthread_mutex_destroy(&sv.lock);
    if (off) {
        snprintf(err, sizeof err, "light '%s': cannot switch off: %s", session.dev.light.name ?
                 session.dev.light.name : "?", strerror(-off));
        code = fail(errs, FW_EXIT_FAIL, err);
    }
    fprintf(errs, "phasecam serve: stopped%s%s: light off, %u connection%s closed; %llu requests, "
            "%llu exceptions, %llu connections accepted, %llu refused, %llu evicted\n",
            stop_signal ? " by " : "", stop_signal == SIGINT ? "SIGINT" : stop_signal ? "SIGTERM" : "",
            conns, conns == 1 ? "" : "s", (unsigned long long)st.requests,
            (unsigned long long)st.exceptions, (unsigned long long)st.accepted,
            (unsigned long long)st.refused, (unsigned long long)st.evicted);
    return code;
}
