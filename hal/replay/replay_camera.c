/* The replay camera (replay.h): an index of recorded frames, checked at init, read at capture. */
#include "replay.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "pc_limits.h"
#include "replay_internal.h"

#define XSTR(x) #x
#define STR(x) XSTR(x)

#define INDEX_LINE_MAX 1024

enum rp_kind { RP_PGM, RP_PNG, RP_RAW };
static const char *const kind_name[] = {"PGM", "PNG", "raw"};

struct rp_entry {
    char path[HAL_REPLAY_PATH_MAX];
    enum rp_kind kind;
    int light_on;
    uint32_t exposure_us;
    int gain_given;
    double gain;
    unsigned line;
};

struct replay_state {
    int in_use;
    char index_path[HAL_REPLAY_PATH_MAX];
    struct rp_entry e[HAL_REPLAY_MAX_FRAMES];
    size_t n, next;
    uint32_t width, height, bit_depth;
    const struct hal_light *light;
    int configured;
    uint32_t exposure_us;
    double gain;
    uint64_t t_ns;
    uint32_t sequence;
    uint32_t cfa;          /* the index's "cfa ORDER" line (HAL_CFA_*); NONE: the files' own */
    unsigned cfa_line;     /* its line; 0: none */
    char last_error[640];
};

static struct replay_state rs; /* one instance per process */

/* Which reader, from the file's first bytes. */
static int sniff(const char *path, enum rp_kind *kind, char *err, size_t n)
{
    FILE *fp = fopen(path, "rb");
    if (!fp) {
        int e = errno;
        return hal_errf(-e, err, n, "%s: cannot open: %s", path, strerror(e));
    }
    unsigned char m[8] = {0};
    size_t got = fread(m, 1, sizeof m, fp);
    fclose(fp);
    static const unsigned char png_magic[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    if (got >= 2 && m[0] == 'P' && m[1] == '5')
        *kind = RP_PGM;
    else if (got == 8 && !memcmp(m, png_magic, 8))
        *kind = RP_PNG;
    else if (got == 8)
        *kind = RP_RAW;
    else
        return hal_errf(-EINVAL, err, n, "%s: %zu bytes long, expected a PGM, PNG or raw frame", path,
                       got);
    return 0;
}

static int read_frame(const struct rp_entry *e, uint16_t *buf, size_t cap, struct rp_image *img,
                      char *err, size_t n)
{
    switch (e->kind) {
    case RP_PGM: return rp_pgm_read(e->path, buf, cap, img, err, n);
    case RP_PNG: return rp_png_read(e->path, buf, cap, img, err, n);
    case RP_RAW: return rp_raw_read(e->path, buf, cap, img, err, n);
    }
    return -EINVAL;
}

int rp_parse_u32(const char *s, uint32_t lo, uint32_t hi, uint32_t *out)
{
    if (!s || *s < '0' || *s > '9')
        return -EINVAL;
    char *end;
    errno = 0;
    unsigned long long v = strtoull(s, &end, 10);
    if (errno || *end || v < lo || v > hi)
        return -EINVAL;
    *out = (uint32_t)v;
    return 0;
}

/* Does a relative path have a ".." component? */
static int climbs_out(const char *p)
{
    for (const char *c = p; *c; c += strcspn(c, "/"), c += *c == '/')
        if (c[0] == '.' && c[1] == '.' && (c[2] == '/' || c[2] == '\0'))
            return 1;
    return 0;
}

/* One index line (comment cut, not blank) into e; the frame's header is read here. */
static int parse_entry(char *line, const char *dir, unsigned lineno, struct rp_entry *e, char *err,
                       size_t n)
{
    const char *ip = rs.index_path;
    char *tok[5];
    int nt = 0;
    for (char *save = NULL, *t = strtok_r(line, " \t\r", &save); t; t = strtok_r(NULL, " \t\r", &save)) {
        if (nt == 4)
            return hal_errf(-EINVAL, err, n, "%s:%u: more than 4 fields, expected FILE LIGHT "
                           "EXPOSURE_US [GAIN]", ip, lineno);
        tok[nt++] = t;
    }
    if (nt < 3)
        return hal_errf(-EINVAL, err, n, "%s:%u: %d field(s), expected FILE LIGHT EXPOSURE_US [GAIN]",
                       ip, lineno, nt);
    memset(e, 0, sizeof *e);
    e->line = lineno;
    if (tok[0][0] == '/')
        return hal_errf(-EINVAL, err, n, "%s:%u: file '%.60s' is an absolute path, expected one "
                       "relative to the recording's folder", ip, lineno, tok[0]);
    if (climbs_out(tok[0]))
        return hal_errf(-EINVAL, err, n, "%s:%u: file '%.60s' has a '..' component, expected a "
                       "path inside the recording's folder", ip, lineno, tok[0]);
    int len = snprintf(e->path, sizeof e->path, "%s/%s", dir, tok[0]);
    if (len < 0 || (size_t)len >= sizeof e->path)
        return hal_errf(-ENAMETOOLONG, err, n, "%s:%u: path of '%.60s' longer than %d bytes", ip,
                       lineno, tok[0], HAL_REPLAY_PATH_MAX - 1);
    if (!strcmp(tok[1], "on"))
        e->light_on = 1;
    else if (strcmp(tok[1], "off"))
        return hal_errf(-EINVAL, err, n, "%s:%u: light '%.20s', expected on or off", ip, lineno,
                       tok[1]);
    int from_file = !strcmp(tok[2], "file");
    if (!from_file && rp_parse_u32(tok[2], PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX, &e->exposure_us))
        return hal_errf(-EINVAL, err, n, "%s:%u: exposure '%.20s', expected whole microseconds "
                       STR(PC_EXPOSURE_US_MIN) " to " STR(PC_EXPOSURE_US_MAX) " or 'file'",
                       ip, lineno, tok[2]);
    if (nt == 4) {
        char *end;
        e->gain = strtod(tok[3], &end);
        if (end == tok[3] || *end ||
            !(e->gain >= PC_ANALOGUE_GAIN_MIN && e->gain <= PC_ANALOGUE_GAIN_MAX))
            return hal_errf(-EINVAL, err, n, "%s:%u: gain '%.20s', expected a number "
                           STR(PC_ANALOGUE_GAIN_MIN) " to " STR(PC_ANALOGUE_GAIN_MAX), ip,
                           lineno, tok[3]);
        e->gain_given = 1;
    }
    char msg[512];
    int rc = sniff(e->path, &e->kind, msg, sizeof msg);
    struct rp_image img;
    if (!rc)
        rc = read_frame(e, NULL, 0, &img, msg, sizeof msg);
    if (rc)
        return hal_errf(rc, err, n, "%s:%u: %s", ip, lineno, msg);
    if (from_file) {
        if (!img.has_exposure)
            return hal_errf(-EINVAL, err, n, "%s:%u: exposure 'file' but the %s file %s states "
                           "none, expected a number of microseconds", ip, lineno,
                           kind_name[e->kind], e->path);
        e->exposure_us = img.exposure_us;
    }
    if (!e->gain_given)
        e->gain = img.has_gain ? img.gain : 1.0;
    if (rs.n == 0) {
        rs.width = img.width;
        rs.height = img.height;
        rs.bit_depth = (uint32_t)ceil(log2(img.saturation_dn + 1.0));
    } else if (img.width != rs.width || img.height != rs.height) {
        return hal_errf(-EINVAL, err, n, "%s:%u: %s is %ux%u but %s is %ux%u, expected one size",
                       ip, lineno, e->path, img.width, img.height, rs.e[0].path, rs.width,
                       rs.height);
    }
    return 0;
}

static int load_index(const char *dir, char *err, size_t n)
{
    int len = snprintf(rs.index_path, sizeof rs.index_path, "%s/index.txt", dir);
    if (len < 0 || (size_t)len >= sizeof rs.index_path)
        return hal_errf(-ENAMETOOLONG, err, n, "replay: folder name '%.60s...' too long", dir);
    FILE *fp = fopen(rs.index_path, "r");
    if (!fp) {
        int e = errno;
        return hal_errf(-e, err, n, "%s: cannot open: %s, expected the index of a recording "
                       "(hal/replay/replay.h)", rs.index_path, strerror(e));
    }
    char line[INDEX_LINE_MAX];
    unsigned lineno = 0;
    int rc = 0;
    while (!rc && fgets(line, sizeof line, fp)) {
        lineno++;
        size_t l = strlen(line);
        if (l == sizeof line - 1 && line[l - 1] != '\n') {
            rc = hal_errf(-EINVAL, err, n, "%s:%u: line longer than %d bytes", rs.index_path, lineno,
                         INDEX_LINE_MAX - 2);
            break;
        }
        char *hash = strchr(line, '#');
        if (hash)
            *hash = '\0';
        char *s = line;
        while (*s == ' ' || *s == '\t' || *s == '\r' || *s == '\n')
            s++;
        if (!*s)
            continue;
        s[strcspn(s, "\n")] = '\0';
        if (!strncmp(s, "cfa", 3) && (s[3] == ' ' || s[3] == '\t')) { /* cfa ORDER */
            char *v = s + 4;
            while (*v == ' ' || *v == '\t') v++;
            v[strcspn(v, " \t\r")] = '\0';
            rs.cfa = hal_cfa_from_order(v);
            if (rs.cfa == HAL_CFA_NONE && strcmp(v, "mono")) {
                rc = hal_errf(-EINVAL, err, n, "%s:%u: cfa '%.20s', expected mono, RGGB, BGGR, GRBG "
                              "or GBRG", rs.index_path, lineno, v);
                break;
            }
            if (rs.cfa_line) {
                rc = hal_errf(-EINVAL, err, n, "%s:%u: a second cfa line (the first is line %u), "
                              "expected one", rs.index_path, lineno, rs.cfa_line);
                break;
            }
            rs.cfa_line = lineno;
            continue;
        }
        if (rs.n == HAL_REPLAY_MAX_FRAMES) {
            rc = hal_errf(-E2BIG, err, n, "%s:%u: more than %d frames", rs.index_path, lineno,
                         HAL_REPLAY_MAX_FRAMES);
            break;
        }
        rc = parse_entry(s, dir, lineno, &rs.e[rs.n], err, n);
        if (!rc)
            rs.n++;
    }
    if (!rc && ferror(fp))
        rc = hal_errf(-EIO, err, n, "%s: read error after line %u", rs.index_path, lineno);
    fclose(fp);
    if (!rc && rs.n == 0)
        rc = hal_errf(-EINVAL, err, n, "%s: no frames, expected lines FILE LIGHT EXPOSURE_US [GAIN]",
                     rs.index_path);
    return rc;
}

static int cam_fail(int rc, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int cam_fail(int rc, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(rs.last_error, sizeof rs.last_error, fmt, ap);
    va_end(ap);
    return rc;
}

static int cam_get_info(const struct hal_camera *cam, struct hal_camera_info *info)
{
    (void)cam;
    if (!rs.in_use || !info)
        return -EINVAL;
    memset(info, 0, sizeof *info);
    snprintf(info->name, sizeof info->name, "replay of %zu recorded frames", rs.n);
    info->max_width = rs.width;
    info->max_height = rs.height;
    info->bit_depth = rs.bit_depth;
    return 0;
}

static int cam_configure(const struct hal_camera *cam, uint32_t w, uint32_t h, hal_pixfmt f)
{
    (void)cam;
    if (!rs.in_use)
        return -EINVAL;
    if (f != HAL_PIXFMT_MONO16)
        return cam_fail(-EINVAL, "replay: pixel format %d asked, expected MONO16", (int)f);
    if (w != rs.width || h != rs.height)
        return cam_fail(-EINVAL, "replay: %ux%u asked, but the recording %s is %ux%u", w, h,
                        rs.index_path, rs.width, rs.height);
    rs.configured = 1;
    return 0;
}

static int cam_set_exposure(const struct hal_camera *cam, uint32_t us)
{
    (void)cam;
    if (!rs.in_use || us < PC_EXPOSURE_US_MIN || us > PC_EXPOSURE_US_MAX)
        return -EINVAL;
    rs.exposure_us = us;
    return 0;
}

static int cam_set_gain(const struct hal_camera *cam, double g)
{
    (void)cam;
    if (!rs.in_use || !(g >= PC_ANALOGUE_GAIN_MIN && g <= PC_ANALOGUE_GAIN_MAX))
        return -EINVAL;
    rs.gain = g;
    return 0;
}

static int cam_capture(const struct hal_camera *cam, void *buf, size_t buf_bytes, uint32_t timeout_ms,
                       struct hal_frame_info *info)
{
    (void)cam;
    if (!rs.in_use || !buf)
        return -EINVAL;
    if (!rs.configured)
        return cam_fail(-EINVAL, "replay: capture before configure");
    const struct rp_entry *e = &rs.e[rs.next];
    unsigned k = rs.sequence + 1u;
    if (rs.light && rs.light->api) {
        int on = 0;
        int rc = hal_light_get(rs.light, &on);
        if (rc == 0 && (on != 0) != e->light_on)
            return cam_fail(-EPROTO, "replay: capture %u is with the light %s, but %s:%u recorded "
                            "it %s", k, on ? "on" : "off", rs.index_path, e->line,
                            e->light_on ? "on" : "off");
    }
    if (fabs((double)e->exposure_us - (double)rs.exposure_us) > 0.01 * e->exposure_us)
        return cam_fail(-EPROTO, "replay: capture %u asks exposure %u us, but %s:%u recorded %u us",
                        k, rs.exposure_us, rs.index_path, e->line, e->exposure_us);
    if (timeout_ms && (uint64_t)e->exposure_us > (uint64_t)timeout_ms * 1000u)
        return cam_fail(-ETIMEDOUT, "replay: %s:%u has exposure %u us, longer than the %u ms "
                        "timeout", rs.index_path, e->line, e->exposure_us, timeout_ms);
    struct rp_image img;
    char msg[512];
    int rc = read_frame(e, buf, buf_bytes / sizeof(uint16_t), &img, msg, sizeof msg);
    if (rc)
        return cam_fail(rc, "replay: %s", msg);
    if (img.width != rs.width || img.height != rs.height)
        return cam_fail(-EPROTO, "replay: %s is now %ux%u, it was %ux%u at init", e->path,
                        img.width, img.height, rs.width, rs.height);
    if (info) {
        memset(info, 0, sizeof *info);
        info->timestamp_ns = rs.t_ns;
        info->sequence = rs.sequence;
        info->width = rs.width;
        info->height = rs.height;
        info->stride = rs.width;
        info->format = HAL_PIXFMT_MONO16;
        info->exposure_us = e->exposure_us;
        info->analogue_gain = e->gain;
        info->saturation_dn = img.saturation_dn;
        info->black_level_dn = img.black_level_dn;
        /* the index's cfa line wins (PGM and PNG frames cannot say), else a raw file's pattern */
        info->cfa = rs.cfa_line ? rs.cfa : img.cfa;
    }
    rs.t_ns += (uint64_t)e->exposure_us * 1000u;
    rs.sequence++;
    rs.next = (rs.next + 1u) % rs.n;
    rs.last_error[0] = '\0';
    return 0;
}

static void cam_close(const struct hal_camera *cam)
{
    (void)cam;
    if (!rs.in_use)
        return;
    rp_png_arena_free();
    rp_raw_free();
    rs.in_use = 0;
}

static const struct hal_camera_api replay_camera_api = {
    .get_info = cam_get_info,
    .configure = cam_configure,
    .set_exposure_us = cam_set_exposure,
    .set_gain = cam_set_gain,
    .capture = cam_capture,
    .close = cam_close,
};

int hal_replay_camera_init(struct hal_camera *cam, const struct hal_replay_config *cfg, char *err,
                           size_t err_len)
{
    if (!cam || !cfg || !cfg->dir || !cfg->dir[0])
        return hal_errf(-EINVAL, err, err_len, "replay: no folder, expected camera_id = FOLDER");
    if (rs.in_use)
        return hal_errf(-EBUSY, err, err_len, "replay: a recording is already open in this process");
    memset(&rs, 0, sizeof rs);
    int rc = rp_png_arena_init();
    if (rc)
        return hal_errf(rc, err, err_len, "replay: no memory for the PNG reader");
    rc = rp_raw_init(err, err_len);
    if (!rc)
        rc = load_index(cfg->dir, err, err_len);
    if (rc) {
        rp_png_arena_free();
        rp_raw_free();
        return rc;
    }
    rs.light = cfg->light;
    rs.exposure_us = rs.e[0].exposure_us;
    rs.gain = 1.0;
    rs.in_use = 1;
    cam->name = "replay";
    cam->api = &replay_camera_api;
    cam->data = &rs;
    return 0;
}

int hal_replay_camera_recording(const struct hal_camera *cam, uint32_t *width, uint32_t *height,
                                size_t *frames, const char **first_path)
{
    if (!cam || cam->data != &rs || !rs.in_use)
        return -EINVAL;
    if (width)
        *width = rs.width;
    if (height)
        *height = rs.height;
    if (frames)
        *frames = rs.n;
    if (first_path)
        *first_path = rs.e[0].path;
    return 0;
}

const char *hal_replay_camera_last_error(const struct hal_camera *cam)
{
    (void)cam;
    return rs.last_error;
}
