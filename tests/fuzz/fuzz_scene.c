/* A simulated scene (hal/sim/sim_scene.c: --scene, --reference-scene). */
#include "fuzz/fuzz.h"
#include "sim/sim.h"

FUZZ_TARGET(scene)
{
    static struct sim_scene sc;
    const char *path = fuzz_write_file("fuzz.scene", data, size);
    if (!path)
        return 0;
    char err[512] = "";
    int rc = sim_scene_load(path, &sc, err, sizeof err);
    FUZZ_CHECK_REFUSAL(rc, err);
    return 0;
}
