/* A recording's index.txt (hal/replay/replay_camera.c: camera = replay). The folder holds two
 * small frames the seeds name (a.pgm 8-bit with an exposure comment, b.pgm 16-bit); the fuzzer
 * writes the index. */
#include "fuzz/fuzz.h"
#include "replay/replay.h"

#include <sys/stat.h>

static const char *recording(void)
{
    static char dir[300];
    if (dir[0])
        return dir;
    snprintf(dir, sizeof dir, "%s/recording", fuzz_dir());
    FUZZ_CHECK(mkdir(dir, 0700) == 0 || errno == EEXIST, "mkdir %s", dir);
    static const char a[] = "P5\n# exposure 1000 us\n2 2\n255\n\x01\x02\x03\x04";
    static const char b[] = "P5\n2 2\n4095\n\x00\x01\x00\x02\x0f\xff\x00\x00";
    char path[400];
    FILE *f;
    snprintf(path, sizeof path, "%s/a.pgm", dir);
    FUZZ_CHECK((f = fopen(path, "wb")) && fwrite(a, 1, sizeof a - 1, f) == sizeof a - 1 &&
               fclose(f) == 0, "%s", path);
    snprintf(path, sizeof path, "%s/b.pgm", dir);
    FUZZ_CHECK((f = fopen(path, "wb")) && fwrite(b, 1, sizeof b - 1, f) == sizeof b - 1 &&
               fclose(f) == 0, "%s", path);
    return dir;
}

FUZZ_TARGET(replay_index)
{
    const char *dir = recording();
    char path[400];
    snprintf(path, sizeof path, "%s/index.txt", dir);
    FILE *f = fopen(path, "wb");
    if (!f)
        return 0;
    size_t w = fwrite(data, 1, size, f);
    if (fclose(f) != 0 || w != size)
        return 0;
    struct hal_camera cam;
    memset(&cam, 0, sizeof cam);
    struct hal_replay_config cfg = {dir, NULL};
    char err[768] = "";
    int rc = hal_replay_camera_init(&cam, &cfg, err, sizeof err);
    FUZZ_CHECK_REFUSAL(rc, err);
    if (rc == 0) {
        uint32_t width, height;
        size_t frames;
        const char *first;
        FUZZ_CHECK(hal_replay_camera_recording(&cam, &width, &height, &frames, &first) == 0, "info");
        FUZZ_CHECK(width == 2 && height == 2 && frames >= 1 && frames <= HAL_REPLAY_MAX_FRAMES,
                   "%ux%u, %zu frames", width, height, frames);
        /* a path the index named is inside the folder */
        FUZZ_CHECK(strncmp(first, dir, strlen(dir)) == 0 && !strstr(first + strlen(dir), "/../"),
                   "frame %s outside %s", first, dir);
        hal_camera_close(&cam);
    }
    return 0;
}
