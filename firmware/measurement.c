/* The capture sequence, the measurement loop over the pipeline, and the static buffers. */
#include "measurement.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include "report.h"
#include "drm/light_pattern.h"

static uint16_t frame_buf[FW_FRAME_MAX_SAMPLES];
static uint16_t dark_buf[FW_FRAME_MAX_SAMPLES];
static pc_measurement measurement;
static pc_workspace workspace;
static pc_result result;
/* a colour measurement's g and b (r goes where a mono result goes) */
static pc_result channel_results[PC_MAX_CHANNELS - 1];
static uint32_t last_channels = 1;
static int last_cfa = PC_CFA_MONO;
static uint32_t last_lit; /* a colour frame's one channel, measured alone (1 << PC_CH_*); 0 */
/* a light_colors sequence: each colour's result, then its colours as the channels' names */
static pc_result colour_results[FW_MAX_LIGHT_COLORS];
static int last_sequence;
static uint8_t last_colours[PC_MAX_CHANNELS];
_Static_assert(FW_MAX_LIGHT_COLORS == PC_MAX_CHANNELS && (int)FW_LIGHT_RED == (int)PC_CH_R &&
               (int)FW_LIGHT_GREEN == (int)PC_CH_G && (int)FW_LIGHT_BLUE == (int)PC_CH_B,
               "light_colors' colours are numbered as the pipeline's channels");
_Static_assert(sizeof frame_buf == (size_t)4056 * 3040 * sizeof(uint16_t),
               "frame buffers hold one 4056x3040 MONO16 frame each");
_Static_assert(FW_MAX_EXPOSURES == PC_MAX_EXPOSURES, "firmware and pipeline brackets differ");
_Static_assert((int)HAL_CFA_NONE == (int)PC_CFA_MONO && (int)HAL_CFA_RGGB == (int)PC_CFA_RGGB &&
               (int)HAL_CFA_BGGR == (int)PC_CFA_BGGR && (int)HAL_CFA_GRBG == (int)PC_CFA_GRBG &&
               (int)HAL_CFA_GBRG == (int)PC_CFA_GBRG,
               "hal.h's CFA orders are numbered as pc.h's");
_Static_assert(FW_MAX_FRAMES_PER_EXPOSURE == PC_MAX_FRAMES_PER_EXPOSURE,
               "firmware and pipeline frame averaging differ");
_Static_assert(FW_MAX_WIDTH_PX <= PC_MAX_FRAME_SIDE && FW_MAX_HEIGHT_PX <= PC_MAX_FRAME_SIDE,
               "the pipeline cannot bin a frame this large");

uint16_t *fw_frame_buffer(void) { return frame_buf; }
uint16_t *fw_dark_buffer(void) { return dark_buf; }
pc_workspace *fw_workspace(void) { return &workspace; }
pc_result *fw_result(void) { return &result; }

void fw_capture_plan_from_board(const struct fw_board *b, struct fw_capture_plan *plan)
{
    memset(plan, 0, sizeof *plan);
    plan->width_px = b->sensor_width_px;
    plan->height_px = b->sensor_height_px;
    plan->bit_depth = b->bit_depth;
    plan->exposure_us = b->exposure_us;
    plan->n_exposures = b->n_exposures;
    for (uint32_t i = 0; i < b->n_exposures && i < FW_MAX_EXPOSURES; i++)
        plan->exposures_us[i] = b->exposures_us[i];
    plan->frames_per_exposure = b->frames_per_exposure ? b->frames_per_exposure : 1;
    plan->analogue_gain = b->analogue_gain;
    plan->timeout_ms = b->capture_timeout_ms;
    plan->light_settle_us = b->light_settle_us;
    plan->cfa_auto = b->cfa == FW_CFA_AUTO;
    plan->n_light_colors = b->n_light_colors <= FW_MAX_LIGHT_COLORS ? b->n_light_colors : 0;
    memcpy(plan->light_colors, b->light_colors, sizeof plan->light_colors);
    struct hal_light_pattern pattern; /* the board's light_color (checked when it was loaded) */
    char msg[200];
    plan->lit_channels = fw_board_light_pattern(b, &pattern, msg, sizeof msg) == 0
                             ? fw_lit_channels(pattern.rgb) : 0;
}

uint32_t fw_lit_channels(const uint8_t rgb[3])
{
    uint32_t mask = 0, n = 0;
    for (uint32_t c = 0; c < PC_MAX_CHANNELS; c++)
        if (rgb[c]) { mask |= 1u << c; n++; }
    return n == 1 ? mask : 0;
}

/* The one channel of a lit_channels mask, -1 if it has none or several. */
static int single_channel(uint32_t mask)
{
    for (int c = 0; c < PC_MAX_CHANNELS; c++)
        if (mask == 1u << c) return c;
    return -1;
}

int fw_errno_from_pc(pc_status st)
{
    switch (st) {
    case PC_OK: return 0;
    case PC_ERR_ARGUMENT:
    case PC_ERR_FRAME: return -EINVAL;
    case PC_ERR_NO_BEAM:
    case PC_ERR_NO_DATA: return -ENODATA;
    }
    return -EPROTO;
}

static void progress(const struct fw_capture_plan *p, int pct)
{
    if (p->progress) p->progress(p->progress_ctx, pct);
}

/* Progress of the running measurement (one at a time, as the buffers are static): three steps
 * per pair (dark captured, frame captured, pair binned) over 0 to FW_PROGRESS_CAPTURED %; no
 * measurement running (steps_total 0): nothing. */
static uint32_t steps_done, steps_total;

static void steps_reach(const struct fw_capture_plan *p, uint32_t done)
{
    if (!steps_total || done <= steps_done)
        return;
    steps_done = done < steps_total ? done : steps_total;
    progress(p, (int)(FW_PROGRESS_CAPTURED * steps_done / steps_total));
}

static const char *dev_name(const char *n) { return n ? n : "?"; }

const char *fw_fault_name(enum fw_fault f)
{
    static const char *const names[] = {"none", "device", "camera_timeout", "short_frame",
                                        "corrupt_frame", "camera_gone", "light_switch",
                                        "light_readback"};
    return (unsigned)f < sizeof names / sizeof names[0] ? names[f] : "unknown";
}

/* Records the first fault of a capture; returns rc. */
static int fault(const struct fw_capture_plan *plan, enum fw_fault f, int rc)
{
    if (plan->fault && *plan->fault == FW_FAULT_NONE)
        *plan->fault = f;
    return rc;
}

/* a camera call's failure: vanished, timed out, or another */
static int camera_fault(const struct fw_capture_plan *plan, int rc)
{
    return fault(plan, rc == -ENODEV ? FW_FAULT_CAMERA_GONE
                       : rc == -ETIMEDOUT ? FW_FAULT_CAMERA_TIMEOUT : FW_FAULT_DEVICE, rc);
}

int fw_light_confirm_off(const struct fw_devices *dev, char *err, size_t err_len)
{
    int on = 1, rc = hal_light_get(&dev->light, &on);
    if (rc == -ENOSYS)
        return fw_errf(rc, err, err_len, "light '%s' cannot be read back", dev_name(dev->light.name));
    if (rc)
        return fw_errf(rc, err, err_len, "light '%s': cannot read it back: %s",
                       dev_name(dev->light.name), strerror(-rc));
    if (on)
        return fw_errf(-EIO, err, err_len, "light '%s' reads back on; the beam may be on",
                       dev_name(dev->light.name));
    return 0;
}

static int set_light(const struct fw_devices *dev, int on, const struct fw_capture_plan *plan,
                     char *err, size_t err_len)
{
    int rc = hal_light_set(&dev->light, on);
    if (rc)
        return fault(plan, FW_FAULT_LIGHT_SWITCH,
                     fw_errf(rc, err, err_len, "light '%s': cannot switch %s: %s (%d)",
                             dev_name(dev->light.name), on ? "on" : "off", strerror(-rc), rc));
    int state = on;
    rc = hal_light_get(&dev->light, &state);
    if (rc == 0 && state != on)
        return fault(plan, FW_FAULT_LIGHT_READBACK,
                     fw_errf(-EIO, err, err_len, "light '%s': switched %s but reads back %s",
                             dev_name(dev->light.name), on ? "on" : "off", state ? "on" : "off"));
    if (plan->light_settle_us) {
        rc = hal_clock_sleep_us(&dev->clock, plan->light_settle_us);
        if (rc && rc != -ENOSYS)
            return fw_errf(rc, err, err_len, "clock '%s': cannot wait %u us for the light: %s",
                           dev_name(dev->clock.name), plan->light_settle_us, strerror(-rc));
    }
    return 0;
}

static int capture_one(const struct fw_devices *dev, const struct fw_capture_plan *plan,
                       uint16_t *buf, const char *what, pc_frame *view,
                       struct hal_frame_info *info, char *err, size_t err_len)
{
    const char *cam = dev_name(dev->camera.name);
    memset(info, 0, sizeof *info);
    int rc = hal_camera_capture(&dev->camera, buf, sizeof frame_buf, plan->timeout_ms, info);
    if (rc)
        return camera_fault(plan, fw_errf(rc, err, err_len, "camera '%s': capture of the %s failed: "
                                          "%s (%d)", cam, what, strerror(-rc), rc));
    if (info->format == HAL_PIXFMT_MONO16 && info->width == plan->width_px &&
        info->height < plan->height_px && info->stride >= info->width)
        return fault(plan, FW_FAULT_SHORT_FRAME,
                     fw_errf(-EPROTO, err, err_len, "camera '%s': short frame: the %s has %u of "
                             "%u rows, expected a whole %ux%u frame", cam, what, info->height,
                             plan->height_px, plan->width_px, plan->height_px));
    if (info->format != HAL_PIXFMT_MONO16 || info->width != plan->width_px ||
        info->height != plan->height_px || info->stride < info->width ||
        (size_t)info->stride * info->height > FW_FRAME_MAX_SAMPLES)
        return fw_errf(-EPROTO, err, err_len,
                       "camera '%s': %s is %ux%u stride %u format %d, expected %ux%u MONO16", cam,
                       what, info->width, info->height, info->stride, (int)info->format,
                       plan->width_px, plan->height_px);
    /* a sample above the sensor's largest value is no measurement: a garbled transfer */
    if (plan->bit_depth < 16) {
        const uint16_t max = (uint16_t)((1u << plan->bit_depth) - 1u);
        size_t above = 0, first = 0;
        for (uint32_t y = 0; y < info->height; y++) {
            const uint16_t *row = buf + (size_t)y * info->stride;
            for (uint32_t x = 0; x < info->width; x++)
                if (row[x] > max && !above++)
                    first = (size_t)y * info->width + x;
        }
        if (above)
            return fault(plan, FW_FAULT_CORRUPT_FRAME,
                         fw_errf(-EBADMSG, err, err_len, "camera '%s': corrupt frame: the %s has %zu "
                                 "samples above %u, the largest at %u bits (the first at x %zu, y "
                                 "%zu), expected none", cam, what, above, max, plan->bit_depth,
                                 first % info->width, first / info->width));
    }
    double sat = info->saturation_dn > 0.0 ? info->saturation_dn
                                           : (double)((1u << plan->bit_depth) - 1u);
    *view = (pc_frame){buf, PC_PIXFMT_U16, info->width, info->height, info->stride, sat};
    return 0;
}

int fw_capture_pair(const struct fw_devices *dev, const struct fw_capture_plan *plan,
                    struct fw_capture *out, char *err, size_t err_len)
{
    const char *cam = dev_name(dev->camera.name);
    if (plan->width_px == 0 || plan->height_px == 0 ||
        (size_t)plan->width_px * plan->height_px > FW_FRAME_MAX_SAMPLES)
        return fw_errf(-EINVAL, err, err_len,
                       "capture of %ux%u asked, expected 1 to %zu pixels (the frame buffers)",
                       plan->width_px, plan->height_px, FW_FRAME_MAX_SAMPLES);
    if (plan->bit_depth < 1 || plan->bit_depth > 16)
        return fw_errf(-EINVAL, err, err_len, "bit depth %u, expected 1 to 16", plan->bit_depth);
    struct hal_camera_info ci;
    memset(&ci, 0, sizeof ci);
    int rc = hal_camera_get_info(&dev->camera, &ci);
    if (rc == 0 && ci.max_width && ci.max_height &&
        (plan->width_px > ci.max_width || plan->height_px > ci.max_height))
        return fw_errf(-EINVAL, err, err_len, "camera '%s' is at most %ux%u, the board asks %ux%u",
                       cam, ci.max_width, ci.max_height, plan->width_px, plan->height_px);
    if (rc && rc != -ENOSYS)
        return camera_fault(plan, fw_errf(rc, err, err_len, "camera '%s': cannot read its info: "
                                          "%s (%d)", cam, strerror(-rc), rc));
    if ((rc = hal_camera_configure(&dev->camera, plan->width_px, plan->height_px,
                                   HAL_PIXFMT_MONO16)))
        return camera_fault(plan, rc), fw_errf(rc, err, err_len, "camera '%s': cannot configure %ux%u MONO16: %s (%d)%s",
                       cam, plan->width_px, plan->height_px, strerror(-rc), rc,
                       rc == -EINVAL ? ", expected a size and format the camera supports" : "");
    if ((rc = hal_camera_set_exposure_us(&dev->camera, plan->exposure_us)))
        return camera_fault(plan, rc), fw_errf(rc, err, err_len, "camera '%s': cannot set exposure %u us: %s (%d)", cam,
                       plan->exposure_us, strerror(-rc), rc);
    if ((rc = hal_camera_set_gain(&dev->camera, plan->analogue_gain)))
        return camera_fault(plan, rc), fw_errf(rc, err, err_len, "camera '%s': cannot set analogue gain %g: %s (%d)", cam,
                       plan->analogue_gain, strerror(-rc), rc);

    rc = set_light(dev, 0, plan, err, err_len);
    if (!rc)
        rc = capture_one(dev, plan, dark_buf, "dark frame (light off)", &out->dark, &out->dark_info,
                         err, err_len);
    if (!rc) {
        steps_reach(plan, steps_done + 1); /* the dark of this pair */
        rc = set_light(dev, 1, plan, err, err_len);
    }
    if (!rc)
        rc = capture_one(dev, plan, frame_buf, "frame (light on)", &out->frame, &out->frame_info,
                         err, err_len);
    /* the light goes off whatever happened; the first error is the one reported */
    int off = hal_light_set(&dev->light, 0);
    if (rc)
        return rc;
    if (off)
        return fault(plan, FW_FAULT_LIGHT_SWITCH,
                     fw_errf(off, err, err_len, "light '%s': cannot switch off after the frame: %s "
                             "(%d); the beam may be on", dev_name(dev->light.name), strerror(-off),
                             off));
    if (out->frame.stride != out->dark.stride)
        return fw_errf(-EPROTO, err, err_len, "camera '%s': frame stride %u but dark stride %u", cam,
                       out->frame.stride, out->dark.stride);
    return 0;
}

void fw_bracket_from_plan(const struct fw_capture_plan *plan, pc_bracket *b)
{
    pc_bracket_single(b, plan->exposure_us);
    if (plan->n_exposures > 0 && plan->n_exposures <= PC_MAX_EXPOSURES) {
        memcpy(b->exposures_us, plan->exposures_us, plan->n_exposures * sizeof(uint32_t));
        b->n_exposures = plan->n_exposures;
    }
    b->frames_per_exposure = plan->frames_per_exposure ? plan->frames_per_exposure : 1;
}

/* Every pair of the bracket into m, longest exposure first; *done counts the pairs binned. */
static int pairs_into(const struct fw_pair_source *src, const struct fw_capture_plan *plan,
                      const pc_bracket *b, pc_measurement *m, uint32_t total, uint32_t *done,
                      char *err, size_t err_len)
{
    static pc_settings auto_settings;
    for (uint32_t i = 0; i < b->n_exposures; i++) {
        const uint32_t exposure_us = pc_measurement_exposure_us(m, i);
        for (uint32_t j = 0; j < b->frames_per_exposure; j++) {
            if (plan->abort_flag && atomic_load_explicit(plan->abort_flag, memory_order_relaxed))
                return fw_errf(-ECANCELED, err, err_len, "measurement aborted after %u of %u frames",
                               *done, total);
            pc_frame f, d;
            int rc = src->get(src->ctx, exposure_us, j, &f, &d, err, err_len);
            if (rc) return rc;
            steps_reach(plan, 3u * *done + 2u); /* dark and frame in (any source) */
            /* cfa = auto: the camera says with its first frame what its raw frames hold */
            if (*done == 0 && plan->cfa_auto && src->cfa) {
                const int cfa = src->cfa(src->ctx);
                if (cfa >= PC_CFA_MONO && cfa <= PC_CFA_LAST && cfa != m->settings.cfa) {
                    char msg[256];
                    auto_settings = m->settings;
                    auto_settings.cfa = cfa;
                    if (pc_measurement_init(m, &auto_settings, b, m->reference, m->ws, msg,
                                            sizeof msg) != PC_OK)
                        return fw_errf(-EINVAL, err, err_len, "camera's colour filter %s: %s",
                                       pc_cfa_name(cfa), msg);
                }
            }
            pc_status st = pc_measurement_add_pair(m, &f, &d, exposure_us);
            if (st == PC_ERR_NO_BEAM) return 0;
            if (st != PC_OK)
                return fw_errf(-EINVAL, err, err_len, "frame and dark at %u us: %s (%ux%u), expected "
                               "the size of the first frame and a dark of the same size and format",
                               exposure_us, pc_status_str(st), f.width, f.height);
            ++*done;
            steps_reach(plan, 3u * *done);
        }
        if (m->failed != PC_OK) break;
    }
    return 0;
}

int fw_measure_pairs(const struct fw_pair_source *src, const struct fw_capture_plan *plan,
                     const pc_bracket *b, const pc_settings *s, const pc_reference *ref,
                     pc_reference *ref_out, pc_result *out, char *err, size_t err_len)
{
    char msg[256];
    pc_measurement *m = &measurement;
    /* cfa = auto with a colour reference: colour until the camera's first frame says which */
    static pc_settings provisional;
    provisional = *s;
    /* a light of one primary: on a colour camera the centre from that channel, the result its */
    const int lit_ch = single_channel(plan->lit_channels);
    if (lit_ch >= 0) provisional.lit_channels = plan->lit_channels;
    if (plan->cfa_auto && !ref_out && ref && ref->valid && ref->channels > 1 &&
        provisional.cfa == PC_CFA_MONO)
        provisional.cfa = PC_CFA_RGGB;
    if (pc_measurement_init(m, &provisional, b, ref_out ? NULL : ref, &workspace, msg,
                            sizeof msg) != PC_OK)
        return fw_errf(-EINVAL, err, err_len, "settings: %s", msg);
    const uint32_t total = pc_measurement_pairs_left(m);
    uint32_t done = 0;
    steps_done = 0;
    steps_total = 3u * total;
    progress(plan, 0);
    int rc = pairs_into(src, plan, b, m, total, &done, err, err_len);
    steps_total = 0;
    if (rc) return rc;
    if (plan->stage) plan->stage(plan->progress_ctx, FW_STAGE_PROCESSING);
    const uint32_t shortest_us = pc_measurement_exposure_us(m, b->n_exposures - 1);
    last_channels = 1;
    last_cfa = PC_CFA_MONO;
    last_sequence = 0;
    last_lit = 0;
    const int one = lit_ch >= 0 && !ref_out && m->channels > 1;
    pc_status st = ref_out ? pc_measurement_finish_reference(m, ref_out, out)
                   : one   ? pc_measurement_finish_channel(m, (uint32_t)lit_ch, out)
                           : pc_measurement_finish(m, out);
    uint32_t failed_ch = one && st != PC_OK ? (uint32_t)lit_ch : 0;
    /* a colour frame: g and b, each on its own (r was the first) */
    for (uint32_t ch = 1; st == PC_OK && !ref_out && !one && ch < m->channels; ch++) {
        st = pc_measurement_finish_channel(m, ch, &channel_results[ch - 1]);
        if (st != PC_OK) {
            failed_ch = ch;
            out = &channel_results[ch - 1];
        }
    }
    if (!ref_out) {
        last_channels = one ? 1 : m->channels;
        last_cfa = m->settings.cfa;
        last_lit = one ? 1u << lit_ch : 0;
    }
    progress(plan, 100);
    if (st == PC_OK) return 0;
    if (one && failed_ch == 0 && st == PC_ERR_NO_DATA)
        return fw_errf(-ENODATA, err, err_len, "pipeline: channel r of the %s frame: %s in %u bins",
                       pc_cfa_name(m->settings.cfa), pc_status_str(st), out->bins);
    if (failed_ch)
        return fw_errf(-ENODATA, err, err_len, "pipeline: channel %s of the %s frame: %s in %u bins",
                       pc_channel_name(failed_ch), pc_cfa_name(m->settings.cfa), pc_status_str(st),
                       out->bins);
    char flags[256];
    fw_flag_list(flags, sizeof flags, out->global_flags, 1);
    switch (st) {
    case PC_ERR_NO_BEAM: /* clear water still shows the spot; without it a reference is useless */
        return fw_errf(-ENODATA, err, err_len, "%s: no beam found (no direct spot in the %u us frame), "
                       "expected the beam's spot in the frame or a centre given (flags: %s)",
                       ref_out ? "reference" : "pipeline", pc_measurement_exposure_us(m, 0), flags);
    case PC_ERR_NO_DATA:
        if (ref_out)
            return fw_errf(-ENODATA, err, err_len, "reference: the direct spot saturated even at %u "
                           "us, expected an exposure short enough to leave it unsaturated (flags: "
                           "%s)", shortest_us, flags);
        return fw_errf(-ENODATA, err, err_len, "pipeline: no valid bin in %u bins over %u "
                       "exposure%s (flags: %s)%s", out->bins, b->n_exposures,
                       b->n_exposures == 1 ? "" : "s", flags,
                       out->global_flags & PC_GFLAG_CENTER_OUTSIDE
                           ? ": the beam's centre is outside the frame, expected it inside" : "");
    default:
        return fw_errf(fw_errno_from_pc(st), err, err_len, "pipeline: %s", pc_status_str(st));
    }
}

/* ---- the devices as the source of pairs ---- */
struct hal_source {
    const struct fw_devices *dev;
    const struct fw_capture_plan *plan;
    uint32_t cfa; /* the last frame's, as the camera reported it */
};

static int hal_cfa(void *ctx) { return (int)((const struct hal_source *)ctx)->cfa; }

static int hal_pair(void *ctx, uint32_t exposure_us, uint32_t index, pc_frame *frame,
                    pc_frame *dark, char *err, size_t err_len)
{
    (void)index;
    struct hal_source *h = ctx;
    struct fw_capture_plan p = *h->plan;
    p.exposure_us = exposure_us;
    struct fw_capture cap;
    int rc = fw_capture_pair(h->dev, &p, &cap, err, err_len);
    if (rc) return rc;
    *frame = cap.frame;
    *dark = cap.dark;
    h->cfa = cap.frame_info.cfa <= HAL_CFA_GBRG ? cap.frame_info.cfa : HAL_CFA_NONE;
    return 0;
}

static int on_devices(const struct fw_devices *dev, const struct fw_capture_plan *plan,
                      const pc_settings *s, const pc_reference *ref, pc_reference *ref_out,
                      pc_result *out, char *err, size_t err_len)
{
    if (plan->fault)
        *plan->fault = FW_FAULT_NONE;
    struct hal_source h = {dev, plan, HAL_CFA_NONE};
    struct fw_pair_source src = {hal_pair, &h, hal_cfa};
    pc_bracket b;
    fw_bracket_from_plan(plan, &b);
    int rc = fw_measure_pairs(&src, plan, &b, s, ref, ref_out, out, err, err_len);
    /* the light goes off whatever happened; the first error is the one reported */
    int off = hal_light_set(&dev->light, 0);
    if (off)
        (void)fault(plan, FW_FAULT_LIGHT_SWITCH, off);
    if (off && !rc)
        rc = fw_errf(off, err, err_len, "light '%s': cannot switch off after the measurement: %s "
                     "(%d); the beam may be on", dev_name(dev->light.name), strerror(-off), off);
    else if (off && err && err_len) {
        char also[160];
        snprintf(also, sizeof also, "and light '%s' cannot switch off either: %s (%d); the beam "
                 "may be on", dev_name(dev->light.name), strerror(-off), off);
        fw_join(err, err_len, "; ", also);
    }
    return rc;
}

/* Progress over a light_colors sequence: colour k of n gets its share of 0 to 100 %. */
struct sequence_progress {
    const struct fw_capture_plan *plan;
    uint32_t k, n;
};

static void sequence_progress(void *ctx, int pct)
{
    const struct sequence_progress *q = ctx;
    progress(q->plan, (int)((q->k * 100u + (uint32_t)pct) / q->n));
}

static void sequence_stage(void *ctx, enum fw_measure_stage stage)
{
    const struct sequence_progress *q = ctx;
    if (q->k + 1 == q->n && q->plan->stage) q->plan->stage(q->plan->progress_ctx, stage);
}

/* light_colors: the bracket once per colour, the light showing it; colour k's result (its
 * sensor channel's on a colour camera) becomes channel k. */
static int colour_sequence(const struct fw_devices *dev, const struct fw_capture_plan *plan,
                           const pc_settings *s, pc_result *out, char *err, size_t err_len)
{
    const uint32_t n = plan->n_light_colors;
    struct sequence_progress q = {plan, 0, n};
    struct fw_capture_plan p = *plan;
    p.progress = plan->progress ? sequence_progress : NULL;
    p.stage = sequence_stage;
    p.progress_ctx = &q;
    for (uint32_t k = 0; k < n; k++) {
        const uint8_t colour = plan->light_colors[k];
        uint8_t rgb[3] = {0, 0, 0};
        rgb[colour] = 0xFF;
        q.k = k;
        int rc = hal_light_set_color(&dev->light, rgb);
        if (rc)
            return fault(plan, FW_FAULT_LIGHT_SWITCH,
                         fw_errf(rc, err, err_len, "light '%s': cannot show %s (light_colors): %s "
                                 "(%d)", dev_name(dev->light.name), fw_light_color_name(colour),
                                 strerror(-rc), rc));
        p.lit_channels = 1u << colour;
        rc = on_devices(dev, &p, s, NULL, NULL, out, err, err_len);
        if (rc) {
            char why[FW_ERR_MAX];
            snprintf(why, sizeof why, "%s", err ? err : "");
            return fw_errf(rc, err, err_len, "light_colors, %s (colour %u of %u): %s",
                           fw_light_color_name(colour), k + 1, n, why);
        }
        colour_results[k] = *out;
    }
    *out = colour_results[0];
    for (uint32_t k = 1; k < n; k++) channel_results[k - 1] = colour_results[k];
    last_channels = n;
    last_sequence = 1;
    memcpy(last_colours, plan->light_colors, n);
    return 0;
}

static int refuse_sequence_reference(const struct fw_capture_plan *plan, char *err, size_t err_len)
{
    return fw_errf(-EINVAL, err, err_len, "light_colors (%u colours) with a reference: one clear-"
                   "water reference cannot serve several colours, expected no reference (no "
                   "--reference, no reference_file) or light_color with the reference's colour",
                   plan->n_light_colors);
}

int fw_measure_devices(const struct fw_devices *dev, const struct fw_capture_plan *plan,
                       const pc_settings *s, const pc_reference *ref, pc_result *out, char *err,
                       size_t err_len)
{
    if (plan->n_light_colors > FW_MAX_LIGHT_COLORS)
        return fw_errf(-EINVAL, err, err_len, "light_colors: %u colours, expected 1 to %d",
                       plan->n_light_colors, FW_MAX_LIGHT_COLORS);
    if (plan->n_light_colors && ref && ref->valid)
        return refuse_sequence_reference(plan, err, err_len);
    if (plan->n_light_colors)
        return colour_sequence(dev, plan, s, out, err, err_len);
    return on_devices(dev, plan, s, ref, NULL, out, err, err_len);
}

int fw_reference_devices(const struct fw_devices *dev, const struct fw_capture_plan *plan,
                         const pc_settings *s, pc_reference *ref, char *err, size_t err_len)
{
    if (plan->n_light_colors)
        return refuse_sequence_reference(plan, err, err_len);
    return on_devices(dev, plan, s, NULL, ref, &result, err, err_len);
}

void fw_channels_of(const pc_result *out, struct fw_channels *c)
{
    memset(c, 0, sizeof *c);
    c->n = last_channels;
    c->cfa = last_cfa;
    c->r[0] = out;
    for (uint32_t ch = 1; ch < c->n && ch < PC_MAX_CHANNELS; ch++) c->r[ch] = &channel_results[ch - 1];
    c->light_sequence = last_sequence;
    c->lit_channels = c->n == 1 ? last_lit : 0;
    if (last_sequence) memcpy(c->channel, last_colours, sizeof c->channel);
}
