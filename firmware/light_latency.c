/* phasecam light-latency (light_latency.h). The light is switched off and on with long waits to
 * learn the dark and the lit frame's mean, then off, then on once more with frames captured back
 * to back: the first whose mean is past halfway from dark to lit dates the switch. A frame is
 * taken to see the light as it was at its exposure's middle (an integrating sensor crosses half
 * brightness there), so the latency lies between the previous frame's middle and this one's. */
#include "light_latency.h"

#include <errno.h>
#include <string.h>
#include "backends.h"
#include "board.h"
#include "fw_config.h"
#include "fw_util.h"
#include "measurement.h"

const char fw_light_latency_usage[] =
    "phasecam light-latency --board B.conf [--scene S] [--exposure-us US] [--frames N]\n"
    "                       [--wait-us US]\n"
    "  Measures the light's latency: switches it and captures frames back to back until the\n"
    "  frame brightens; prints the latency and the light_settle_us to put in the board file.\n"
    "  --exposure-us: of each frame (default the board's exposure_us; shorter resolves finer);\n"
    "  --frames: at most this many after the switch (default 200); --wait-us: the wait for the\n"
    "  steady dark and lit frames (default 2000000). --scene for the sim backends.\n";

struct latency_args {
    const char *board, *scene;
    uint64_t exposure_us, frames, wait_us;
};

static int parse_args(int n, char *const *rest, struct latency_args *a, int *help, char *err,
                      size_t len)
{
    memset(a, 0, sizeof *a);
    a->frames = 200;
    a->wait_us = 2000000;
    *help = 0;
    for (int i = 0; i < n; i++) {
        const char *arg = rest[i], *eq = strchr(arg, '=');
        char name[32];
        size_t nl = eq ? (size_t)(eq - arg) : strlen(arg);
        if (!strcmp(arg, "--help") || !strcmp(arg, "-h")) {
            *help = 1;
            return 0;
        }
        if (nl >= sizeof name || strncmp(arg, "--", 2))
            return fw_errf(-EINVAL, err, len, "phasecam light-latency: '%.60s' is not an option, "
                           "expected --board, --scene, --exposure-us, --frames or --wait-us", arg);
        memcpy(name, arg, nl);
        name[nl] = '\0';
        const char *v = eq ? eq + 1 : i + 1 < n ? rest[++i] : NULL;
        if (!v || !v[0])
            return fw_errf(-EINVAL, err, len, "phasecam light-latency: %s needs a value", name);
        uint64_t *num = !strcmp(name, "--exposure-us") ? &a->exposure_us
                        : !strcmp(name, "--frames")    ? &a->frames
                        : !strcmp(name, "--wait-us")   ? &a->wait_us : NULL;
        uint64_t max = num == &a->frames ? 100000 : num == &a->wait_us ? 60000000 : 60000000;
        if (!strcmp(name, "--board"))
            a->board = v;
        else if (!strcmp(name, "--scene"))
            a->scene = v;
        else if (!num)
            return fw_errf(-EINVAL, err, len, "phasecam light-latency: unknown option '%.40s', "
                           "expected --board, --scene, --exposure-us, --frames or --wait-us", name);
        else if (fw_parse_u64(v, max, num) || *num < 1)
            return fw_errf(-EINVAL, err, len, "phasecam light-latency: %s '%.40s', expected a "
                           "whole number 1 to %llu", name, v, (unsigned long long)max);
    }
    if (!a->board)
        return fw_errf(-EINVAL, err, len, "phasecam light-latency: expected --board B.conf");
    return 0;
}

struct probe {
    const struct fw_devices *dev;
    uint32_t w, h, timeout_ms;
    uint16_t *buf;
};

/* One frame: its mean in DN and the middle of its exposure on the clock (the camera's start
 * time when it gives one, else the clock read before the capture). */
static int capture_mean(const struct probe *p, uint32_t exposure_us, double *mean,
                        uint64_t *mid_ns, char *err, size_t len)
{
    uint64_t before = 0;
    int rc = hal_clock_now_ns(&p->dev->clock, &before);
    if (rc)
        return fw_errf(rc, err, len, "clock '%s': cannot read it: %s", p->dev->clock.name,
                       strerror(-rc));
    struct hal_frame_info info;
    memset(&info, 0, sizeof info);
    rc = hal_camera_capture(&p->dev->camera, p->buf, FW_FRAME_MAX_SAMPLES * sizeof(uint16_t),
                            p->timeout_ms, &info);
    if (rc)
        return fw_errf(rc, err, len, "camera '%s': capture failed: %s (%d)", p->dev->camera.name,
                       strerror(-rc), rc);
    if (info.width != p->w || info.height != p->h || info.stride < info.width ||
        info.format != HAL_PIXFMT_MONO16)
        return fw_errf(-EPROTO, err, len, "camera '%s': a %ux%u frame (format %d), expected "
                       "%ux%u MONO16", p->dev->camera.name, info.width, info.height,
                       (int)info.format, p->w, p->h);
    double sum = 0.0;
    for (uint32_t y = 0; y < info.height; y++)
        for (uint32_t x = 0; x < info.width; x++)
            sum += p->buf[(size_t)y * info.stride + x];
    *mean = sum / ((double)info.width * info.height);
    *mid_ns = (info.timestamp_ns ? info.timestamp_ns : before) + (uint64_t)exposure_us * 500u;
    return 0;
}

static int switch_and_wait(const struct fw_devices *dev, int on, uint64_t wait_us, char *err,
                           size_t len)
{
    int rc = hal_light_set(&dev->light, on);
    if (rc)
        return fw_errf(rc, err, len, "light '%s': cannot switch %s: %s (%d)", dev->light.name,
                       on ? "on" : "off", strerror(-rc), rc);
    rc = wait_us ? hal_clock_sleep_us(&dev->clock, wait_us) : 0;
    return rc ? fw_errf(rc, err, len, "clock '%s': cannot wait: %s", dev->clock.name,
                        strerror(-rc)) : 0;
}

static int measure(const struct fw_devices *dev, const struct fw_board *b,
                   const struct latency_args *a, FILE *out, char *err, size_t len)
{
    uint32_t e_us = a->exposure_us ? (uint32_t)a->exposure_us : b->exposure_us;
    struct probe p = {dev, b->sensor_width_px, b->sensor_height_px,
                      b->capture_timeout_ms + e_us / 1000u, fw_frame_buffer()};
    int rc = hal_camera_configure(&dev->camera, p.w, p.h, HAL_PIXFMT_MONO16);
    if (!rc)
        rc = hal_camera_set_exposure_us(&dev->camera, e_us);
    if (!rc)
        rc = hal_camera_set_gain(&dev->camera, b->analogue_gain);
    if (rc)
        return fw_errf(rc, err, len, "camera '%s': cannot set up %ux%u MONO16 at %u us: %s (%d)",
                       dev->camera.name, p.w, p.h, e_us, strerror(-rc), rc);
    double dark = 0, lit = 0, m = 0;
    uint64_t mid = 0, t0 = 0;
    if ((rc = switch_and_wait(dev, 0, a->wait_us, err, len)) ||
        (rc = capture_mean(&p, e_us, &dark, &mid, err, len)) ||
        (rc = switch_and_wait(dev, 1, a->wait_us, err, len)) ||
        (rc = capture_mean(&p, e_us, &lit, &mid, err, len)) ||
        (rc = switch_and_wait(dev, 0, a->wait_us, err, len)))
        return rc;
    if (!(lit - dark >= 1.0))
        return fw_errf(-ENODATA, err, len, "light '%s' does not brighten the frame: dark %.2f DN, "
                       "lit %.2f DN (means at %u us), expected the lit frame at least 1 DN "
                       "brighter: a longer --exposure-us, or the light aimed at the camera",
                       dev->light.name, dark, lit, e_us);
    double half = dark + 0.5 * (lit - dark);
    if ((rc = switch_and_wait(dev, 1, 0, err, len)) ||
        (rc = hal_clock_now_ns(&dev->clock, &t0)))
        return rc < 0 && !err[0] ? fw_errf(rc, err, len, "clock: %s", strerror(-rc)) : rc;
    uint64_t prev_mid = t0;
    for (uint64_t k = 0; k < a->frames; k++) {
        if ((rc = capture_mean(&p, e_us, &m, &mid, err, len)))
            return rc;
        if (m > half) {
            double lo_ms = prev_mid > t0 ? (double)(prev_mid - t0) * 1e-6 : 0.0;
            double hi_ms = mid > t0 ? (double)(mid - t0) * 1e-6 : 0.0;
            fprintf(out, "light-latency: light '%s', frames of %u us: dark %.2f DN, lit %.2f DN "
                    "(frame means)\n", dev->light.name, e_us, dark, lit);
            fprintf(out, "light-latency: frame %llu after the switch was past halfway (%.2f DN): "
                    "the light showed between %.3f and %.3f ms after the switch returned\n",
                    (unsigned long long)k + 1, m, lo_ms, hi_ms);
            fprintf(out, "light_settle_us = %llu   # the upper bound, for the board file\n",
                    (unsigned long long)((mid - t0 + 999u) / 1000u));
            return 0;
        }
        prev_mid = mid;
    }
    return fw_errf(-ETIMEDOUT, err, len, "light '%s': no frame brightened past halfway (%.2f DN) "
                   "within %llu frames of %u us after the switch (the last %.2f DN), expected "
                   "more --frames", dev->light.name, half, (unsigned long long)a->frames, e_us, m);
}

int fw_cmd_light_latency(int n, char *const *rest, FILE *out, FILE *errs)
{
    char err[FW_ERR_MAX] = "";
    struct latency_args a;
    int help;
    if (parse_args(n, rest, &a, &help, err, sizeof err)) {
        fprintf(errs, "%s\n(phasecam light-latency --help for its usage)\n", err);
        return FW_EXIT_USAGE;
    }
    if (help)
        return fputs(fw_light_latency_usage, out), FW_EXIT_OK;
    static struct fw_board board;
    int rc = fw_board_load(a.board, &board, err, sizeof err);
    if (rc)
        return fprintf(errs, "phasecam: %s\n", err), fw_exit_status(rc, FW_ORIGIN_INPUT);
    struct fw_backend_env env = {a.board, a.scene, 0, 0};
    struct fw_session ses;
    rc = fw_devices_open(&board, &env, &ses, err, sizeof err);
    if (rc)
        return fprintf(errs, "phasecam: %s\n", err), fw_exit_status(rc, FW_ORIGIN_INPUT);
    rc = measure(&ses.dev, &board, &a, out, err, sizeof err);
    int off = hal_light_set(&ses.dev.light, 0);
    fw_devices_close(&ses);
    if (rc)
        return fprintf(errs, "phasecam: %s\n", err), fw_exit_status(rc, FW_ORIGIN_DEVICE);
    if (off)
        return fprintf(errs, "phasecam: light cannot switch off: %s\n", strerror(-off)),
               FW_EXIT_FAIL;
    return FW_EXIT_OK;
}
