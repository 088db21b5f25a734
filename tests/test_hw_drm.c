/* The projector light (hal/drm) against a DRM device faked at libdrm's API: the libdrm calls the
 * backend makes, and mmap on the fake card, are wrapped at link time (hal/hal.mk: -Wl,--wrap),
 * so the backend runs its real code against a card this file emulates (there is no /dev/dri on
 * a build machine). The card is a FIFO in a temporary folder: the backend opens and polls it
 * like a DRM node, and each page flip that completes writes one byte into it, read back as the
 * flip's event. Checked: the preferred mode set once, the two buffers' contents (colour, spot),
 * flips and their events, a flip that times out, an unplugged or missing connector, a card that
 * cannot be opened, every failing open leaving nothing held, black shown and the display
 * released on close, exit(), fatal signals, `phasecam light off`, a failing and a good run.
 * Where /dev/dri has a vkms card, one test runs the same switching against it through the real
 * libdrm (__real_*); elsewhere it is skipped, said so. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <errno.h>
#include <fcntl.h>
#include <glob.h>
#include <malloc.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include <xf86drm.h>
#include <xf86drmMode.h>
#include "board.h"
#include "commands.h"
#include "drm/drm_light.h"
#include "testutil.h"

/* ---- the fake card: two HDMI connectors, one encoder, one crtc ---- */
#define CONN_ID0 31
#define ENC_ID 41
#define CRTC_ID 51
#define MAX_BUFS 4
#define PREF_W 640
#define PREF_H 480
#define MAP_BASE (1ull << 32) /* the kernel's dumb-buffer offsets start above 4 GiB */

struct fake_buf {
    int live, fb;           /* fb: its framebuffer id, 0 if none */
    uint32_t w, h, pitch;
    uint64_t size;
    uint32_t *pixels;
};
static struct {
    int real;               /* forward everything to libdrm (vkms) */
    int fd;                 /* the fake card's fd once the backend asked about it; -1 before */
    drmModeConnection connection[2];
    int fail_resources, fail_create_at, fail_setcrtc_errno, fail_flip_errno;
    int flips_complete;     /* 0: a flip's event never comes */
    struct fake_buf buf[MAX_BUFS + 1]; /* handle = index, 1.. */
    int crtc_fb;            /* the framebuffer scanned out; 0: off */
    drmModeModeInfo crtc_mode;
    int setcrtc_calls, flip_calls, events, maps;
    int pending_fb;         /* a flip asked for; 0: none */
    void *pending_data;
    char history[160];      /* one char per change of what is shown: B black, L lit, 0 off */
    int history_pipe;       /* the same chars written here too (a forked child's); -1: none */
} fk;

static drmModeModeInfo fake_mode(uint16_t w, uint16_t h, uint32_t type)
{
    drmModeModeInfo m;
    memset(&m, 0, sizeof m);
    m.hdisplay = w;
    m.vdisplay = h;
    m.vrefresh = 60;
    m.type = type;
    snprintf(m.name, sizeof m.name, "%ux%u", w, h);
    return m;
}

static void record_shown(void)
{
    char c = '0';
    if (fk.crtc_fb) {
        c = 'B';
        for (int i = 1; i <= MAX_BUFS; i++)
            if (fk.buf[i].live && fk.buf[i].fb == fk.crtc_fb)
                for (uint32_t y = 0; y < fk.buf[i].h && c == 'B'; y++)
                    for (uint32_t x = 0; x < fk.buf[i].w; x++)
                        if (fk.buf[i].pixels[(size_t)y * fk.buf[i].pitch / 4 + x]) {
                            c = 'L';
                            break;
                        }
    }
    size_t n = strlen(fk.history);
    if (n + 1 < sizeof fk.history) {
        fk.history[n] = c;
        fk.history[n + 1] = '\0';
    }
    if (fk.history_pipe >= 0 && write(fk.history_pipe, &c, 1) != 1)
        _exit(99);
}

static void reset_fake(void)
{
    for (int i = 0; i <= MAX_BUFS; i++)
        free(fk.buf[i].pixels);
    memset(&fk, 0, sizeof fk);
    fk.fd = -1;
    fk.history_pipe = -1;
    fk.connection[0] = fk.connection[1] = DRM_MODE_CONNECTED;
    fk.fail_create_at = -1;
    fk.flips_complete = 1;
}

static ino_t card_ino; /* the FIFO standing in for the card */
static int is_card(int fd)
{
    struct stat st;
    return fd >= 0 && fstat(fd, &st) == 0 && S_ISFIFO(st.st_mode) && st.st_ino == card_ino;
}

/* Is fd the fake card (the FIFO the backend opened)? Remembers it for held(). */
static int is_fake(int fd)
{
    if (!is_card(fd))
        return 0;
    fk.fd = fd;
    return 1;
}

/* What nothing of ours should still hold after a close. */
static int held(void)
{
    int n = fk.maps;
    for (int i = 1; i <= MAX_BUFS; i++)
        n += fk.buf[i].live + (fk.buf[i].fb != 0);
    if (is_card(fk.fd))
        n++; /* the card still open */
    return n;
}

#define REAL(ret, name, params) ret __real_##name params; ret __wrap_##name params

REAL(drmModeResPtr, drmModeGetResources, (int fd))
{
    if (fk.real)
        return __real_drmModeGetResources(fd);
    if (!is_fake(fd) || fk.fail_resources) {
        errno = fk.fail_resources ? EOPNOTSUPP : ENODEV;
        return NULL;
    }
    drmModeRes *r = calloc(1, sizeof *r);
    static uint32_t conns[2] = {CONN_ID0, CONN_ID0 + 1}, crtcs[1] = {CRTC_ID}, encs[1] = {ENC_ID};
    r->count_connectors = 2;
    r->connectors = conns;
    r->count_crtcs = 1;
    r->crtcs = crtcs;
    r->count_encoders = 1;
    r->encoders = encs;
    r->max_width = r->max_height = 4096;
    return r;
}

REAL(void, drmModeFreeResources, (drmModeResPtr r))
{
    if (fk.real) {
        __real_drmModeFreeResources(r);
        return;
    }
    free(r);
}

REAL(drmModeConnectorPtr, drmModeGetConnector, (int fd, uint32_t id))
{
    if (fk.real)
        return __real_drmModeGetConnector(fd, id);
    assert_true(is_fake(fd));
    if (id != CONN_ID0 && id != CONN_ID0 + 1) {
        errno = ENOENT;
        return NULL;
    }
    drmModeConnector *c = calloc(1, sizeof *c);
    static uint32_t encs[1] = {ENC_ID};
    c->connector_id = id;
    c->connector_type = DRM_MODE_CONNECTOR_HDMIA;
    c->connector_type_id = id - CONN_ID0 + 1;
    c->connection = fk.connection[id - CONN_ID0];
    c->count_encoders = 1;
    c->encoders = encs;
    if (c->connection == DRM_MODE_CONNECTED) {
        /* the preferred mode is not the first listed */
        c->modes = calloc(2, sizeof *c->modes);
        c->modes[0] = fake_mode(800, 600, DRM_MODE_TYPE_DRIVER);
        c->modes[1] = fake_mode(PREF_W, PREF_H, DRM_MODE_TYPE_DRIVER | DRM_MODE_TYPE_PREFERRED);
        c->count_modes = 2;
    }
    return c;
}

REAL(void, drmModeFreeConnector, (drmModeConnectorPtr c))
{
    if (fk.real) {
        __real_drmModeFreeConnector(c);
        return;
    }
    if (c)
        free(c->modes);
    free(c);
}

REAL(drmModeEncoderPtr, drmModeGetEncoder, (int fd, uint32_t id))
{
    if (fk.real)
        return __real_drmModeGetEncoder(fd, id);
    assert_true(is_fake(fd));
    assert_int_equal(id, ENC_ID);
    drmModeEncoder *e = calloc(1, sizeof *e);
    e->encoder_id = id;
    e->encoder_type = DRM_MODE_ENCODER_TMDS;
    e->crtc_id = 0; /* nothing shown yet: the backend picks from possible_crtcs */
    e->possible_crtcs = 1;
    return e;
}

REAL(void, drmModeFreeEncoder, (drmModeEncoderPtr e))
{
    if (fk.real) {
        __real_drmModeFreeEncoder(e);
        return;
    }
    free(e);
}

static int creates;
REAL(int, drmModeCreateDumbBuffer, (int fd, uint32_t w, uint32_t h, uint32_t bpp, uint32_t flags,
                                    uint32_t *handle, uint32_t *pitch, uint64_t *size))
{
    if (fk.real)
        return __real_drmModeCreateDumbBuffer(fd, w, h, bpp, flags, handle, pitch, size);
    assert_true(is_fake(fd));
    assert_int_equal(bpp, 32);
    assert_int_equal(flags, 0);
    if (++creates == fk.fail_create_at)
        return -ENOMEM;
    for (uint32_t i = 1; i <= MAX_BUFS; i++)
        if (!fk.buf[i].live) {
            struct fake_buf *b = &fk.buf[i];
            b->live = 1;
            b->w = w;
            b->h = h;
            b->pitch = w * 4 + 64; /* padded rows, as real hardware has */
            b->size = (uint64_t)b->pitch * h;
            free(b->pixels);
            b->pixels = calloc(1, (size_t)b->size);
            memset(b->pixels, 0xAB, (size_t)b->size); /* not zero: the backend must fill it */
            *handle = i;
            *pitch = b->pitch;
            *size = b->size;
            return 0;
        }
    return -ENOSPC;
}

REAL(int, drmModeDestroyDumbBuffer, (int fd, uint32_t handle))
{
    if (fk.real)
        return __real_drmModeDestroyDumbBuffer(fd, handle);
    assert_true(is_fake(fd) && handle >= 1 && handle <= MAX_BUFS && fk.buf[handle].live);
    assert_int_equal(fk.buf[handle].fb, 0); /* its framebuffer removed first */
    fk.buf[handle].live = 0;
    return 0;
}

REAL(int, drmModeMapDumbBuffer, (int fd, uint32_t handle, uint64_t *offset))
{
    if (fk.real)
        return __real_drmModeMapDumbBuffer(fd, handle, offset);
    assert_true(is_fake(fd) && handle >= 1 && handle <= MAX_BUFS && fk.buf[handle].live);
    *offset = MAP_BASE + ((uint64_t)handle << 24);
    return 0;
}

REAL(void *, mmap, (void *addr, size_t len, int prot, int flags, int fd, off_t off))
{
    if (fk.real || fd < 0 || !is_fake(fd))
        return __real_mmap(addr, len, prot, flags, fd, off);
    uint64_t handle = ((uint64_t)off - MAP_BASE) >> 24;
    assert_true((uint64_t)off >= MAP_BASE && handle >= 1 && handle <= MAX_BUFS);
    assert_true(fk.buf[handle].live && len == fk.buf[handle].size);
    assert_true(flags & MAP_SHARED);
    fk.maps++;
    return fk.buf[handle].pixels;
}

REAL(int, munmap, (void *addr, size_t len))
{
    for (int i = 1; !fk.real && i <= MAX_BUFS; i++)
        if (fk.buf[i].live && addr == fk.buf[i].pixels) {
            assert_int_equal(len, fk.buf[i].size);
            fk.maps--;
            return 0;
        }
    return __real_munmap(addr, len);
}

static int next_fb = 60;
REAL(int, drmModeAddFB, (int fd, uint32_t w, uint32_t h, uint8_t depth, uint8_t bpp,
                         uint32_t pitch, uint32_t handle, uint32_t *fb))
{
    if (fk.real)
        return __real_drmModeAddFB(fd, w, h, depth, bpp, pitch, handle, fb);
    assert_true(is_fake(fd) && handle >= 1 && handle <= MAX_BUFS && fk.buf[handle].live);
    assert_true(depth == 24 && bpp == 32 && pitch == fk.buf[handle].pitch);
    assert_true(w == fk.buf[handle].w && h == fk.buf[handle].h);
    fk.buf[handle].fb = ++next_fb;
    *fb = (uint32_t)fk.buf[handle].fb;
    return 0;
}

REAL(int, drmModeRmFB, (int fd, uint32_t fb))
{
    if (fk.real)
        return __real_drmModeRmFB(fd, fb);
    assert_true(is_fake(fd));
    for (int i = 1; i <= MAX_BUFS; i++)
        if (fk.buf[i].live && fk.buf[i].fb == (int)fb) {
            fk.buf[i].fb = 0;
            if (fk.crtc_fb == (int)fb) { /* as the kernel: the crtc using it is turned off */
                fk.crtc_fb = 0;
                record_shown();
            }
            return 0;
        }
    errno = ENOENT;
    return -1;
}

REAL(int, drmModeSetCrtc, (int fd, uint32_t crtc, uint32_t fb, uint32_t x, uint32_t y,
                           uint32_t *conns, int count, drmModeModeInfoPtr mode))
{
    if (fk.real)
        return __real_drmModeSetCrtc(fd, crtc, fb, x, y, conns, count, mode);
    assert_true(is_fake(fd));
    fk.setcrtc_calls++;
    if (fk.fail_setcrtc_errno) {
        errno = fk.fail_setcrtc_errno;
        return -1;
    }
    assert_true(crtc == CRTC_ID && x == 0 && y == 0 && count == 1 && conns[0] >= CONN_ID0);
    fk.crtc_fb = (int)fb;
    fk.crtc_mode = *mode;
    fk.pending_fb = 0; /* a modeset supersedes a pending flip */
    record_shown();
    return 0;
}

REAL(int, drmModePageFlip, (int fd, uint32_t crtc, uint32_t fb, uint32_t flags, void *data))
{
    if (fk.real)
        return __real_drmModePageFlip(fd, crtc, fb, flags, data);
    assert_true(is_fake(fd) && crtc == CRTC_ID);
    assert_true(flags & DRM_MODE_PAGE_FLIP_EVENT);
    fk.flip_calls++;
    if (fk.fail_flip_errno || fk.pending_fb || !fk.crtc_fb) {
        errno = fk.fail_flip_errno ? fk.fail_flip_errno : fk.pending_fb ? EBUSY : EINVAL;
        return -1;
    }
    fk.pending_fb = (int)fb;
    fk.pending_data = data;
    if (fk.flips_complete) {
        char one = 'e';
        assert_int_equal(write(fd, &one, 1), 1);
    }
    return 0;
}

REAL(int, drmHandleEvent, (int fd, drmEventContextPtr ev))
{
    if (fk.real)
        return __real_drmHandleEvent(fd, ev);
    assert_true(is_fake(fd));
    char one;
    if (read(fd, &one, 1) != 1)
        return -1;
    fk.events++;
    if (fk.pending_fb) {
        fk.crtc_fb = fk.pending_fb;
        fk.pending_fb = 0;
        record_shown();
        ev->page_flip_handler(fd, (unsigned)fk.events, 0, 0, fk.pending_data);
    }
    return 0;
}

/* ---- helpers ---- */
static char dir[64], card[128];

static void make_card(void)
{
    snprintf(card, sizeof card, "%s/card0", dir);
    unlink(card);
    assert_int_equal(mkfifo(card, 0600), 0);
    struct stat st;
    assert_int_equal(stat(card, &st), 0);
    card_ino = st.st_ino;
}

static struct hal_drm_config config(const char *connector)
{
    struct hal_drm_config c;
    memset(&c, 0, sizeof c);
    c.card = card;
    c.connector = connector;
    hal_light_pattern_default(&c.pattern);
    return c;
}

static int shown_buffer(void)
{
    for (int i = 1; i <= MAX_BUFS; i++)
        if (fk.buf[i].live && fk.crtc_fb && fk.buf[i].fb == fk.crtc_fb)
            return i;
    return 0;
}

static uint32_t pixel(int handle, uint32_t x, uint32_t y)
{
    return fk.buf[handle].pixels[(size_t)y * fk.buf[handle].pitch / 4 + x];
}

static void test_open_sets_the_preferred_mode_once(void **state)
{
    (void)state;
    reset_fake();
    make_card();
    struct hal_light light = {0};
    struct hal_drm_config c = config("HDMI-A-2");
    char err[512];
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), 0);
    assert_string_equal(light.name, "drm HDMI-A-2");
    char want[256];
    snprintf(want, sizeof want, "HDMI-A-2 on %s at 640x480@60", card);
    assert_string_equal(hal_drm_light_describe(), want);
    assert_int_equal(fk.setcrtc_calls, 1);
    assert_int_equal(fk.crtc_mode.hdisplay, PREF_W); /* the preferred, listed second */
    assert_int_equal(fk.crtc_mode.vdisplay, PREF_H);
    assert_int_equal(fk.maps, 0);                    /* filled, then unmapped */
    assert_string_equal(fk.history, "B");            /* black shown at open */
    int on = -1;
    assert_int_equal(hal_light_get(&light, &on), 0);
    assert_int_equal(on, 0);
    /* 50 switches: one flip and one event each, no modeset, no allocation */
    struct mallinfo2 before = mallinfo2();
    for (int i = 0; i < 50; i++) {
        assert_int_equal(hal_light_set(&light, 1), 0);
        assert_int_equal(hal_light_get(&light, &on), 0);
        assert_int_equal(on, 1);
        assert_int_equal(hal_light_set(&light, 0), 0);
        assert_int_equal(hal_light_get(&light, &on), 0);
        assert_int_equal(on, 0);
    }
    struct mallinfo2 after = mallinfo2();
    assert_int_equal(after.uordblks, before.uordblks);
    assert_int_equal(fk.flip_calls, 100);
    assert_int_equal(fk.events, 100);
    assert_int_equal(fk.setcrtc_calls, 1);
    /* switching to the state shown is no flip */
    assert_int_equal(hal_light_set(&light, 0), 0);
    assert_int_equal(fk.flip_calls, 100);
    /* a second instance is refused and leaves the first alone */
    struct hal_light other = {0};
    assert_int_equal(hal_drm_light_init(&other, &c, err, sizeof err), -EBUSY);
    assert_string_equal(err, "drm: the display is already held in this process");
    assert_int_equal(hal_light_set(&light, 1), 0);
    hal_light_close(&light); /* lit: black shown, then released */
    assert_int_equal(strlen(fk.history), 104);
    assert_string_equal(fk.history + 101, "LB0");
    assert_int_equal(held(), 0);
    assert_int_equal(hal_light_set(&light, 1), -ENODEV);
    hal_light_close(&light); /* twice is harmless */
}

/* The buffers' contents: every pixel of the lit one the colour, the black one zero; a spot is
 * a disc of the colour on black, its area pi R^2 (the lattice count of a disc of radius 40
 * differs from it by well under 1 %: tolerance 1 %). */
static void test_colour_and_spot(void **state)
{
    (void)state;
    struct {
        const char *color, *spot;
        uint32_t rgb;
    } cases[] = {{"white", NULL, 0xFFFFFF}, {"red", NULL, 0xFF0000}, {"green", NULL, 0x00FF00},
                 {"blue", NULL, 0x0000FF}, {"#ff8001", NULL, 0xFF8001},
                 {"#00FF00", "320,240,40", 0x00FF00}, {"white", "40,40,40", 0xFFFFFF}};
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        reset_fake();
        make_card();
        struct hal_light light = {0};
        struct hal_drm_config c = config(NULL);
        char err[512];
        assert_int_equal(hal_light_color_parse(cases[k].color, &c.pattern, err, sizeof err), 0);
        if (cases[k].spot)
            assert_int_equal(hal_light_spot_parse(cases[k].spot, &c.pattern, err, sizeof err), 0);
        assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), 0);
        assert_string_equal(light.name, "drm HDMI-A-1"); /* the first connected */
        int black = shown_buffer();
        assert_true(black > 0);
        assert_int_equal(hal_light_set(&light, 1), 0);
        int lit = shown_buffer();
        assert_true(lit > 0 && lit != black);
        size_t lit_px = 0, other = 0;
        for (uint32_t y = 0; y < PREF_H; y++)
            for (uint32_t x = 0; x < PREF_W; x++) {
                assert_int_equal(pixel(black, x, y), 0);
                uint32_t v = pixel(lit, x, y);
                if (v == cases[k].rgb)
                    lit_px++;
                else if (v != 0)
                    other++;
            }
        assert_int_equal(other, 0);
        if (!cases[k].spot) {
            assert_int_equal(lit_px, (size_t)PREF_W * PREF_H);
        } else {
            double area = M_PI * 40.0 * 40.0;
            if (fabs((double)lit_px - area) > 0.01 * area)
                fail_msg("spot %s: %zu px lit, expected pi R^2 = %.1f", cases[k].spot, lit_px, area);
            uint32_t x = c.pattern.x_px, y = c.pattern.y_px;
            assert_int_equal(pixel(lit, x, y), cases[k].rgb);
            assert_int_equal(pixel(lit, x + 39, y), cases[k].rgb);
            assert_int_equal(pixel(lit, x + 40, y), 0);
            assert_int_equal(pixel(lit, x, y + 40), 0);
            assert_int_equal(pixel(lit, x, y - 39), cases[k].rgb);
        }
        hal_light_close(&light);
        assert_int_equal(held(), 0);
    }
}

/* hal_light_set_color (serve's light_color register): the lit buffer filled again with the new
 * colour, the spot kept, while black is shown; no flip, no modeset, no allocation, the mapping
 * undone; refused while lit (-EBUSY), for black (-EINVAL) and once closed (-ENODEV). */
static void test_set_color(void **state)
{
    (void)state;
    reset_fake();
    make_card();
    struct hal_light light = {0};
    struct hal_drm_config c = config(NULL);
    char err[512];
    assert_int_equal(hal_light_spot_parse("320,240,40", &c.pattern, err, sizeof err), 0);
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), 0);
    int black = shown_buffer();
    assert_int_equal(hal_light_set(&light, 1), 0);
    int lit = shown_buffer();
    assert_int_equal(pixel(lit, 320, 240), 0xFFFFFF);
    const uint8_t red[3] = {0xFF, 0, 0}, teal[3] = {0x00, 0x80, 0x80};
    assert_int_equal(hal_light_set_color(&light, red), -EBUSY); /* lit: refused, unchanged */
    assert_int_equal(pixel(lit, 320, 240), 0xFFFFFF);
    assert_int_equal(hal_light_set(&light, 0), 0);
    int flips = fk.flip_calls, setcrtc = fk.setcrtc_calls;
    struct mallinfo2 before = mallinfo2();
    assert_int_equal(hal_light_set_color(&light, teal), 0);
    struct mallinfo2 after = mallinfo2();
    assert_int_equal(after.uordblks, before.uordblks);
    assert_int_equal(fk.flip_calls, flips);
    assert_int_equal(fk.setcrtc_calls, setcrtc);
    assert_int_equal(fk.maps, 0);
    assert_int_equal(shown_buffer(), black);
    size_t lit_px = 0, other = 0;
    for (uint32_t y = 0; y < PREF_H; y++)
        for (uint32_t x = 0; x < PREF_W; x++) {
            assert_int_equal(pixel(black, x, y), 0);
            uint32_t v = pixel(lit, x, y);
            lit_px += v == 0x008080;
            other += v != 0x008080 && v != 0;
        }
    assert_int_equal(other, 0);
    double area = M_PI * 40.0 * 40.0; /* the spot kept (tolerance as test_colour_and_spot) */
    if (fabs((double)lit_px - area) > 0.01 * area)
        fail_msg("%zu px teal, expected the spot's pi R^2 = %.1f", lit_px, area);
    assert_int_equal(pixel(lit, 360, 240), 0);
    /* the next on shows it */
    assert_int_equal(hal_light_set(&light, 1), 0);
    assert_int_equal(shown_buffer(), lit);
    assert_int_equal(hal_light_set(&light, 0), 0);
    assert_int_equal(hal_light_set_color(&light, (const uint8_t[3]){0, 0, 0}), -EINVAL);
    assert_int_equal(pixel(lit, 320, 240), 0x008080);
    hal_light_close(&light);
    assert_int_equal(held(), 0);
    assert_int_equal(hal_light_set_color(&light, red), -ENODEV);
}

/* Every way open can fail: the message, nothing held, and the next open works. */
static void test_every_failing_open_releases(void **state)
{
    (void)state;
    char err[512], want[512];
    struct hal_light light = {0};

    /* a named connector unplugged; none connected; one that does not exist */
    reset_fake();
    make_card();
    fk.connection[0] = DRM_MODE_DISCONNECTED;
    struct hal_drm_config c = config("HDMI-A-1");
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), -ENOTCONN);
    snprintf(want, sizeof want, "drm card '%s': connector HDMI-A-1 is disconnected, expected a "
             "projector plugged in and switched on", card);
    assert_string_equal(err, want);
    assert_int_equal(held(), 0);
    assert_null(light.api);
    c = config(NULL); /* the first connected is HDMI-A-2 */
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), 0);
    assert_string_equal(light.name, "drm HDMI-A-2");
    hal_light_close(&light);

    reset_fake();
    make_card();
    fk.connection[0] = DRM_MODE_DISCONNECTED;
    fk.connection[1] = DRM_MODE_UNKNOWNCONNECTION;
    light.api = NULL;
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), -ENOTCONN);
    snprintf(want, sizeof want, "drm card '%s': no connector is connected; its connectors: "
             "HDMI-A-1 (disconnected), HDMI-A-2 (unknown), expected a projector plugged in and "
             "switched on", card);
    assert_string_equal(err, want);
    assert_int_equal(held(), 0);

    reset_fake();
    make_card();
    c = config("DP-1");
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), -ENOENT);
    snprintf(want, sizeof want, "drm card '%s': no connector 'DP-1'; its connectors: HDMI-A-1 "
             "(connected), HDMI-A-2 (connected), expected drm_connector to be one of them", card);
    assert_string_equal(err, want);
    assert_int_equal(held(), 0);

    /* a render-only card */
    reset_fake();
    make_card();
    fk.fail_resources = 1;
    c = config(NULL);
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), -ENODEV);
    snprintf(want, sizeof want, "drm card '%s' has no display outputs (drmModeGetResources: "
             "Operation not supported), expected drm_card to be a display controller's card, not a "
             "render-only GPU's; DRM cards here: ", card);
    assert_int_equal(strncmp(err, want, strlen(want)), 0);
    assert_int_equal(held(), 0);

    /* the second buffer cannot be made: the first is freed */
    reset_fake();
    make_card();
    creates = 0;
    fk.fail_create_at = 2;
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), -ENOMEM);
    snprintf(want, sizeof want, "drm card '%s': cannot make the lit 640x480 buffer: Cannot "
             "allocate memory", card);
    assert_string_equal(err, want);
    assert_int_equal(held(), 0);

    /* another program is the display's master */
    reset_fake();
    make_card();
    fk.fail_setcrtc_errno = EACCES;
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), -EACCES);
    snprintf(want, sizeof want, "drm card '%s': cannot show on HDMI-A-1 at 640x480@60 "
             "(drmModeSetCrtc): Permission denied, expected no desktop or other program showing "
             "on this display (phasecam must be its only user: run it from a text console or "
             "stop the display manager)", card);
    assert_string_equal(err, want);
    assert_int_equal(held(), 0);
    assert_string_equal(fk.history, ""); /* nothing was ever shown */

    /* a spot past the mode */
    reset_fake();
    make_card();
    c = config(NULL);
    assert_int_equal(hal_light_spot_parse("620,240,30", &c.pattern, err, sizeof err), 0);
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), -EINVAL);
    snprintf(want, sizeof want, "drm card '%s', connector HDMI-A-1, mode 640x480: light_spot_px = "
             "620,240,30 reaches past the 640x480 frame, expected the disc inside it (R <= X <= "
             "640 - R, R <= Y <= 480 - R)", card);
    assert_string_equal(err, want);
    assert_int_equal(held(), 0);

    /* after all that, a good open */
    reset_fake();
    make_card();
    c = config(NULL);
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), 0);
    hal_light_close(&light);
    assert_int_equal(held(), 0);
}

/* The card itself: not there, or (no card named) none in /dev/dri. The real open(2). */
static void test_missing_card(void **state)
{
    (void)state;
    reset_fake();
    glob_t g;
    int cards_here = glob("/dev/dri/card*", 0, NULL, &g) == 0 && g.gl_pathc > 0;
    globfree(&g);
    char err[512], want[512], path[128];
    struct hal_light light = {0};
    snprintf(path, sizeof path, "%s/card9", dir);
    struct hal_drm_config c = config(NULL);
    c.card = path;
    for (int again = 0; again < 2; again++) {
        assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), -ENOENT);
        snprintf(want, sizeof want, "drm card '%s': cannot open it: No such file or directory; "
                 "DRM cards here: %s", path, cards_here ? "" : "none, expected drm_card to be one "
                 "of them");
        assert_int_equal(strncmp(err, want, strlen(want)), 0);
        assert_null(light.api);
    }
    c.card = NULL;
    int rc = hal_drm_light_init(&light, &c, err, sizeof err);
    if (!cards_here) {
        assert_int_equal(rc, -ENOENT);
        assert_string_equal(err, "drm: no card with display outputs that phasecam can open; DRM "
                                 "cards here: none, expected drm_card naming the projector's");
    } else if (rc == 0) {
        hal_light_close(&light); /* a machine with a real display found one */
    } else {
        assert_int_equal(strncmp(err, "drm: no card with display outputs", 33), 0);
    }
}

/* A flip whose event never comes: "on" fails with -ETIMEDOUT after the bounded wait and reads
 * back off; "off" then waits once more and shows black by a modeset. A flip the kernel refuses
 * is its errno. */
static void test_flip_that_times_out(void **state)
{
    (void)state;
    reset_fake();
    make_card();
    struct hal_light light = {0};
    struct hal_drm_config c = config(NULL);
    c.flip_timeout_ms = 30;
    char err[512];
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), 0);
    fk.flips_complete = 0;
    assert_int_equal(hal_light_set(&light, 1), -ETIMEDOUT);
    int on = -1;
    assert_int_equal(hal_light_get(&light, &on), 0);
    assert_int_equal(on, 0);
    assert_int_equal(hal_light_set(&light, 0), 0);
    assert_int_equal(fk.setcrtc_calls, 2);
    assert_string_equal(fk.history, "BB");
    /* flips work again afterwards */
    fk.flips_complete = 1;
    assert_int_equal(hal_light_set(&light, 1), 0);
    assert_int_equal(hal_light_get(&light, &on), 0);
    assert_int_equal(on, 1);
    assert_string_equal(fk.history, "BBL");
    fk.fail_flip_errno = EINVAL;
    assert_int_equal(hal_light_set(&light, 0), -EINVAL);
    fk.fail_flip_errno = 0;
    hal_light_close(&light);
    assert_string_equal(fk.history, "BBLB0");
    assert_int_equal(held(), 0);
}

/* A process that exits, or dies of a signal (a fault too), with the light on leaves the
 * projector black. */
static void test_exit_and_signal_show_black(void **state)
{
    (void)state;
    const int sigs[] = {0 /* exit() */, SIGTERM, SIGINT, SIGHUP, SIGQUIT, SIGABRT,
                        SIGSEGV,        SIGBUS,  SIGFPE, SIGILL};
    for (size_t i = 0; i < sizeof sigs / sizeof sigs[0]; i++) {
        reset_fake();
        make_card();
        int fds[2];
        assert_int_equal(pipe(fds), 0);
        fflush(NULL);
        pid_t pid = fork();
        assert_true(pid >= 0);
        if (pid == 0) {
            close(fds[0]);
            fk.history_pipe = fds[1];
            struct rlimit no_core = {0, 0}; /* the faults leave no core file */
            setrlimit(RLIMIT_CORE, &no_core);
            struct hal_light light = {0};
            struct hal_drm_config c = config(NULL);
            char err[512];
            for (size_t s = 1; s < sizeof sigs / sizeof sigs[0]; s++)
                signal(sigs[s], SIG_DFL);
            if (hal_drm_light_init(&light, &c, err, sizeof err) || hal_light_set(&light, 1))
                _exit(98);
            if (sigs[i])
                raise(sigs[i]);
            exit(0);
        }
        close(fds[1]);
        char shown[16] = "";
        ssize_t got = 0, r;
        while ((r = read(fds[0], shown + got, sizeof shown - 1 - (size_t)got)) > 0)
            got += r;
        close(fds[0]);
        shown[got > 0 ? got : 0] = '\0';
        int status = 0;
        assert_int_equal(waitpid(pid, &status, 0), pid);
        if (sigs[i]) {
            assert_true(WIFSIGNALED(status));
            assert_int_equal(WTERMSIG(status), sigs[i]);
            assert_string_equal(shown, "BLB"); /* black, lit, black from the handler */
        } else {
            assert_true(WIFEXITED(status));
            assert_int_equal(WEXITSTATUS(status), 0);
            assert_string_equal(shown, "BLB0"); /* and released by atexit */
        }
    }
    /* a handler the program has is left alone, ours given back at close */
    reset_fake();
    make_card();
    struct sigaction mine = {0}, now;
    mine.sa_handler = SIG_IGN;
    sigaction(SIGHUP, &mine, NULL);
    struct hal_light light = {0};
    struct hal_drm_config c = config(NULL);
    char err[512];
    assert_int_equal(hal_drm_light_init(&light, &c, err, sizeof err), 0);
    sigaction(SIGHUP, NULL, &now);
    assert_true(now.sa_handler == SIG_IGN);
    sigaction(SIGTERM, NULL, &now);
    assert_true(now.sa_handler != SIG_DFL);
    hal_light_close(&light);
    sigaction(SIGTERM, NULL, &now);
    assert_true(now.sa_handler == SIG_DFL);
    signal(SIGHUP, SIG_DFL);
}

static const char *write_board(const char *name, const char *extra)
{
    char text[1024];
    snprintf(text, sizeof text, "name = t\ncamera = replay\ncamera_id = %s\nlight = drm\n"
             "clock = system\nsensor_width_px = 4\nsensor_height_px = 4\nbit_depth = 8\n"
             "depth_mm = 50\npixel_mm = 0.05\nexposure_us = 1000\ndrm_card = %s\n%s", dir, card,
             extra);
    return tu_write_file(dir, name, text, strlen(text));
}

/* The ExecStopPost of board/phasecam.service, for a projector. */
static void test_light_off_command(void **state)
{
    (void)state;
    reset_fake();
    make_card();
    char board[256], outs[1024], errs[1024], want[512];
    snprintf(board, sizeof board, "%s", write_board("b.conf", "drm_connector = HDMI-A-2\n"));
    char *const argv[] = {"phasecam", "light", "off", "--board", board, NULL};
    assert_int_equal(tu_fw_main_out(argv, outs, errs, sizeof outs), 0);
    snprintf(want, sizeof want, "light off: the projector on %s HDMI-A-2 showed black and was "
             "released\n", card);
    assert_string_equal(outs, want);
    assert_string_equal(errs, "");
    assert_string_equal(fk.history, "B0");
    assert_int_equal(held(), 0);
    /* unplugged: said so, exit 1 (a device that fails) */
    reset_fake();
    make_card();
    fk.connection[1] = DRM_MODE_DISCONNECTED;
    assert_int_equal(tu_fw_main_out(argv, outs, errs, sizeof outs), 1);
    snprintf(want, sizeof want, "phasecam: drm card '%s': connector HDMI-A-2 is disconnected, "
             "expected a projector plugged in and switched on\n", card);
    assert_string_equal(errs, want);
    assert_int_equal(held(), 0);
}

/* Through the whole firmware: a run whose recording disagrees with the light fails and leaves
 * the projector black and released; one that agrees measures with the light lit for the frame. */
static void test_runs_leave_the_projector_black(void **state)
{
    (void)state;
    reset_fake();
    make_card();
    unsigned char pgm[16 + 11];
    memcpy(pgm, "P5 4 4 255\n", 11);
    for (int i = 0; i < 16; i++)
        pgm[11 + i] = (unsigned char)i;
    assert_non_null(tu_write_file(dir, "f.pgm", pgm, sizeof pgm));
    const char *idx = "f.pgm off 1000\nf.pgm off 1000\n";
    assert_non_null(tu_write_file(dir, "index.txt", idx, strlen(idx)));
    char board[256], outs[2048], errs[2048];
    snprintf(board, sizeof board, "%s", write_board("r.conf", "light_color = #FF0000\n"));
    char out_dir[128];
    snprintf(out_dir, sizeof out_dir, "%s/out", dir);
    char *const argv[] = {"phasecam", "run", "--board", board, "--out", out_dir, NULL};
    assert_int_equal(tu_fw_main_out(argv, outs, errs, sizeof outs), 1);
    assert_non_null(strstr(errs, "camera 'replay': capture of the frame (light on) failed"));
    assert_string_equal(fk.history, "BLB0");
    assert_int_equal(held(), 0);
    reset_fake();
    make_card();
    idx = "f.pgm off 1000\nf.pgm on 1000\n";
    assert_non_null(tu_write_file(dir, "index.txt", idx, strlen(idx)));
    tu_fw_main_out(argv, outs, errs, sizeof outs); /* 4x4: no beam found, but the devices did their part */
    assert_null(strstr(errs, "capture"));
    assert_string_equal(fk.history, "BLB0");
    assert_int_equal(held(), 0);
}

/* serve with the projector: black while serving, released when SIGTERM stops it; a SIGHUP
 * (which serve leaves at its default) shows black before the process dies of it. */
static void test_serve_leaves_the_projector_black(void **state)
{
    (void)state;
    unsigned char pgm[16 + 11];
    memcpy(pgm, "P5 4 4 255\n", 11);
    for (int i = 0; i < 16; i++)
        pgm[11 + i] = (unsigned char)i;
    assert_non_null(tu_write_file(dir, "f.pgm", pgm, sizeof pgm));
    const char *idx = "f.pgm off 1000\nf.pgm on 1000\n";
    assert_non_null(tu_write_file(dir, "index.txt", idx, strlen(idx)));
    const int sigs[] = {SIGTERM, SIGHUP};
    for (size_t i = 0; i < 2; i++) {
        reset_fake();
        make_card();
        char board[256];
        snprintf(board, sizeof board, "%s", write_board("s.conf", ""));
        int shown[2], outp[2];
        assert_int_equal(pipe(shown), 0);
        assert_int_equal(pipe(outp), 0);
        fflush(NULL);
        pid_t pid = fork();
        assert_true(pid >= 0);
        if (pid == 0) {
            close(shown[0]);
            close(outp[0]);
            fk.history_pipe = shown[1];
            signal(SIGHUP, SIG_DFL);
            FILE *out = fdopen(outp[1], "w"), *errs = fopen("/dev/null", "w");
            if (!out || !errs)
                _exit(97);
            setvbuf(out, NULL, _IONBF, 0);
            char *const argv[] = {"phasecam", "serve", "--board", board, "--listen",
                                  "127.0.0.1:0", NULL};
            _exit(fw_main(6, argv, out, errs));
        }
        close(shown[1]);
        close(outp[1]);
        char out[512] = "";
        size_t got = 0;
        ssize_t r;
        while (!strstr(out, "modbus tcp on") &&
               (r = read(outp[0], out + got, sizeof out - 1 - got)) > 0) {
            got += (size_t)r;
            out[got] = '\0';
        }
        if (!strstr(out, "modbus tcp on")) {
            kill(pid, SIGKILL);
            waitpid(pid, NULL, 0);
            fail_msg("serve did not start: '%s'", out);
        }
        assert_int_equal(kill(pid, sigs[i]), 0);
        char seen[16] = "";
        got = 0;
        while ((r = read(shown[0], seen + got, sizeof seen - 1 - got)) > 0)
            got += (size_t)r;
        seen[got] = '\0';
        int status = 0;
        assert_int_equal(waitpid(pid, &status, 0), pid);
        close(shown[0]);
        close(outp[0]);
        if (sigs[i] == SIGTERM) {
            assert_true(WIFEXITED(status) && WEXITSTATUS(status) == 0);
            assert_string_equal(seen, "B0"); /* black from the start, released at the stop */
        } else {
            assert_true(WIFSIGNALED(status) && WTERMSIG(status) == SIGHUP);
            assert_string_equal(seen, "BB"); /* and black once more from the handler */
        }
    }
}

/* The board keys: messages for bad colours and spots, and light = drm accepted. */
static void test_board_keys(void **state)
{
    (void)state;
    struct {
        const char *line, *msg;
    } cases[] = {
        {"light_color = purple",
         "t.conf:2: light_color: 'purple' is not a colour name or #RRGGBB, expected white, red, "
         "green, blue or #RRGGBB (not #000000)"},
        {"light_color = #12345G",
         "t.conf:2: light_color: '#12345G' has a character that is not a hex digit, expected "
         "white, red, green, blue or #RRGGBB (not #000000)"},
        {"light_color = #000000",
         "t.conf:2: light_color: '#000000' is black: the light would never be on, expected white, "
         "red, green, blue or #RRGGBB (not #000000)"},
        {"light_spot_px = 10,20",
         "t.conf:2: light_spot_px: '10,20' is not three whole numbers 0 to 65535 separated by "
         "commas, expected X,Y,R in projector pixels (whole numbers, R at least 1)"},
        {"light_spot_px = 10,20,0",
         "t.conf:2: light_spot_px: '10,20,0' has radius 0, expected X,Y,R in projector pixels "
         "(whole numbers, R at least 1)"},
        {"light_spot_px = 10,-2,5",
         "t.conf:2: light_spot_px: '10,-2,5' is not three whole numbers 0 to 65535 separated by "
         "commas, expected X,Y,R in projector pixels (whole numbers, R at least 1)"},
    };
    char text[512], err[512];
    struct fw_board b;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        snprintf(text, sizeof text, "name = t\n%s\ncamera = sim\nlight = drm\nclock = system\n"
                 "sensor_width_px = 400\nsensor_height_px = 300\nbit_depth = 12\ndepth_mm = 50\n"
                 "pixel_mm = 0.05\n", cases[i].line);
        assert_int_equal(fw_board_parse(text, strlen(text), "t.conf", &b, err, sizeof err),
                         -EINVAL);
        if (strcmp(err, cases[i].msg))
            fail_msg("case %zu: '%s'", i, err);
    }
    snprintf(text, sizeof text, "name = t\ncamera = libcamera\nlight = drm\nclock = system\n"
             "sensor_width_px = 400\nsensor_height_px = 300\nbit_depth = 12\ndepth_mm = 50\n"
             "pixel_mm = 0.05\ndrm_card = /dev/dri/card1\ndrm_connector = HDMI-A-1\nlight_color = #20a0FF\n"
             "light_spot_px = 960, 540, 12\n");
    assert_int_equal(fw_board_parse(text, strlen(text), "t.conf", &b, err, sizeof err), 0);
    assert_int_equal(b.light, FW_LIGHT_DRM);
    struct hal_light_pattern p;
    assert_int_equal(fw_board_light_pattern(&b, &p, err, sizeof err), 0);
    assert_true(p.rgb[0] == 0x20 && p.rgb[1] == 0xA0 && p.rgb[2] == 0xFF);
    assert_true(p.spot && p.x_px == 960 && p.y_px == 540 && p.r_px == 12);
    assert_string_equal(b.drm_card, "/dev/dri/card1");
    assert_string_equal(b.drm_connector, "HDMI-A-1");
    /* '#' as a value's first character is the value; '# ' after it a comment; '# red' alone
     * is no value */
    snprintf(text, sizeof text, "name = t\ncamera = libcamera\nlight = drm\nclock = system\n"
             "sensor_width_px = 400\nsensor_height_px = 300\nbit_depth = 12\ndepth_mm = 50\n"
             "pixel_mm = 0.05\nlight_color = #FF8000   # orange\n");
    assert_int_equal(fw_board_parse(text, strlen(text), "t.conf", &b, err, sizeof err), 0);
    assert_string_equal(b.light_color, "#FF8000");
    assert_string_equal(b.light_spot_px, "");
    snprintf(text, sizeof text, "name = t\nlight_color = # red\n");
    assert_int_equal(fw_board_parse(text, strlen(text), "t.conf", &b, err, sizeof err), -EINVAL);
    assert_string_equal(err, "t.conf:2: light_color has no value, expected white, red, green, "
                             "blue or #RRGGBB (not #000000)");
}

/* ---- vkms: the real kernel driver, through the real libdrm ---- */
static int vkms_card(char *path, size_t n)
{
    glob_t g;
    int found = 0;
    if (glob("/sys/class/drm/card[0-9]*", 0, NULL, &g) == 0)
        for (size_t i = 0; i < g.gl_pathc && !found; i++) {
            char link[512], target[512];
            snprintf(link, sizeof link, "%s/device/driver", g.gl_pathv[i]);
            ssize_t len = readlink(link, target, sizeof target - 1);
            if (len <= 0)
                continue;
            target[len] = '\0';
            const char *base = strrchr(target, '/');
            if (!strcmp(base ? base + 1 : target, "vkms") && strchr(g.gl_pathv[i], '-') == NULL) {
                snprintf(path, n, "/dev/dri/%s", strrchr(g.gl_pathv[i], '/') + 1);
                found = 1;
            }
        }
    globfree(&g);
    return found;
}

static void test_vkms(void **state)
{
    (void)state;
    reset_fake();
    char path[128];
    if (!vkms_card(path, sizeof path)) {
        fprintf(stderr, "test_hw_drm: no vkms card in /dev/dri (modprobe vkms): test_vkms skipped; "
                        "the fake card's tests ran\n");
        skip();
    }
    fk.real = 1;
    struct hal_light light = {0};
    struct hal_drm_config c = config(NULL);
    c.card = path;
    char err[512];
    int rc = hal_drm_light_init(&light, &c, err, sizeof err);
    if (rc)
        fail_msg("vkms %s: %s", path, err);
    for (int i = 0; i < 10; i++) {
        int on = -1;
        assert_int_equal(hal_light_set(&light, i & 1), 0);
        assert_int_equal(hal_light_get(&light, &on), 0);
        assert_int_equal(on, i & 1);
    }
    hal_light_close(&light);
    fk.real = 0;
}

static int setup(void **state)
{
    (void)state;
    return tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-drm-XXXXXX");
}

static int teardown(void **state)
{
    (void)state;
    reset_fake();
    return tu_rm_rf(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_open_sets_the_preferred_mode_once),
        cmocka_unit_test(test_colour_and_spot),
        cmocka_unit_test(test_set_color),
        cmocka_unit_test(test_every_failing_open_releases),
        cmocka_unit_test(test_missing_card),
        cmocka_unit_test(test_flip_that_times_out),
        cmocka_unit_test(test_exit_and_signal_show_black),
        cmocka_unit_test(test_light_off_command),
        cmocka_unit_test(test_runs_leave_the_projector_black),
        cmocka_unit_test(test_serve_leaves_the_projector_black),
        cmocka_unit_test(test_board_keys),
        cmocka_unit_test(test_vkms),
    };
    /* qemu-user 7.2 aborts a forked child that starts a thread, and serve starts its worker
     * (tests/cross_test.sh sets PHASECAM_EMULATION); natively it always runs */
    if (getenv("PHASECAM_EMULATION")) {
        fprintf(stderr, "test_hw_drm: under %s, test_serve_leaves_the_projector_black is not run "
                        "(a forked child that starts a thread aborts in qemu-user)\n",
                getenv("PHASECAM_EMULATION"));
        cmocka_set_skip_filter("test_serve_leaves_the_projector_black");
    }
        return cmocka_run_group_tests_name("hw_drm", tests, setup, teardown);
}
