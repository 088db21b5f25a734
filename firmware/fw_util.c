/* Error formatting, strict number parsing and paths for the firmware. */
#include "fw_util.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

int fw_errf(int rc, char *err, size_t err_len, const char *fmt, ...)
{
    if (err && err_len) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err, err_len, fmt, ap);
        va_end(ap);
    }
    return rc;
}

int fw_exit_status(int rc, enum fw_rc_origin origin)
{
    if (rc == 0)
        return FW_EXIT_OK;
    if (origin == FW_ORIGIN_DEVICE)
        return rc == -EINVAL ? FW_EXIT_USAGE : FW_EXIT_FAIL;
    switch (-rc) {
    case EINVAL: case ENOTSUP: case ENOENT: case EACCES: case ENOTDIR: case EISDIR:
    case ENAMETOOLONG: case E2BIG: case EROFS: case ELOOP: case ENODATA: case ERANGE:
    case EADDRINUSE: case EADDRNOTAVAIL:
        return FW_EXIT_USAGE;
    default:
        return FW_EXIT_FAIL;
    }
}

void fw_join(char *buf, size_t n, const char *sep, const char *item)
{
    size_t len = strlen(buf);
    if (len + 1 < n)
        snprintf(buf + len, n - len, "%s%s", len ? sep : "", item);
}

int fw_parse_u64(const char *s, uint64_t max, uint64_t *out)
{
    if (!s || !*s)
        return -EINVAL;
    uint64_t v = 0;
    for (const char *p = s; *p; p++) {
        if (*p < '0' || *p > '9')
            return -EINVAL;
        unsigned d = (unsigned)(*p - '0');
        if (v > (UINT64_MAX - d) / 10)
            return -ERANGE;
        v = v * 10 + d;
    }
    if (v > max)
        return -ERANGE;
    *out = v;
    return 0;
}

int fw_parse_double(const char *s, double *out)
{
    if (!s || !*s)
        return -EINVAL;
    /* strtod would accept leading blanks, hex floats, "nan" and "inf": allow plain decimals only */
    for (const char *p = s; *p; p++)
        if (!strchr("0123456789+-.eE", *p))
            return -EINVAL;
    char *end = NULL;
    errno = 0;
    double v = strtod(s, &end);
    if (end == s || *end != '\0')
        return -EINVAL;
    if (errno == ERANGE || !isfinite(v))
        return -ERANGE;
    *out = v;
    return 0;
}

int fw_path_join(char *out, size_t out_len, const char *dir, const char *name)
{
    int n = snprintf(out, out_len, "%s/%s", dir, name);
    if (n < 0 || (size_t)n >= out_len)
        return -ENAMETOOLONG;
    return 0;
}

int fw_mkdir_p(const char *path, char *err, size_t err_len)
{
    char buf[PATH_MAX];
    size_t n = strlen(path);
    if (n == 0)
        return fw_errf(-EINVAL, err, err_len, "empty directory name, expected a path");
    if (n >= sizeof buf)
        return fw_errf(-ENAMETOOLONG, err, err_len, "directory name of %zu bytes, expected under %d",
                       n, PATH_MAX);
    memcpy(buf, path, n + 1);
    /* create each prefix ending before a '/', then the whole path */
    for (size_t i = 1; i <= n; i++) {
        if (buf[i] != '/' && buf[i] != '\0')
            continue;
        char c = buf[i];
        buf[i] = '\0';
        if (mkdir(buf, 0755) != 0 && errno != EEXIST)
            return fw_errf(-errno, err, err_len, "cannot create directory %s: %s", buf,
                           strerror(errno));
        buf[i] = c;
    }
    struct stat st;
    if (stat(path, &st) != 0)
        return fw_errf(-errno, err, err_len, "cannot create directory %s: %s", path, strerror(errno));
    if (!S_ISDIR(st.st_mode))
        return fw_errf(-ENOTDIR, err, err_len, "%s exists but is not a directory", path);
    return 0;
}
