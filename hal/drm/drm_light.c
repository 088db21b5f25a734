/* The DRM light (drm_light.h). libdrm allocates its resource, connector and encoder objects in
 * init only (freed there); the buffers are the kernel's, mapped once to be filled. */
#include "drm_light.h"
#include "light_guard.h"

#include <errno.h>
#include <fcntl.h>
#include <glob.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>
#include <xf86drm.h>
#include <xf86drmMode.h>

enum { BUF_BLACK, BUF_LIT, BUFS };
static const char *const buf_what[BUFS] = {"black", "lit"};

struct drm_buf {
    uint32_t handle, fb_id, pitch;
    uint64_t size;
};

struct drm_light_data {
    int in_use;
    int fd;                  /* -1: not open */
    uint32_t connector_id, crtc_id;
    drmModeModeInfo mode;
    struct drm_buf buf[BUFS];
    int shown;               /* the buffer scanned out (BUF_BLACK before the first flip) */
    int mode_set;            /* the crtc shows one of our buffers */
    int flip_pending;        /* a flip asked for and its event not yet come */
    uint32_t flip_token;     /* the pending flip's, handed to the kernel as its user data */
    int flip_target;
    uint32_t timeout_ms;
    struct hal_light_pattern pattern; /* what the lit buffer shows */
    char card[64], connector[32];
    char name[112];          /* "drm HDMI-A-1" */
    char describe[160];
};

static struct drm_light_data dl = {.fd = -1}; /* one instance per process */

/* ---- showing black on the way out (as the gpiod light switches its beam off) ---- */
static int show_black_now(void)
{
    if (dl.fd < 0 || !dl.mode_set || !dl.buf[BUF_BLACK].fb_id)
        return 0;
    /* a blocking modeset: it supersedes a flip still pending; an ioctl, safe in a handler */
    int rc = drmModeSetCrtc(dl.fd, dl.crtc_id, dl.buf[BUF_BLACK].fb_id, 0, 0, &dl.connector_id,
                            1, &dl.mode);
    if (rc == 0) {
        dl.shown = BUF_BLACK;
        dl.flip_pending = 0;
    }
    return rc < 0 ? (errno ? -errno : rc) : 0;
}

/* on a signal that ends the process (light_guard.h): an ioctl, safe in a handler */
static void black_on_signal(void) { (void)show_black_now(); }

/* Black shown (unless it is), buffers freed, card closed. Safe when nothing is open. */
static void release_all(void)
{
    if (dl.shown != BUF_BLACK || dl.flip_pending)
        (void)show_black_now();
    if (dl.fd >= 0) {
        for (int i = 0; i < BUFS; i++) {
            if (dl.buf[i].fb_id)
                drmModeRmFB(dl.fd, dl.buf[i].fb_id);
            if (dl.buf[i].handle)
                drmModeDestroyDumbBuffer(dl.fd, dl.buf[i].handle);
        }
        close(dl.fd);
    }
    memset(&dl, 0, sizeof dl);
    dl.fd = -1;
}

static int atexit_registered;
static void close_at_exit(void)
{
    if (dl.in_use) {
        hal_light_unguard(black_on_signal);
        release_all();
    }
}

/* ---- opening ---- */
static void list_cards(char *out, size_t n)
{
    out[0] = '\0';
    glob_t g;
    if (glob("/dev/dri/card*", 0, NULL, &g) == 0) {
        size_t used = 0;
        for (size_t i = 0; i < g.gl_pathc; i++)
            if (used + strlen(g.gl_pathv[i]) + 2 < n)
                used += (size_t)snprintf(out + used, n - used, "%s%s", used ? " " : "",
                                         g.gl_pathv[i]);
    }
    globfree(&g);
    if (!out[0])
        snprintf(out, n, "none");
}

static void connector_name(const drmModeConnector *c, char *out, size_t n)
{
    const char *type = drmModeGetConnectorTypeName(c->connector_type);
    snprintf(out, n, "%s-%u", type ? type : "Unknown", c->connector_type_id);
}

static const char *connection_name(drmModeConnection c)
{
    return c == DRM_MODE_CONNECTED ? "connected" : c == DRM_MODE_DISCONNECTED ? "disconnected"
                                                                            : "unknown";
}

/* The crtc for the connector: its encoder's current one, else the first its encoders can use
 * that no other connector of ours drives. 0 if none. */
static uint32_t pick_crtc(int fd, const drmModeRes *res, const drmModeConnector *c)
{
    if (c->encoder_id) {
        drmModeEncoder *enc = drmModeGetEncoder(fd, c->encoder_id);
        uint32_t crtc = enc ? enc->crtc_id : 0;
        drmModeFreeEncoder(enc);
        if (crtc)
            return crtc;
    }
    for (int e = 0; e < c->count_encoders; e++) {
        drmModeEncoder *enc = drmModeGetEncoder(fd, c->encoders[e]);
        if (!enc)
            continue;
        uint32_t possible = enc->possible_crtcs;
        drmModeFreeEncoder(enc);
        for (int k = 0; k < res->count_crtcs && k < 32; k++)
            if (possible & (1u << k))
                return res->crtcs[k];
    }
    return 0;
}

/* The connector the board names, or the first connected one: its id, crtc and mode into dl. */
static int pick_connector(const char *want, char *err, size_t n)
{
    drmModeRes *res = drmModeGetResources(dl.fd);
    if (!res) {
        int e = errno ? errno : ENODEV;
        char cards[256];
        list_cards(cards, sizeof cards);
        return hal_errf(-ENODEV, err, n, "drm card '%s' has no display outputs (drmModeGetResources: "
                        "%s), expected drm_card to be a display controller's card, not a "
                        "render-only GPU's; DRM cards here: %s", dl.card, strerror(e), cards);
    }
    char seen[512] = "";
    size_t used = 0;
    drmModeConnector *chosen = NULL;
    for (int i = 0; i < res->count_connectors && !chosen; i++) {
        drmModeConnector *c = drmModeGetConnector(dl.fd, res->connectors[i]);
        if (!c)
            continue;
        char name[32];
        connector_name(c, name, sizeof name);
        if (used + strlen(name) + 20 < sizeof seen)
            used += (size_t)snprintf(seen + used, sizeof seen - used, "%s%s (%s)", used ? ", " : "",
                                     name, connection_name(c->connection));
        if (want && want[0] ? !strcmp(want, name) : c->connection == DRM_MODE_CONNECTED) {
            chosen = c;
            snprintf(dl.connector, sizeof dl.connector, "%s", name);
        } else {
            drmModeFreeConnector(c);
        }
    }
    if (!used)
        snprintf(seen, sizeof seen, "none");
    int rc = 0;
    if (!chosen && want && want[0])
        rc = hal_errf(-ENOENT, err, n, "drm card '%s': no connector '%s'; its connectors: %s, "
                      "expected drm_connector to be one of them", dl.card, want, seen);
    else if (!chosen)
        rc = hal_errf(-ENOTCONN, err, n, "drm card '%s': no connector is connected; its connectors: "
                      "%s, expected a projector plugged in and switched on", dl.card, seen);
    else if (chosen->connection != DRM_MODE_CONNECTED)
        rc = hal_errf(-ENOTCONN, err, n, "drm card '%s': connector %s is %s, expected a projector "
                      "plugged in and switched on", dl.card, dl.connector,
                      connection_name(chosen->connection));
    else if (chosen->count_modes < 1)
        rc = hal_errf(-ENODATA, err, n, "drm card '%s': connector %s offers no mode, expected a "
                      "display that reports its modes (EDID)", dl.card, dl.connector);
    if (!rc) {
        int pick = 0;
        for (int m = 0; m < chosen->count_modes; m++)
            if (chosen->modes[m].type & DRM_MODE_TYPE_PREFERRED) {
                pick = m;
                break;
            }
        dl.mode = chosen->modes[pick];
        dl.connector_id = chosen->connector_id;
        dl.crtc_id = pick_crtc(dl.fd, res, chosen);
        if (!dl.crtc_id)
            rc = hal_errf(-ENODEV, err, n, "drm card '%s': connector %s has no display controller "
                          "(crtc) free to drive it", dl.card, dl.connector);
    }
    drmModeFreeConnector(chosen);
    drmModeFreeResources(res);
    return rc;
}

/* Opens the named card, or the first that has KMS outputs. */
static int open_card(const char *card, char *err, size_t n)
{
    if (card && card[0]) {
        snprintf(dl.card, sizeof dl.card, "%s", card);
        dl.fd = open(card, O_RDWR | O_CLOEXEC | O_NONBLOCK);
        if (dl.fd < 0) {
            int e = errno;
            char cards[256];
            list_cards(cards, sizeof cards);
            return hal_errf(-e, err, n, "drm card '%s': cannot open it: %s; DRM cards here: %s, "
                            "expected drm_card to be one of them%s", card, strerror(e), cards,
                            e == EACCES ? " (and the user in the group owning it, video)" : "");
        }
        return 0;
    }
    glob_t g;
    int found = 0;
    if (glob("/dev/dri/card*", 0, NULL, &g) == 0)
        for (size_t i = 0; i < g.gl_pathc && !found; i++) {
            int fd = open(g.gl_pathv[i], O_RDWR | O_CLOEXEC | O_NONBLOCK);
            if (fd < 0)
                continue;
            drmModeRes *res = drmModeGetResources(fd);
            if (res && res->count_connectors > 0) {
                found = 1;
                dl.fd = fd;
                snprintf(dl.card, sizeof dl.card, "%s", g.gl_pathv[i]);
            } else {
                close(fd);
            }
            drmModeFreeResources(res);
        }
    globfree(&g);
    if (!found) {
        char cards[256];
        list_cards(cards, sizeof cards);
        return hal_errf(-ENOENT, err, n, "drm: no card with display outputs that phasecam can "
                        "open; DRM cards here: %s, expected drm_card naming the projector's",
                        cards);
    }
    return 0;
}

/* Buffer `which` filled with the pattern (black: all 0) through a mapping made for it. */
static int fill_buffer(int which, const struct hal_light_pattern *p, char *err, size_t n)
{
    struct drm_buf *b = &dl.buf[which];
    uint32_t w = dl.mode.hdisplay, h = dl.mode.vdisplay;
    uint64_t offset = 0;
    int rc = drmModeMapDumbBuffer(dl.fd, b->handle, &offset);
    void *map = rc ? MAP_FAILED : mmap(NULL, (size_t)b->size, PROT_READ | PROT_WRITE, MAP_SHARED,
                                       dl.fd, (off_t)offset);
    if (map == MAP_FAILED) {
        int e = rc ? -rc : errno;
        return hal_errf(-e, err, n, "drm card '%s': cannot map the %s buffer: %s", dl.card,
                        buf_what[which], strerror(e));
    }
    uint32_t lit = (uint32_t)p->rgb[0] << 16 | (uint32_t)p->rgb[1] << 8 | p->rgb[2];
    for (uint32_t j = 0; j < h; j++) {
        uint32_t *row = (uint32_t *)((unsigned char *)map + (size_t)j * b->pitch);
        for (uint32_t i = 0; i < w; i++)
            row[i] = which == BUF_LIT && hal_light_pattern_lit(p, i, j) ? lit : 0u;
    }
    munmap(map, (size_t)b->size);
    return 0;
}

/* One XRGB8888 dumb buffer of the mode's size, filled once, added as a framebuffer. */
static int make_buffer(int which, const struct hal_light_pattern *p, char *err, size_t n)
{
    struct drm_buf *b = &dl.buf[which];
    uint32_t w = dl.mode.hdisplay, h = dl.mode.vdisplay;
    int rc = drmModeCreateDumbBuffer(dl.fd, w, h, 32, 0, &b->handle, &b->pitch, &b->size);
    if (rc)
        return hal_errf(rc, err, n, "drm card '%s': cannot make the %s %ux%u buffer: %s", dl.card,
                        buf_what[which], w, h, strerror(-rc));
    if (b->pitch < 4u * w || b->size < (uint64_t)b->pitch * h) {
        return hal_errf(-EIO, err, n, "drm card '%s': the %s buffer has pitch %u and %llu bytes, "
                        "expected at least %u and %llu", dl.card, buf_what[which], b->pitch,
                        (unsigned long long)b->size, 4u * w, (unsigned long long)4u * w * h);
    }
    rc = fill_buffer(which, p, err, n);
    if (rc)
        return rc;
    if (drmModeAddFB(dl.fd, w, h, 24, 32, b->pitch, b->handle, &b->fb_id)) {
        int e = errno ? errno : EIO;
        b->fb_id = 0;
        return hal_errf(-e, err, n, "drm card '%s': cannot add the %s buffer as a framebuffer: %s",
                        dl.card, buf_what[which], strerror(e));
    }
    return 0;
}

/* ---- switching ---- */
static void on_flip(int fd, unsigned seq, unsigned sec, unsigned usec, void *data)
{
    (void)fd;
    (void)seq;
    (void)sec;
    (void)usec;
    /* an event of a flip a modeset superseded carries an older token */
    if (dl.flip_pending && (uint32_t)(uintptr_t)data == dl.flip_token) {
        dl.flip_pending = 0;
        dl.shown = dl.flip_target;
    }
}

static uint64_t now_ms(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint64_t)t.tv_sec * 1000u + (uint64_t)t.tv_nsec / 1000000u;
}

/* Waits for the pending flip's event, at most the timeout. 0, -ETIMEDOUT, or -errno. */
static int wait_flip(void)
{
    drmEventContext ev;
    memset(&ev, 0, sizeof ev);
    ev.version = 2;
    ev.page_flip_handler = on_flip;
    uint64_t end = now_ms() + dl.timeout_ms;
    while (dl.flip_pending) {
        uint64_t t = now_ms();
        if (t >= end)
            return -ETIMEDOUT;
        struct pollfd p = {dl.fd, POLLIN, 0};
        int r = poll(&p, 1, (int)(end - t));
        if (r < 0 && errno != EINTR)
            return -errno;
        if (r > 0 && (p.revents & (POLLERR | POLLHUP | POLLNVAL)))
            return -EIO;
        if (r > 0 && drmHandleEvent(dl.fd, &ev) != 0 && errno != EAGAIN)
            return errno ? -errno : -EIO;
    }
    return 0;
}

static int light_set(const struct hal_light *light, int on)
{
    (void)light;
    if (!dl.in_use)
        return -ENODEV;
    int want = on ? BUF_LIT : BUF_BLACK;
    if (dl.flip_pending && wait_flip() == -ETIMEDOUT) {
        /* the earlier flip never completed: a modeset to the wanted buffer instead */
        dl.flip_pending = 0;
        if (drmModeSetCrtc(dl.fd, dl.crtc_id, dl.buf[want].fb_id, 0, 0, &dl.connector_id, 1,
                           &dl.mode))
            return errno ? -errno : -EIO;
        dl.shown = want;
        return 0;
    }
    if (dl.shown == want)
        return 0;
    dl.flip_token++;
    dl.flip_target = want;
    if (drmModePageFlip(dl.fd, dl.crtc_id, dl.buf[want].fb_id, DRM_MODE_PAGE_FLIP_EVENT,
                        (void *)(uintptr_t)dl.flip_token))
        return errno ? -errno : -EIO;
    dl.flip_pending = 1;
    return wait_flip();
}

static int light_get(const struct hal_light *light, int *on)
{
    (void)light;
    if (!on)
        return -EINVAL;
    if (!dl.in_use)
        return -ENODEV;
    *on = dl.shown == BUF_LIT; /* what is scanned out: a flip not yet completed does not count */
    return 0;
}

static void light_close(const struct hal_light *light)
{
    (void)light;
    if (!dl.in_use)
        return;
    hal_light_unguard(black_on_signal);
    release_all();
}

/* The lit buffer filled again with the new colour while black is shown (no flip, no allocation:
 * the buffer is mapped for the fill and unmapped after). */
static int light_set_color(const struct hal_light *light, const uint8_t rgb[3])
{
    (void)light;
    if (!dl.in_use)
        return -ENODEV;
    if (!rgb || (!rgb[0] && !rgb[1] && !rgb[2]))
        return -EINVAL;
    if (dl.shown == BUF_LIT || dl.flip_pending)
        return -EBUSY;
    if (!memcmp(dl.pattern.rgb, rgb, 3))
        return 0;
    struct hal_light_pattern p = dl.pattern;
    memcpy(p.rgb, rgb, 3);
    char why[160];
    int rc = fill_buffer(BUF_LIT, &p, why, sizeof why);
    if (!rc)
        dl.pattern = p;
    return rc;
}

static const struct hal_light_api drm_light_api = {
    .set = light_set,
    .get = light_get,
    .close = light_close,
    .set_color = light_set_color,
};

const char *hal_drm_light_describe(void) { return dl.in_use ? dl.describe : ""; }

int hal_drm_light_init(struct hal_light *light, const struct hal_drm_config *cfg, char *err,
                       size_t err_len)
{
    if (!light || !cfg)
        return hal_errf(-EINVAL, err, err_len, "drm: no light or configuration given");
    if (dl.in_use)
        return hal_errf(-EBUSY, err, err_len, "drm: the display is already held in this process");
    memset(&dl, 0, sizeof dl);
    dl.fd = -1;
    dl.timeout_ms = cfg->flip_timeout_ms ? cfg->flip_timeout_ms : HAL_DRM_FLIP_TIMEOUT_MS;
    int rc = open_card(cfg->card, err, err_len);
    if (!rc)
        rc = pick_connector(cfg->connector, err, err_len);
    char msg[256];
    if (!rc && hal_light_spot_check(&cfg->pattern, dl.mode.hdisplay, dl.mode.vdisplay, msg,
                                    sizeof msg))
        rc = hal_errf(-EINVAL, err, err_len, "drm card '%s', connector %s, mode %s: %s", dl.card,
                      dl.connector, dl.mode.name, msg);
    for (int i = 0; i < BUFS && !rc; i++)
        rc = make_buffer(i, &cfg->pattern, err, err_len);
    dl.pattern = cfg->pattern;
    if (!rc && drmModeSetCrtc(dl.fd, dl.crtc_id, dl.buf[BUF_BLACK].fb_id, 0, 0, &dl.connector_id,
                              1, &dl.mode)) {
        int e = errno ? errno : EIO;
        rc = hal_errf(-e, err, err_len, "drm card '%s': cannot show on %s at %ux%u@%u "
                      "(drmModeSetCrtc): %s, expected no desktop or other program showing on this "
                      "display (phasecam must be its only user: run it from a text console or "
                      "stop the display manager)", dl.card, dl.connector, dl.mode.hdisplay,
                      dl.mode.vdisplay, dl.mode.vrefresh, strerror(e));
    }
    if (rc) {
        release_all();
        return rc;
    }
    dl.mode_set = 1;
    dl.shown = BUF_BLACK;
    if (!atexit_registered && atexit(close_at_exit) == 0)
        atexit_registered = 1;
    hal_light_guard(black_on_signal);
    dl.in_use = 1;
    snprintf(dl.name, sizeof dl.name, "drm %s", dl.connector);
    snprintf(dl.describe, sizeof dl.describe, "%s on %s at %ux%u@%u", dl.connector, dl.card,
             dl.mode.hdisplay, dl.mode.vdisplay, dl.mode.vrefresh);
    light->name = dl.name;
    light->api = &drm_light_api;
    light->data = &dl;
    return 0;
}
