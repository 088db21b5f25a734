/* Backend selection: the board names a backend per device, a table maps names to init
 * functions. A backend whose slot is NULL is not built into this binary. */
#ifndef BACKENDS_H
#define BACKENDS_H

#include <stddef.h>
#include <stdint.h>
#include "board.h"
#include "gpiod/gpiod_output.h"
#include "measurement.h"

struct mb_server_config;
struct sim_bench;
struct sim_scene;

/* What the backends may need beyond the board. */
struct fw_backend_env {
    const char *board_path;   /* for messages */
    const char *scene_path;   /* the sim backends' scene; NULL if none was given */
    int seed_given;
    uint64_t seed;            /* replaces the scene's seed if seed_given */
};

/* Devices opened for one board, closed together. */
struct fw_session {
    struct fw_devices dev;
    struct sim_bench *bench;  /* shared by the sim devices, NULL otherwise */
    int camera_open, light_open, clock_open;
    /* the camera backend's reason for its last failure ("" if none), NULL if it keeps none */
    const char *(*camera_why)(const struct hal_camera *cam);
    struct hal_gpiod_output rtu_de; /* serve's RS-485 driver-enable line; chip NULL: none */
};

/* Opens camera, light and clock as the board says. 0 or -errno; -ENOTSUP for a backend not
 * built in, -EINVAL for a combination that cannot work or a bad scene. */
FW_MUST_CHECK int fw_devices_open(const struct fw_board *b, const struct fw_backend_env *env,
                                  struct fw_session *s, char *err, size_t err_len);
/* Opens only the board's light, switches it off and closes it: what a service runs when it
 * stops, in case a crash left the beam on. The gpiod light is requested switched off; a sim or
 * record light has no beam to switch (0, nothing opened). 0 or -errno with err set. */
FW_MUST_CHECK int fw_light_off(const struct fw_board *b, const struct fw_backend_env *env,
                               char *err, size_t err_len);
/* serve --rtu-de gpio:[CHIP:]LINE: requests the line (hal/gpiod) as an output, low (receive), into
 * the session (fw_devices_close releases it) and points c->rtu_de_ops at it. Other modes: 0,
 * nothing opened. 0 or -errno with err naming the chip and line. */
FW_MUST_CHECK int fw_rtu_de_open(struct fw_session *s, struct mb_server_config *c, char *err,
                                 size_t err_len);
/* After a failed measurement: appends ": REASON" to err when the camera backend kept one (the
 * replay's "capture 2 asks exposure 100 us, but DIR/index.txt:3 recorded 1000 us", libcamera's
 * "no frame within 5000 ms"). Works after fw_devices_close too. Returns err. */
const char *fw_session_explain(const struct fw_session *s, char *err, size_t err_len);
/* Closes what is open (the light is forced off first). Safe on a failed open. */
void fw_devices_close(struct fw_session *s);
/* The scene the sim bench renders, NULL without one. */
const struct sim_scene *fw_session_scene(const struct fw_session *s);
/* Is the backend compiled in? */
int fw_camera_backend_built(int kind);
int fw_light_backend_built(int kind);
int fw_clock_backend_built(int kind);

#endif
