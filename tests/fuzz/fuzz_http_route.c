/* The status page's router (firmware/status_page.c: serve --http): the request path as sent. It
 * must answer the page, a result set's own file, or 404, and never open anything else: a served
 * file is checked to lie inside the result sets' folder. */
#include <fcntl.h>
#include <limits.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include "fuzz/fuzz.h"
#include "status_page.h"

static void snapshot(void *ctx, struct fw_status_view *v, pc_result *r)
{
    (void)ctx;
    (void)r;
    memset(v, 0, sizeof *v);
}

/* a result-set folder with one set of every file the page serves, made once */
static const char *sets_dir(void)
{
    static char dir[512];
    if (dir[0])
        return dir;
    snprintf(dir, sizeof dir, "%s/http_sets", fuzz_dir());
    char set[600];
    snprintf(set, sizeof set, "%s/20261217T000000Z-0001", dir);
    mkdir(dir, 0700);
    mkdir(set, 0700);
    static const char *const files[] = {"result.csv", "result.json", "result.svg", "result_beta.csv",
                                        "result.tabphase.xml", "result.state"};
    for (size_t i = 0; i < sizeof files / sizeof files[0]; i++) {
        char p[700];
        snprintf(p, sizeof p, "%s/%s", set, files[i]);
        int fd = open(p, O_WRONLY | O_CREAT | O_TRUNC, 0600);
        if (fd >= 0) {
            (void)!write(fd, "x\n", 2);
            close(fd);
        }
    }
    return dir;
}

FUZZ_TARGET(http_route)
{
    char path[2048];
    if (size >= sizeof path)
        return 0;
    memcpy(path, data, size);
    path[size] = '\0';
    struct fw_status_page pg = {snapshot, NULL, "fuzz", "fuzz.conf", sets_dir()};
    struct http_answer a = {404, NULL, NULL, 0, -1, 0};
    fw_status_route(&pg, path, &a);
    FUZZ_CHECK(a.status == 200 || a.status == 404 || a.status == 500, "status %u", a.status);
    if (a.fd >= 0) {
        /* the file served lies in the sets' folder */
        char link[64], real[PATH_MAX], base[PATH_MAX];
        snprintf(link, sizeof link, "/proc/self/fd/%d", a.fd);
        ssize_t n = readlink(link, real, sizeof real - 1);
        FUZZ_CHECK(n > 0, "served fd %d has no path", a.fd);
        real[n] = '\0';
        FUZZ_CHECK(realpath(pg.out_dir, base) != NULL, "no sets folder");
        size_t bl = strlen(base);
        FUZZ_CHECK(!strncmp(real, base, bl) && real[bl] == '/', "served %s outside %s for '%s'", real,
                   base, path);
        FUZZ_CHECK(a.status == 200, "an fd with status %u", a.status);
        close(a.fd);
    } else if (a.status == 200) {
        FUZZ_CHECK(a.body && a.len > 0, "200 without a body for '%s'", path);
    }
    return 0;
}
