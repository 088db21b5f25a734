/* The backend table. To add one, write its open function and put it in its slot below;
 * nothing else in the firmware changes. */
#include "backends.h"

#include <stdio.h>
#include <string.h>
#include "drm/drm_light.h"
#include "gpiod/gpiod_light.h"
#include "libcamera/lc_camera.h"
#include "mb_server.h"
#include "replay/replay.h"
#include "sim/sim.h"

_Static_assert(FW_BOARD_NO_LINE == HAL_GPIOD_NO_LINE, "one value for a line that is not wired");

/* The sim devices share one bench, created on first use from the scene. */
static int need_bench(struct fw_session *s, const struct fw_backend_env *env, const char *dev,
                      char *err, size_t err_len)
{
    static struct sim_scene scene; /* about 330 KB of tables: not on the stack */
    if (s->bench)
        return 0;
    if (!env->scene_path)
        return fw_errf(-EINVAL, err, err_len,
                       "%s: %s = sim needs a scene, expected --scene FILE", env->board_path, dev);
    int rc = sim_scene_load(env->scene_path, &scene, err, err_len);
    if (rc)
        return rc;
    if (env->seed_given)
        scene.seed = env->seed;
    return sim_bench_create(&scene, &s->bench, err, err_len);
}

static int sim_camera_open(struct hal_camera *cam, const struct fw_board *b, struct fw_session *s,
                           const struct fw_backend_env *env, char *err, size_t err_len)
{
    (void)b;
    int rc = need_bench(s, env, "camera", err, err_len);
    if (rc)
        return rc;
    rc = sim_camera_init(cam, s->bench);
    return rc ? fw_errf(rc, err, err_len, "sim camera: init failed: %s", strerror(-rc)) : 0;
}

static int sim_light_open(struct hal_light *light, const struct fw_board *b, struct fw_session *s,
                          const struct fw_backend_env *env, char *err, size_t err_len)
{
    struct hal_light_pattern pattern; /* the projector's colour (board keys) */
    int rc = fw_board_light_pattern(b, &pattern, err, err_len);
    if (!rc)
        rc = need_bench(s, env, "light", err, err_len);
    if (rc)
        return rc;
    rc = sim_light_init(light, s->bench);
    if (!rc)
        rc = sim_light_set_pattern(light, &pattern);
    return rc ? fw_errf(rc, err, err_len, "sim light: init failed: %s", strerror(-rc)) : 0;
}

static int sim_clock_open(struct hal_clock *clk, const struct fw_board *b, struct fw_session *s,
                          const struct fw_backend_env *env, char *err, size_t err_len)
{
    (void)b;
    int rc = need_bench(s, env, "clock", err, err_len);
    if (rc)
        return rc;
    rc = sim_clock_init(clk, s->bench);
    return rc ? fw_errf(rc, err, err_len, "sim clock: init failed: %s", strerror(-rc)) : 0;
}

static int system_clock_open(struct hal_clock *clk, const struct fw_board *b,
                             struct fw_session *s, const struct fw_backend_env *env, char *err,
                             size_t err_len)
{
    (void)b;
    (void)s;
    (void)env;
    int rc = hal_system_clock_init(clk);
    return rc ? fw_errf(rc, err, err_len, "system clock: init failed: %s", strerror(-rc)) : 0;
}

static int libcamera_open(struct hal_camera *cam, const struct fw_board *b, struct fw_session *s,
                          const struct fw_backend_env *env, char *err, size_t err_len)
{
    (void)s;
    (void)env;
    /* the exposures and gain the board will ask, checked against the configured mode */
    struct hal_libcamera_config c = {b->camera_id, b->sensor_width_px, b->sensor_height_px,
                                     b->bit_depth, b->n_exposures ? b->exposures_us : &b->exposure_us,
                                     b->n_exposures ? b->n_exposures : 1,
                                     b->n_exposures ? "exposures_us" : "exposure_us",
                                     b->analogue_gain};
    s->camera_why = hal_libcamera_last_error;
    return hal_libcamera_camera_init(cam, &c, err, err_len);
}

/* The recording is checked against the board before anything is captured. */
static int replay_camera_open(struct hal_camera *cam, const struct fw_board *b,
                              struct fw_session *s, const struct fw_backend_env *env, char *err,
                              size_t err_len)
{
    if (!b->camera_id[0])
        return fw_errf(-EINVAL, err, err_len, "%s: camera = replay needs camera_id, expected the "
                       "folder of a recording (its index.txt)", env->board_path);
    /* the light is opened next; the camera reads its state only when capturing */
    struct hal_replay_config c = {b->camera_id, &s->dev.light};
    s->camera_why = hal_replay_camera_last_error;
    int rc = hal_replay_camera_init(cam, &c, err, err_len);
    if (rc)
        return rc;
    uint32_t w = 0, h = 0;
    const char *first = "";
    rc = hal_replay_camera_recording(cam, &w, &h, NULL, &first);
    if (!rc && (w != b->sensor_width_px || h != b->sensor_height_px))
        rc = fw_errf(-EINVAL, err, err_len, "%s is %ux%u but the board %s expects %ux%u, expected "
                     "sensor_width_px and sensor_height_px of the recording", first, w, h,
                     env->board_path, b->sensor_width_px, b->sensor_height_px);
    if (rc)
        hal_camera_close(cam);
    return rc;
}

static int gpiod_light_open(struct hal_light *light, const struct fw_board *b,
                            struct fw_session *s, const struct fw_backend_env *env, char *err,
                            size_t err_len)
{
    (void)s;
    (void)env;
    struct hal_gpiod_config c = {b->gpio_chip, b->beam_line, b->beam_active_low, b->trigger_line,
                                 b->status_led_line, "phasecam"};
    return hal_gpiod_light_init(light, &c, err, err_len);
}

static int record_light_open(struct hal_light *light, const struct fw_board *b,
                             struct fw_session *s, const struct fw_backend_env *env, char *err,
                             size_t err_len)
{
    (void)env;
    /* the clock is opened after the light; the recorder reads it only when switched */
    struct hal_record_config c = {&s->dev.clock, b->light_log};
    return hal_record_light_init(light, &c, err, err_len);
}

/* The projector: its board pattern, then the card; the spot is checked against the mode. */
static int drm_light_open(struct hal_light *light, const struct fw_board *b, struct fw_session *s,
                          const struct fw_backend_env *env, char *err, size_t err_len)
{
    (void)s;
    (void)env;
    struct hal_drm_config c = {b->drm_card, b->drm_connector, {{0}, 0, 0, 0, 0}, 0};
    int rc = fw_board_light_pattern(b, &c.pattern, err, err_len); /* checked at load already */
    return rc ? rc : hal_drm_light_init(light, &c, err, err_len);
}

typedef int (*camera_open_fn)(struct hal_camera *, const struct fw_board *, struct fw_session *,
                              const struct fw_backend_env *, char *, size_t);
typedef int (*light_open_fn)(struct hal_light *, const struct fw_board *, struct fw_session *,
                             const struct fw_backend_env *, char *, size_t);
typedef int (*clock_open_fn)(struct hal_clock *, const struct fw_board *, struct fw_session *,
                             const struct fw_backend_env *, char *, size_t);

/* NULL: not built in this binary. */
static const camera_open_fn camera_backends[FW_CAMERA_KINDS] = {
    [FW_CAMERA_SIM] = sim_camera_open,
    [FW_CAMERA_LIBCAMERA] = libcamera_open,
    [FW_CAMERA_REPLAY] = replay_camera_open,
};
static const light_open_fn light_backends[FW_LIGHT_KINDS] = {
    [FW_LIGHT_SIM] = sim_light_open,
    [FW_LIGHT_GPIOD] = gpiod_light_open,
    [FW_LIGHT_RECORD] = record_light_open,
    [FW_LIGHT_DRM] = drm_light_open,
};
static const clock_open_fn clock_backends[FW_CLOCK_KINDS] = {
    [FW_CLOCK_SIM] = sim_clock_open,
    [FW_CLOCK_SYSTEM] = system_clock_open,
};

int fw_camera_backend_built(int k) { return k >= 0 && k < FW_CAMERA_KINDS && camera_backends[k]; }
int fw_light_backend_built(int k) { return k >= 0 && k < FW_LIGHT_KINDS && light_backends[k]; }
int fw_clock_backend_built(int k) { return k >= 0 && k < FW_CLOCK_KINDS && clock_backends[k]; }

static int not_built(const struct fw_backend_env *env, const char *dev, const char *kind,
                     int kinds, int (*built)(int), const char *(*name)(int), char *err,
                     size_t err_len)
{
    char list[128] = "";
    for (int k = 0; k < kinds; k++)
        if (built(k))
            fw_join(list, sizeof list, ", ", name(k));
    return fw_errf(-ENOTSUP, err, err_len,
                   "%s: %s = %s: backend not built in this binary, expected one of: %s",
                   env->board_path, dev, kind, list);
}

int fw_devices_open(const struct fw_board *b, const struct fw_backend_env *env,
                    struct fw_session *s, char *err, size_t err_len)
{
    memset(s, 0, sizeof *s);
    /* refuse before opening anything, so a bad board touches no device */
    if (!fw_camera_backend_built(b->camera))
        return not_built(env, "camera", fw_camera_kind_name(b->camera), FW_CAMERA_KINDS,
                         fw_camera_backend_built, fw_camera_kind_name, err, err_len);
    if (!fw_light_backend_built(b->light))
        return not_built(env, "light", fw_light_kind_name(b->light), FW_LIGHT_KINDS,
                         fw_light_backend_built, fw_light_kind_name, err, err_len);
    if (!fw_clock_backend_built(b->clock))
        return not_built(env, "clock", fw_clock_kind_name(b->clock), FW_CLOCK_KINDS,
                         fw_clock_backend_built, fw_clock_kind_name, err, err_len);
    if ((b->camera == FW_CAMERA_SIM) != (b->light == FW_LIGHT_SIM))
        return fw_errf(-EINVAL, err, err_len,
                       "%s: camera = %s with light = %s: the simulated camera sees only the "
                       "simulated light, expected both sim or neither", env->board_path,
                       fw_camera_kind_name(b->camera), fw_light_kind_name(b->light));

    int rc = camera_backends[b->camera](&s->dev.camera, b, s, env, err, err_len);
    if (!rc) {
        s->camera_open = 1;
        rc = light_backends[b->light](&s->dev.light, b, s, env, err, err_len);
    }
    if (!rc) {
        s->light_open = 1;
        rc = clock_backends[b->clock](&s->dev.clock, b, s, env, err, err_len);
    }
    if (!rc)
        s->clock_open = 1;
    if (rc)
        fw_devices_close(s);
    return rc;
}

int fw_light_off(const struct fw_board *b, const struct fw_backend_env *env, char *err,
                 size_t err_len)
{
    if (b->light != FW_LIGHT_GPIOD && b->light != FW_LIGHT_DRM)
        return 0;
    struct fw_session s;
    memset(&s, 0, sizeof s);
    /* gpiod: requested off; drm: opened showing black */
    int rc = light_backends[b->light](&s.dev.light, b, &s, env, err, err_len);
    if (rc)
        return rc;
    rc = hal_light_set(&s.dev.light, 0);
    hal_light_close(&s.dev.light);
    return rc ? fw_errf(rc, err, err_len, "light '%s': cannot switch off: %s", s.dev.light.name,
                        strerror(-rc))
              : 0;
}

static int rtu_de_set(void *ctx, int transmit) { return hal_gpiod_output_set(ctx, transmit); }

int fw_rtu_de_open(struct fw_session *s, struct mb_server_config *c, char *err, size_t err_len)
{
    if (!c->rtu_device[0] || c->rtu_de != MB_DE_GPIO)
        return 0;
    struct hal_gpiod_output_config g = {
        c->rtu_de_gpio_chip, c->rtu_de_gpio_line, 0, "RS-485 driver enable",
        "--rtu-de gpio:CHIP:LINE (without CHIP, the board's gpio_chip)", "phasecam-rs485-de"};
    int rc = hal_gpiod_output_open(&s->rtu_de, &g, err, err_len);
    if (!rc)
        c->rtu_de_ops = (struct mb_de_ops){rtu_de_set, &s->rtu_de};
    return rc;
}

const char *fw_session_explain(const struct fw_session *s, char *err, size_t err_len)
{
    const char *why = s->camera_why ? s->camera_why(&s->dev.camera) : NULL;
    size_t used = strnlen(err, err_len);
    if (why && why[0] && used + 2 < err_len)
        snprintf(err + used, err_len - used, ": %s", why);
    return err;
}

void fw_devices_close(struct fw_session *s)
{
    if (s->light_open)
        hal_light_close(&s->dev.light);
    if (s->camera_open)
        hal_camera_close(&s->dev.camera);
    hal_gpiod_output_close(&s->rtu_de);
    s->light_open = s->camera_open = s->clock_open = 0;
    if (s->bench) {
        sim_bench_destroy(s->bench);
        s->bench = NULL;
    }
}

const struct sim_scene *fw_session_scene(const struct fw_session *s)
{
    return s->bench ? sim_bench_scene(s->bench) : NULL;
}
