/* Hardware abstraction: one const ops struct per device kind, a real backend and a simulated
 * one behind each. Every call returns 0 or a negative errno; a NULL slot answers -ENOSYS. */
#ifndef HAL_H
#define HAL_H

#include <errno.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef enum {
    HAL_PIXFMT_MONO16 = 1, /* uint16 per pixel, the sensor's bit depth in the low bits */
    HAL_PIXFMT_F32 = 2,    /* float DN per pixel; the simulator only (no quantisation) */
    HAL_PIXFMT_RGB16_PLANAR = 3 /* three uint16 planes R, G, B of width x height each (stride
                                 * per plane); hal_pixfmt_bytes counts all three */
} hal_pixfmt;

size_t hal_pixfmt_bytes(hal_pixfmt f);

struct hal_camera_info {
    char name[64];
    uint32_t max_width, max_height;
    uint32_t bit_depth;
    double black_level_dn;
};

/* A raw frame's colour filter array, the 2x2 cell's colours row by row from pixel (0, 0):
 * numbered as the pipeline's pc_cfa (firmware/measurement.c checks). NONE: mono or not known. */
enum hal_cfa { HAL_CFA_NONE = 0, HAL_CFA_RGGB, HAL_CFA_BGGR, HAL_CFA_GRBG, HAL_CFA_GBRG };
/* "RGGB", "BGGR", "GRBG" or "GBRG" (a Bayer order's letters) to its HAL_CFA_*; NONE otherwise. */
static inline uint32_t hal_cfa_from_order(const char *o)
{
    static const char *const names[4] = {"RGGB", "BGGR", "GRBG", "GBRG"};
    for (uint32_t i = 0; o && i < 4; i++) {
        const char *a = names[i], *b = o;
        while (*a && *a == *b) a++, b++;
        if (!*a && !*b) return i + 1;
    }
    return HAL_CFA_NONE;
}

struct hal_frame_info {
    uint64_t timestamp_ns;
    uint32_t sequence;
    uint32_t width, height, stride; /* stride in samples */
    hal_pixfmt format;
    uint32_t exposure_us;
    double analogue_gain;
    double saturation_dn;           /* a sample at or above this is clipped */
    double black_level_dn;
    uint32_t cfa;                   /* enum hal_cfa: a MONO16 frame that holds a Bayer mosaic */
};

struct hal_camera;
struct hal_camera_api {
    int (*get_info)(const struct hal_camera *cam, struct hal_camera_info *info);
    int (*configure)(const struct hal_camera *cam, uint32_t width, uint32_t height, hal_pixfmt fmt);
    int (*set_exposure_us)(const struct hal_camera *cam, uint32_t exposure_us);
    int (*set_gain)(const struct hal_camera *cam, double analogue_gain);
    /* Fills buf (buf_bytes long, caller-owned) with one frame; -ETIMEDOUT after timeout_ms. */
    int (*capture)(const struct hal_camera *cam, void *buf, size_t buf_bytes, uint32_t timeout_ms,
                   struct hal_frame_info *info);
    void (*close)(const struct hal_camera *cam);
};

struct hal_camera {
    const char *name;
    const struct hal_camera_api *api;
    void *data;
};

struct hal_light;
struct hal_light_api {
    int (*set)(const struct hal_light *light, int on);
    int (*get)(const struct hal_light *light, int *on);
    void (*close)(const struct hal_light *light); /* forces the light off */
    /* A projector's lit colour from now on (rgb 0..255 each, not all 0), the spot kept; with the
     * light off (-EBUSY while on). NULL: a light of one colour (a GPIO LED): -ENOSYS. */
    int (*set_color)(const struct hal_light *light, const uint8_t rgb[3]);
};

struct hal_light {
    const char *name;
    const struct hal_light_api *api;
    void *data;
};

struct hal_clock;
struct hal_clock_api {
    int (*now_ns)(const struct hal_clock *clk, uint64_t *ns);
    int (*sleep_us)(const struct hal_clock *clk, uint64_t us);
};

struct hal_clock {
    const char *name;
    const struct hal_clock_api *api;
    void *data;
};

#define HAL_CALL(dev, slot, ...) ((dev)->api->slot ? (dev)->api->slot((dev), __VA_ARGS__) : -ENOSYS)

static inline int hal_camera_get_info(const struct hal_camera *c, struct hal_camera_info *i) { return HAL_CALL(c, get_info, i); }
static inline int hal_camera_configure(const struct hal_camera *c, uint32_t w, uint32_t h, hal_pixfmt f) { return HAL_CALL(c, configure, w, h, f); }
static inline int hal_camera_set_exposure_us(const struct hal_camera *c, uint32_t us) { return HAL_CALL(c, set_exposure_us, us); }
static inline int hal_camera_set_gain(const struct hal_camera *c, double g) { return HAL_CALL(c, set_gain, g); }
static inline int hal_camera_capture(const struct hal_camera *c, void *buf, size_t n, uint32_t timeout_ms, struct hal_frame_info *info) { return HAL_CALL(c, capture, buf, n, timeout_ms, info); }
static inline void hal_camera_close(const struct hal_camera *c) { if (c->api && c->api->close) c->api->close(c); }
static inline int hal_light_set(const struct hal_light *l, int on) { return HAL_CALL(l, set, on); }
static inline int hal_light_get(const struct hal_light *l, int *on) { return HAL_CALL(l, get, on); }
static inline int hal_light_set_color(const struct hal_light *l, const uint8_t rgb[3]) { return HAL_CALL(l, set_color, rgb); }
static inline void hal_light_close(const struct hal_light *l) { if (l->api && l->api->close) l->api->close(l); }
static inline int hal_clock_now_ns(const struct hal_clock *k, uint64_t *ns) { return HAL_CALL(k, now_ns, ns); }
static inline int hal_clock_sleep_us(const struct hal_clock *k, uint64_t us) { return HAL_CALL(k, sleep_us, us); }

/* The host's monotonic clock (hal/system_clock.c). */
int hal_system_clock_init(struct hal_clock *clk);

/* Every backend's error path: writes the message into err (when err and err_len are given) and
 * returns rc. */
int hal_errf(int rc, char *err, size_t err_len, const char *fmt, ...) __attribute__((format(printf, 4, 5)));

#ifdef __cplusplus
}
#endif
#endif
