/* Result sets: build under a temporary name, fsync, rename in one step (result_set.h). */
#include "result_set.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>
#include "atomic_file.h"
#include "fw_config.h"

#define BUILDING_PREFIX ".building-"
#define LATEST_TMP_PREFIX ".latest."
#define LOCK_NAME ".lock"

/* ---- ids: YYYYMMDDTHHMMSSZ-NNNN (at least four digits) ---- */
int fw_set_id_parse(const char *id, uint64_t *seq)
{
    static const char shape[] = "ddddddddTddddddZ-";
    size_t n = strlen(id);
    if (n < sizeof shape - 1 + 4 || n >= FW_SET_ID_MAX)
        return -EINVAL;
    for (size_t i = 0; i < sizeof shape - 1; i++)
        if (shape[i] == 'd' ? (id[i] < '0' || id[i] > '9') : id[i] != shape[i])
            return -EINVAL;
    uint64_t v;
    if (fw_parse_u64(id + sizeof shape - 1, UINT64_MAX / 16, &v))
        return -EINVAL;
    if (seq)
        *seq = v;
    return 0;
}

static int make_id(char *id, size_t n, uint64_t seq)
{
    time_t now = time(NULL);
    struct tm tm;
    char t[32];
    if (!gmtime_r(&now, &tm) || strftime(t, sizeof t, "%Y%m%dT%H%M%SZ", &tm) != 16)
        return -EOVERFLOW;
    int w = snprintf(id, n, "%s-%04" PRIu64, t, seq);
    return w > 0 && (size_t)w < n ? 0 : -ENAMETOOLONG;
}

/* ---- the lock ---- */
static int lock_dir(const char *dir, char *err, size_t err_len)
{
    char path[PATH_MAX];
    if (fw_path_join(path, sizeof path, dir, LOCK_NAME))
        return fw_errf(-ENAMETOOLONG, err, err_len, "%s: path too long", dir);
    int fd = open(path, O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0)
        return fw_errf(-errno, err, err_len, "cannot write result sets in %s: %s", dir,
                       strerror(errno));
    while (flock(fd, LOCK_EX) != 0) {
        if (errno == EINTR)
            continue;
        int e = errno;
        close(fd);
        return fw_errf(-e, err, err_len, "cannot lock %s: %s", path, strerror(e));
    }
    return fd;
}

static void unlock_dir(int fd) { close(fd); /* releases the flock */ }

static int sync_dir(const char *dir)
{
    int fd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd < 0)
        return -errno;
    int rc = fsync(fd) == 0 ? 0 : -errno;
    close(fd);
    return (rc == -EINVAL || rc == -EROFS) ? 0 : rc;
}

/* A flat folder and what is in it (sets and temporaries hold no sub-folders). */
static int remove_flat(const char *path)
{
    DIR *d = opendir(path);
    if (!d)
        return errno == ENOENT ? 0 : -errno;
    struct dirent *e;
    int rc = 0;
    char p[PATH_MAX];
    while ((e = readdir(d))) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, ".."))
            continue;
        if (fw_path_join(p, sizeof p, path, e->d_name) == 0 && unlink(p) != 0 && !rc)
            rc = -errno;
    }
    closedir(d);
    if (rmdir(path) != 0 && !rc)
        rc = -errno;
    return rc;
}

/* a name an atomic file's temporary has: *.tmp.<digits> */
static int is_atomic_tmp(const char *name)
{
    const char *t = strstr(name, ".tmp.");
    if (!t)
        return 0;
    const char *d = t + 5;
    while (strstr(d, ".tmp.")) /* the last one */
        d = strstr(d, ".tmp.") + 5;
    if (!*d)
        return 0;
    for (; *d; d++)
        if (*d < '0' || *d > '9')
            return 0;
    return 1;
}

/* Under the lock: everything an interrupted writer left. */
static int clean_locked(const char *dir, unsigned *removed, char *err, size_t err_len)
{
    DIR *d = opendir(dir);
    if (!d)
        return fw_errf(-errno, err, err_len, "cannot read %s: %s", dir, strerror(errno));
    struct dirent *e;
    char p[PATH_MAX];
    int rc = 0;
    while ((e = readdir(d))) {
        const char *n = e->d_name;
        int building = !strncmp(n, BUILDING_PREFIX, strlen(BUILDING_PREFIX));
        int link_tmp = !strncmp(n, LATEST_TMP_PREFIX, strlen(LATEST_TMP_PREFIX));
        /* an atomic file's temporary may be a live `measure --csv DIR/x`'s (it takes no lock) */
        if (!building && !link_tmp && !(is_atomic_tmp(n) && fw_atomic_tmp_is_stale(n)))
            continue;
        if (fw_path_join(p, sizeof p, dir, n))
            continue;
        int r = building ? remove_flat(p) : (unlink(p) == 0 ? 0 : -errno);
        if (r && !rc)
            rc = fw_errf(r, err, err_len, "cannot remove the leftover %s: %s", p, strerror(-r));
        else if (!r && removed)
            (*removed)++;
    }
    closedir(d);
    if (!rc && removed && *removed)
        (void)sync_dir(dir); /* best effort: a removal is no result */
    return rc;
}

static int point_latest(const char *dir, const char *id);

/* Under the lock: latest names the newest set (a kill between the set's rename and the link's
 * left it one behind); 1 if it was re-pointed. */
static int repair_latest(const char *dir)
{
    char id[FW_SET_ID_MAX], latest[PATH_MAX], target[FW_SET_ID_MAX + 1];
    if (fw_sets_newest(dir, id, sizeof id, NULL) || fw_path_join(latest, sizeof latest, dir,
                                                                 FW_SET_LATEST))
        return 0;
    ssize_t n = readlink(latest, target, sizeof target - 1);
    if (n >= 0) {
        target[n] = '\0';
        if (!strcmp(target, id))
            return 0;
    } else if (errno != ENOENT) {
        return 0; /* something else is named latest: not ours to replace */
    }
    return point_latest(dir, id) == 0;
}

int fw_sets_clean(const char *dir, unsigned *removed, char *err, size_t err_len)
{
    if (removed)
        *removed = 0;
    struct stat st;
    if (stat(dir, &st) != 0)
        return errno == ENOENT ? 0 : fw_errf(-errno, err, err_len, "%s: %s", dir, strerror(errno));
    int fd = lock_dir(dir, err, err_len);
    if (fd < 0)
        return fd;
    int rc = clean_locked(dir, removed, err, err_len);
    if (!rc && repair_latest(dir) && removed)
        (*removed)++;
    unlock_dir(fd);
    return rc;
}

int fw_sets_newest(const char *dir, char *id, size_t id_len, uint64_t *seq)
{
    DIR *d = opendir(dir);
    if (!d)
        return -errno;
    struct dirent *e;
    int found = 0;
    uint64_t best = 0;
    char p[PATH_MAX];
    while ((e = readdir(d))) {
        uint64_t s;
        struct stat st;
        if (fw_set_id_parse(e->d_name, &s) || fw_path_join(p, sizeof p, dir, e->d_name) ||
            lstat(p, &st) != 0 || !S_ISDIR(st.st_mode))
            continue;
        if (!found || s > best || (s == best && strcmp(e->d_name, id) > 0)) {
            if (strlen(e->d_name) >= id_len)
                continue;
            snprintf(id, id_len, "%s", e->d_name);
            best = s;
            found = 1;
        }
    }
    closedir(d);
    if (!found)
        return -ENOENT;
    if (seq)
        *seq = best;
    return 0;
}

/* ---- the state file: what the registers carry, numbers exact (C99 hex floats) ---- */
struct state_ctx {
    const struct fw_set_content *c;
    const char *id;
    uint64_t seq;
};

static void put_a(FILE *fp, const char *k, double v) { fprintf(fp, "%s %a\n", k, v); }

/* One channel's numbers (mono: the result's): from "bins" to its last "bin" line. */
static void put_block(FILE *fp, const pc_result *r)
{
    uint32_t bins = r->bins <= PC_MAX_BINS ? r->bins : PC_MAX_BINS;
    fprintf(fp, "bins %" PRIu32 "\nn_valid %" PRIu32 "\nglobal_flags %" PRIu32 "\nfit_ok %d\n", bins,
            r->n_valid <= bins ? r->n_valid : bins, r->global_flags, r->fit.ok != 0);
    put_a(fp, "hg_g", r->fit.g);
    put_a(fp, "hg_g_err", r->fit.g_err);
    put_a(fp, "hg_chi2_red", r->fit.chi2_red);
    fprintf(fp, "st_measured %d\n", r->st_measured != 0);
    put_a(fp, "st_per_mm", r->st_per_mm);
    fprintf(fp, "absolute_ok %d\n", r->absolute_ok != 0);
    put_a(fp, "ss_per_mm", r->ss_per_mm);
    fprintf(fp, "center_found %d\n", r->center.found != 0);
    put_a(fp, "center_x_px", r->center.x_px);
    put_a(fp, "center_y_px", r->center.y_px);
    fputs("# bin theta_deg p p_err p_sys_ms flags valid\n", fp);
    for (uint32_t i = 0; i < bins; i++)
        fprintf(fp, "bin %" PRIu32 " %a %a %a %a %u %d\n", i, r->theta_deg[i], r->p[i],
                r->p_err[i], r->p_sys_ms[i], (unsigned)r->flags[i], r->valid[i] != 0);
}

/* A channel's name in the state file: its letter (r, g, b; a light colour's in a sequence). */
static const char *state_channel_name(const struct fw_channels *c, uint32_t ch)
{
    return pc_channel_name(c->light_sequence ? c->channel[ch] : ch);
}

/* Mono: version 1, as it always was. Colour (several channels): version 2, the channels named
 * on one line, then each channel's block after a "channel NAME" line. */
static int state_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    (void)err;
    (void)err_len;
    const struct state_ctx *x = ctx;
    const struct fw_channels *c = x->c->channels;
    const uint32_t n = c && c->n > 1 && c->n <= PC_MAX_CHANNELS ? c->n : 1;
    fprintf(fp, "phasecam_result_state %d\nmeasurement_id %s\nseq %" PRIu64 "\nreference_used %d"
            "\nduration_ms %" PRIu32 "\n", n > 1 ? 2 : 1, x->id, x->seq,
            x->c->reference_used != 0, x->c->duration_ms);
    if (n == 1) {
        put_block(fp, x->c->r);
    } else {
        fprintf(fp, "channels %" PRIu32, n);
        for (uint32_t ch = 0; ch < n; ch++) fprintf(fp, " %s", state_channel_name(c, ch));
        fputc('\n', fp);
        for (uint32_t ch = 0; ch < n; ch++) {
            fprintf(fp, "channel %s\n", state_channel_name(c, ch));
            put_block(fp, ch ? c->r[ch] : x->c->r);
        }
    }
    fprintf(fp, "end %s\n", x->id);
    return ferror(fp) ? -EIO : 0;
}

struct file_ctx {
    const struct fw_set_content *c;
    enum fw_set_file which;
};

static int set_file_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    const struct file_ctx *f = ctx;
    if (f->c->channels && (f->c->channels->n > 1 || f->c->channels->lit_channels))
        return fw_report_write_set_file_channels(fp, f->which, f->c->channels, f->c->s,
                                                 &f->c->report, err, err_len);
    return fw_report_write_set_file(fp, f->which, f->c->r, f->c->s, &f->c->report, err, err_len);
}

/* Under the lock: the highest sequence number on disk (0 if none). */
static uint64_t newest_seq(const char *dir)
{
    char id[FW_SET_ID_MAX] = "";
    uint64_t s = 0;
    return fw_sets_newest(dir, id, sizeof id, &s) == 0 ? s : 0;
}

int fw_set_write(const char *dir, uint64_t min_seq, const struct fw_set_content *c, char *id,
                 size_t id_len, uint64_t *seq_out, char *err, size_t err_len)
{
    char e2[FW_ERR_MAX];
    int rc = fw_mkdir_p(dir, e2, sizeof e2);
    if (rc)
        return fw_errf(rc, err, err_len, "result set not written: %s", e2);
    int lock = lock_dir(dir, err, err_len);
    if (lock < 0)
        return lock;
    unsigned removed = 0;
    (void)clean_locked(dir, &removed, e2, sizeof e2);
    uint64_t seq = newest_seq(dir) + 1;
    if (seq < min_seq)
        seq = min_seq;
    char myid[FW_SET_ID_MAX], building[PATH_MAX], final[PATH_MAX], path[PATH_MAX], tmp_name[FW_SET_ID_MAX + 40];
    if ((rc = make_id(myid, sizeof myid, seq)) || strlen(myid) >= id_len) {
        unlock_dir(lock);
        return fw_errf(rc ? rc : -ENAMETOOLONG, err, err_len, "no id for result set %" PRIu64, seq);
    }
    snprintf(tmp_name, sizeof tmp_name, BUILDING_PREFIX "%s.%ld", myid, (long)getpid());
    if (fw_path_join(building, sizeof building, dir, tmp_name) ||
        fw_path_join(final, sizeof final, dir, myid)) {
        unlock_dir(lock);
        return fw_errf(-ENAMETOOLONG, err, err_len, "%s: path too long for a result set", dir);
    }
    if (mkdir(building, 0755) != 0) {
        int e = errno;
        unlock_dir(lock);
        return fw_errf(-e, err, err_len, "result set %s not written: cannot create %s: %s", myid,
                       building, strerror(e));
    }
    struct fw_set_content cc = *c;
    cc.report.measurement_id = myid;
    static const struct { const char *name; enum fw_set_file which; } files[] = {
        {"result.csv", FW_SET_CSV}, {"result.json", FW_SET_JSON}, {"result.svg", FW_SET_SVG},
        {"result.tabphase.xml", FW_SET_TABPHASE}, {"result_beta.csv", FW_SET_BETA},
    };
    for (size_t i = 0; i < sizeof files / sizeof files[0] && !rc; i++) {
        if ((files[i].which == FW_SET_TABPHASE && !c->tabphase) ||
            (files[i].which == FW_SET_BETA && !c->beta))
            continue;
        struct file_ctx fc = {&cc, files[i].which};
        if (fw_path_join(path, sizeof path, building, files[i].name))
            rc = fw_errf(-ENAMETOOLONG, e2, sizeof e2, "path too long");
        else
            rc = fw_atomic_write_file(path, set_file_writer, &fc, e2, sizeof e2);
    }
    struct state_ctx sc = {&cc, myid, seq};
    if (!rc && fw_path_join(path, sizeof path, building, FW_SET_STATE_FILE))
        rc = fw_errf(-ENAMETOOLONG, e2, sizeof e2, "path too long");
    if (!rc)
        rc = fw_atomic_write_file(path, state_writer, &sc, e2, sizeof e2);
    if (!rc && rename(building, final) != 0) {
        rc = fw_errf(-errno, e2, sizeof e2, "cannot rename %s to %s: %s", building, final,
                     strerror(errno));
    }
    if (rc) {
        remove_flat(building);
        unlock_dir(lock);
        return fw_errf(rc, err, err_len, "result set %s not written (the earlier sets are kept): %s",
                       myid, e2);
    }
    int synced = sync_dir(dir);
    rc = point_latest(dir, myid);
    if (!rc)
        synced = synced ? synced : sync_dir(dir);
    unlock_dir(lock);
    snprintf(id, id_len, "%s", myid);
    if (seq_out)
        *seq_out = seq;
    if (rc)
        return fw_errf(rc, err, err_len, "wrote result set %s but cannot point %s/latest at it: %s",
                       final, dir, strerror(-rc));
    if (synced)
        return fw_errf(synced, err, err_len, "wrote result set %s but cannot sync %s: %s", final,
                       dir, strerror(-synced));
    return 0;
}

/* latest -> id: a new link beside it, renamed over it. 0 or -errno. */
static int point_latest(const char *dir, const char *id)
{
    char link_tmp[PATH_MAX], latest[PATH_MAX], tmp_name[64];
    snprintf(tmp_name, sizeof tmp_name, LATEST_TMP_PREFIX "%ld", (long)getpid());
    if (fw_path_join(link_tmp, sizeof link_tmp, dir, tmp_name) ||
        fw_path_join(latest, sizeof latest, dir, FW_SET_LATEST))
        return -ENAMETOOLONG;
    unlink(link_tmp);
    if (symlink(id, link_tmp) != 0 || rename(link_tmp, latest) != 0) {
        int e = -errno;
        unlink(link_tmp);
        return e;
    }
    return 0;
}

/* ---- reading a state file back ---- */
struct reader {
    FILE *fp;
    const char *path;
    unsigned line;
    char buf[512];
    char *err;
    size_t err_len;
};

static int bad(struct reader *rd, const char *what)
{
    return fw_errf(-EINVAL, rd->err, rd->err_len, "%s:%u: %s", rd->path, rd->line, what);
}

/* The next line: "key rest"; rest points into buf. */
static int next_line(struct reader *rd, const char *key, char **rest)
{
    for (;;) {
        if (!fgets(rd->buf, sizeof rd->buf, rd->fp))
            return fw_errf(-EINVAL, rd->err, rd->err_len, "%s: ends after line %u, expected %s",
                           rd->path, rd->line, key);
        rd->line++;
        size_t n = strlen(rd->buf);
        if (n == 0 || rd->buf[n - 1] != '\n')
            return bad(rd, "line too long or not ended, expected a line of a result state");
        rd->buf[n - 1] = '\0';
        if (rd->buf[0] != '#')
            break;
    }
    size_t k = strlen(key);
    if (strncmp(rd->buf, key, k) || (rd->buf[k] != ' ' && rd->buf[k] != '\0')) {
        char m[128];
        snprintf(m, sizeof m, "expected the key '%s'", key);
        return bad(rd, m);
    }
    *rest = rd->buf[k] ? rd->buf + k + 1 : rd->buf + k;
    return 0;
}

static int read_u64(struct reader *rd, const char *key, uint64_t max, uint64_t *v)
{
    char *rest;
    int rc = next_line(rd, key, &rest);
    if (rc)
        return rc;
    if (fw_parse_u64(rest, max, v)) {
        char m[160];
        snprintf(m, sizeof m, "%s '%.40s', expected a whole number 0 to %" PRIu64, key, rest, max);
        return bad(rd, m);
    }
    return 0;
}

/* a hex or decimal number, the whole token; NaN allowed (the registers carry it), inf not */
static int parse_num(const char *s, char **end, double *v)
{
    errno = 0;
    *v = strtod(s, end);
    return *end == s || isinf(*v) ? -EINVAL : 0;
}

static int read_num(struct reader *rd, const char *key, double *v)
{
    char *rest, *end;
    int rc = next_line(rd, key, &rest);
    if (rc)
        return rc;
    if (parse_num(rest, &end, v) || *end) {
        char m[160];
        snprintf(m, sizeof m, "%s '%.40s', expected a number", key, rest);
        return bad(rd, m);
    }
    return 0;
}

/* One channel's block (put_block) into r. */
static int read_block(struct reader *rd, pc_result *r)
{
    char *rest;
    uint64_t v[8];
    double d[8];
    memset(r, 0, sizeof *r);
    int rc = read_u64(rd, "bins", PC_MAX_BINS, &v[2]);
    if (!rc && v[2] == 0) rc = bad(rd, "bins 0, expected 1 or more");
    if (!rc) rc = read_u64(rd, "n_valid", v[2], &v[3]);
    if (!rc) rc = read_u64(rd, "global_flags", UINT32_MAX, &v[4]);
    if (!rc) rc = read_u64(rd, "fit_ok", 1, &v[5]);
    if (!rc) rc = read_num(rd, "hg_g", &d[0]);
    if (!rc) rc = read_num(rd, "hg_g_err", &d[1]);
    if (!rc) rc = read_num(rd, "hg_chi2_red", &d[2]);
    if (!rc) rc = read_u64(rd, "st_measured", 1, &v[6]);
    if (!rc) rc = read_num(rd, "st_per_mm", &d[3]);
    if (!rc) rc = read_u64(rd, "absolute_ok", 1, &v[7]);
    if (!rc) rc = read_num(rd, "ss_per_mm", &d[4]);
    uint64_t found = 0;
    if (!rc) rc = read_u64(rd, "center_found", 1, &found);
    if (!rc) rc = read_num(rd, "center_x_px", &d[5]);
    if (!rc) rc = read_num(rd, "center_y_px", &d[6]);
    if (!rc && v[5] && !(d[0] >= -1.0 && d[0] <= 1.0))
        rc = bad(rd, "hg_g outside -1 to 1 with fit_ok 1");
    uint32_t bins = (uint32_t)(rc ? 0 : v[2]), n_valid = 0;
    for (uint32_t i = 0; i < bins && !rc; i++) {
        if ((rc = next_line(rd, "bin", &rest)))
            break;
        char *s = rest, *end;
        uint64_t k = 0;
        double t, p, pe, ps;
        k = strtoull(s, &end, 10);
        int ok = end != s && *end == ' ' && k == i;
        ok = ok && !parse_num(end + 1, &end, &t) && *end == ' ';
        ok = ok && !parse_num(end + 1, &end, &p) && *end == ' ';
        ok = ok && !parse_num(end + 1, &end, &pe) && *end == ' ';
        ok = ok && !parse_num(end + 1, &end, &ps) && *end == ' ';
        unsigned long fl = 0, va = 0;
        if (ok) {
            s = end + 1;
            fl = strtoul(s, &end, 10);
            ok = end != s && *end == ' ' && fl <= UINT16_MAX;
        }
        if (ok) {
            s = end + 1;
            va = strtoul(s, &end, 10);
            ok = end != s && *end == '\0' && va <= 1;
        }
        if (!ok) {
            char msg[96];
            snprintf(msg, sizeof msg, "expected 'bin %u THETA P P_ERR P_SYS FLAGS VALID'", i);
            rc = bad(rd, msg);
            break;
        }
        r->theta_deg[i] = t;
        r->p[i] = p;
        r->p_err[i] = pe;
        r->p_sys_ms[i] = ps;
        r->flags[i] = (uint16_t)fl;
        r->valid[i] = (uint8_t)va;
        n_valid += (uint32_t)va;
    }
    if (!rc && n_valid != v[3])
        rc = bad(rd, "n_valid differs from the bins marked valid");
    if (rc) return rc;
    r->bins = bins;
    r->n_valid = (uint32_t)v[3];
    r->global_flags = (uint32_t)v[4];
    r->fit.ok = (int)v[5];
    r->fit.g = d[0];
    r->fit.g_err = d[1];
    r->fit.chi2_red = d[2];
    r->st_measured = (int)v[6];
    r->st_per_mm = d[3];
    r->absolute_ok = (int)v[7];
    r->ss_per_mm = d[4];
    r->center.found = (int)found;
    r->center.x_px = d[5];
    r->center.y_px = d[6];
    return 0;
}

/* "channels N NAME...": 2 or 3 distinct channel letters into m. */
static int read_channels(struct reader *rd, struct fw_set_meta *m)
{
    char *rest, *end;
    int rc = next_line(rd, "channels", &rest);
    if (rc) return rc;
    unsigned long n = strtoul(rest, &end, 10);
    if (end == rest || n < 2 || n > PC_MAX_CHANNELS)
        return bad(rd, "channels, expected 2 or 3 and their names (channels 3 r g b)");
    m->channels = (uint32_t)n;
    for (uint32_t ch = 0; ch < n; ch++) {
        int known = end[0] == ' ' && end[1] && (end[2] == ' ' || end[2] == '\0');
        uint32_t which = PC_MAX_CHANNELS;
        for (uint32_t k = 0; known && k < PC_MAX_CHANNELS; k++)
            if (end[1] == pc_channel_name(k)[0]) which = k;
        for (uint32_t k = 0; which < PC_MAX_CHANNELS && k < ch; k++)
            if (m->channel[k] == which) which = PC_MAX_CHANNELS;
        if (which == PC_MAX_CHANNELS)
            return bad(rd, "channels: a name that is not r, g or b, or one twice, expected "
                           "channels N and N distinct names");
        m->channel[ch] = (uint8_t)which;
        end += 2;
    }
    if (*end) return bad(rd, "channels: more after the names, expected channels N and N names");
    return 0;
}

int fw_set_load_channels(const char *dir, const char *id, pc_result *r,
                         pc_result more[PC_MAX_CHANNELS - 1], struct fw_set_meta *m, char *err,
                         size_t err_len)
{
    uint64_t id_seq;
    if (fw_set_id_parse(id, &id_seq))
        return fw_errf(-EINVAL, err, err_len, "'%s' is no result set id, expected "
                       "YYYYMMDDTHHMMSSZ-NNNN", id);
    char set[PATH_MAX], path[PATH_MAX];
    if (fw_path_join(set, sizeof set, dir, id) ||
        fw_path_join(path, sizeof path, set, FW_SET_STATE_FILE))
        return fw_errf(-ENAMETOOLONG, err, err_len, "%s: path too long", dir);
    struct reader rd = {fopen(path, "re"), path, 0, "", err, err_len};
    if (!rd.fp)
        return fw_errf(-errno, err, err_len, "cannot read %s: %s", path, strerror(errno));
    memset(r, 0, sizeof *r);
    memset(m, 0, sizeof *m);
    m->channels = 1;
    char *rest;
    uint64_t v[2];
    int version = 0;
    int rc = next_line(&rd, "phasecam_result_state", &rest);
    if (!rc) version = !strcmp(rest, "1") ? 1 : !strcmp(rest, "2") ? 2 : 0;
    if (!rc && !version)
        rc = bad(&rd, "version, expected phasecam_result_state 1 (mono) or 2 (channels)");
    if (!rc && !(rc = next_line(&rd, "measurement_id", &rest)) && strcmp(rest, id))
        rc = bad(&rd, "measurement_id differs from the set's folder name");
    if (!rc && !(rc = read_u64(&rd, "seq", UINT64_MAX, &m->seq)) && m->seq != id_seq)
        rc = bad(&rd, "seq differs from the set's folder name");
    if (!rc) rc = read_u64(&rd, "reference_used", 1, &v[0]);
    if (!rc) rc = read_u64(&rd, "duration_ms", UINT32_MAX, &v[1]);
    if (!rc && version == 1) rc = read_block(&rd, r);
    if (!rc && version == 2) rc = read_channels(&rd, m);
    for (uint32_t ch = 0; !rc && version == 2 && ch < m->channels; ch++) {
        const char *want = pc_channel_name(m->channel[ch]);
        if (!(rc = next_line(&rd, "channel", &rest)) && strcmp(rest, want)) {
            char msg[96];
            snprintf(msg, sizeof msg, "channel '%.8s', expected channel %s (the channels line's "
                     "order)", rest, want);
            rc = bad(&rd, msg);
        }
        if (!rc) rc = read_block(&rd, ch ? &more[ch - 1] : r);
    }
    if (!rc && !(rc = next_line(&rd, "end", &rest)) && strcmp(rest, id))
        rc = bad(&rd, "end line names another set, expected 'end ID'");
    if (!rc && fgets(rd.buf, sizeof rd.buf, rd.fp))
        rc = bad(&rd, "more after the end line, expected the file to end");
    fclose(rd.fp);
    if (rc) {
        memset(r, 0, sizeof *r);
        m->channels = 1;
        return rc;
    }
    m->reference_used = (int)v[0];
    m->duration_ms = (uint32_t)v[1];
    return 0;
}

int fw_set_load(const char *dir, const char *id, pc_result *r, struct fw_set_meta *m, char *err,
                size_t err_len)
{
    static pc_result more[PC_MAX_CHANNELS - 1]; /* a colour set's g and b, read and checked */
    return fw_set_load_channels(dir, id, r, more, m, err, err_len);
}
