/* Write to a temporary beside the target, fsync, rename: readers see the old file or the new. */
#define _GNU_SOURCE /* fopencookie: a failed write's errno is kept until it is reported */
#include "atomic_file.h"

#include <dirent.h>
#include <errno.h>
#include <signal.h>
#include <stdlib.h>
#include <fcntl.h>
#include <libgen.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* The stream's writes: the first failure's errno stays in f->write_errno (stdio keeps only
 * the error flag, and errno is long overwritten by the time the caller looks). */
static ssize_t stream_write(void *cookie, const char *buf, size_t n)
{
    struct fw_atomic_file *f = cookie;
    size_t done = 0;
    while (done < n) {
        ssize_t w = write(f->fd, buf + done, n - done);
        if (w < 0 && errno == EINTR)
            continue;
        if (w <= 0) {
            if (!f->write_errno)
                f->write_errno = w < 0 ? errno : EIO;
            break;
        }
        done += (size_t)w;
    }
    return (ssize_t)done; /* short: stdio sets the stream's error flag */
}

static int stream_close(void *cookie)
{
    struct fw_atomic_file *f = cookie;
    int rc = close(f->fd);
    f->fd = -1;
    return rc;
}

/* errno of the failed write, else fallback */
static int write_error(const struct fw_atomic_file *f, int fallback)
{
    return f->write_errno ? f->write_errno : fallback ? fallback : EIO;
}

int fw_atomic_tmp_is_stale(const char *name)
{
    const char *t = strrchr(name, '.');
    if (!t || t - name < 4 || strncmp(t - 4, ".tmp", 4) || !t[1])
        return 0;
    char *end;
    errno = 0;
    long pid = strtol(t + 1, &end, 10);
    if (*end || errno || pid <= 0 || t[1] < '0' || t[1] > '9')
        return 0;
    if (pid == (long)getpid())
        return 1; /* ours is never open across calls: an earlier process with our pid left it */
    return kill((pid_t)pid, 0) != 0 && errno == ESRCH;
}

/* path's temporaries (path.tmp.PID) whose writer is gone; errors ignored: the write decides */
static void remove_stale(const char *path)
{
    char dir[PATH_MAX], base[PATH_MAX], p[PATH_MAX + 300];
    snprintf(dir, sizeof dir, "%s", path);
    snprintf(base, sizeof base, "%s", path);
    const char *b = basename(base);
    size_t bn = strlen(b);
    const char *dn = dirname(dir);
    DIR *d = opendir(dn);
    if (!d)
        return;
    struct dirent *e;
    while ((e = readdir(d)))
        if (!strncmp(e->d_name, b, bn) && !strncmp(e->d_name + bn, ".tmp.", 5) &&
            fw_atomic_tmp_is_stale(e->d_name)) {
            snprintf(p, sizeof p, "%s/%s", dn, e->d_name);
            unlink(p);
        }
    closedir(d);
}

int fw_atomic_open(struct fw_atomic_file *f, const char *path, char *err, size_t err_len)
{
    f->fp = NULL;
    f->fd = -1;
    f->write_errno = 0;
    f->tmp_path[0] = '\0';
    size_t n = strlen(path);
    if (n == 0)
        return fw_errf(-EINVAL, err, err_len, "empty output file name, expected a path");
    if (n >= sizeof f->path)
        return fw_errf(-ENAMETOOLONG, err, err_len, "output path of %zu bytes, expected under %zu",
                       n, sizeof f->path);
    memcpy(f->path, path, n + 1);
    snprintf(f->tmp_path, sizeof f->tmp_path, "%s.tmp.%ld", path, (long)getpid());
    remove_stale(path);

    int fd = open(f->tmp_path, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd < 0 && errno == EEXIST) {
        /* left by an earlier process with our pid that died mid-write: it is ours to replace */
        unlink(f->tmp_path);
        fd = open(f->tmp_path, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    }
    if (fd < 0) {
        int e = errno;
        f->tmp_path[0] = '\0';
        return fw_errf(-e, err, err_len, "cannot write %s: %s", path, strerror(e));
    }
    f->fd = fd;
    f->fp = fopencookie(f, "w", (cookie_io_functions_t){NULL, stream_write, NULL, stream_close});
    if (!f->fp) {
        int e = errno;
        close(fd);
        f->fd = -1;
        fw_atomic_abort(f);
        return fw_errf(-e, err, err_len, "cannot write %s: %s", path, strerror(e));
    }
    return 0;
}

void fw_atomic_abort(struct fw_atomic_file *f)
{
    if (f->fp) {
        fclose(f->fp);
        f->fp = NULL;
    }
    if (f->tmp_path[0]) {
        unlink(f->tmp_path);
        f->tmp_path[0] = '\0';
    }
}

/* Makes the rename durable; a failure here is reported but the file is already in place. */
static int fsync_parent(const char *path)
{
    char dir[PATH_MAX];
    snprintf(dir, sizeof dir, "%s", path);
    int fd = open(dirname(dir), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd < 0)
        return -errno;
    int rc = fsync(fd) == 0 ? 0 : -errno;
    close(fd);
    /* some file systems cannot fsync a directory; the data itself is already synced */
    return (rc == -EINVAL || rc == -EROFS) ? 0 : rc;
}

int fw_atomic_commit(struct fw_atomic_file *f, char *err, size_t err_len)
{
    if (!f->fp)
        return fw_errf(-EBADF, err, err_len, "%s: commit without an open file", f->path);
    int e = 0;
    if (fflush(f->fp) != 0 || ferror(f->fp))
        e = write_error(f, 0);
    else if (fsync(f->fd) != 0)
        e = errno;
    if (fclose(f->fp) != 0 && !e)
        e = write_error(f, errno);
    f->fp = NULL;
    if (!e && rename(f->tmp_path, f->path) != 0)
        e = errno;
    if (e) {
        fw_atomic_abort(f);
        return fw_errf(-e, err, err_len, "cannot write %s: %s", f->path, strerror(e));
    }
    f->tmp_path[0] = '\0';
    int rc = fsync_parent(f->path);
    if (rc)
        return fw_errf(rc, err, err_len, "wrote %s but could not sync its directory: %s", f->path,
                       strerror(-rc));
    return 0;
}

int fw_atomic_write_file(const char *path, fw_atomic_writer writer, void *ctx, char *err,
                         size_t err_len)
{
    struct fw_atomic_file f;
    int rc = fw_atomic_open(&f, path, err, err_len);
    if (rc)
        return rc;
    if (err && err_len)
        err[0] = '\0';
    rc = writer(f.fp, ctx, err, err_len);
    /* a failed write is the cause, whatever the writer made of it (stream writers say -EIO) */
    if (rc && f.write_errno && !(err && err_len && err[0]))
        rc = -f.write_errno;
    if (rc) {
        fw_atomic_abort(&f);
        if (err && err_len && !err[0])
            fw_errf(rc, err, err_len, "cannot write %s: %s", path, strerror(-rc));
        return rc;
    }
    return fw_atomic_commit(&f, err, err_len);
}
