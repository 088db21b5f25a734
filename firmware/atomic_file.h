/* Atomic output files: a result on disk is written whole or not at all.
 * The data goes to `path.tmp.<pid>`, is flushed and fsync'ed, then renamed over path (and the
 * directory fsync'ed). On any error the temporary file is unlinked and path is left as it was. */
#ifndef ATOMIC_FILE_H
#define ATOMIC_FILE_H

#include <limits.h>
#include <stddef.h>
#include <stdio.h>
#include "fw_util.h"

/* Used in place after open (its stream points at it). */
struct fw_atomic_file {
    FILE *fp;                    /* write through this between open and commit */
    int fd;                      /* the temporary's */
    int write_errno;             /* of the first write that failed, 0 if none */
    char path[PATH_MAX];
    char tmp_path[PATH_MAX + 32];
};

/* A temporary's name (NAME.tmp.PID) whose process is gone: left by a kill or a power loss. */
int fw_atomic_tmp_is_stale(const char *name);
/* Creates the temporary file, after removing the stale temporaries of path that earlier
 * processes left (a kill or a power loss between open and commit). 0 or -errno, with "cannot write path: why" in err. */
FW_MUST_CHECK int fw_atomic_open(struct fw_atomic_file *f, const char *path, char *err, size_t err_len);
/* Flush, fsync, close, rename. On failure the temporary is gone and err says why, with the
 * errno of the write, flush or fsync that failed (a full disk: ENOSPC). */
FW_MUST_CHECK int fw_atomic_commit(struct fw_atomic_file *f, char *err, size_t err_len);
/* Drops the temporary file; safe to call after a failed open or commit. */
void fw_atomic_abort(struct fw_atomic_file *f);

/* The whole cycle around a writer: writer() returns 0 or -errno (with its own message in err);
 * a failed write, in the writer or at commit, is reported with its own errno. */
typedef int (*fw_atomic_writer)(FILE *fp, void *ctx, char *err, size_t err_len);
FW_MUST_CHECK int fw_atomic_write_file(const char *path, fw_atomic_writer writer, void *ctx,
                                       char *err, size_t err_len);

#endif
