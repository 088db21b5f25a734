/* Binary PGM read and write (Netpbm "pgm" format, P5 only). */
#include "pgm.h"

#include <errno.h>
#include <string.h>
#include <sys/stat.h>
#include "atomic_file.h"

static int is_ws(int c)
{
    return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f';
}

/* Skips whitespace and comments; returns how many bytes, or -1 at end of file. */
static long skip_separators(FILE *fp)
{
    long n = 0;
    for (;;) {
        int c = getc(fp);
        if (c == EOF)
            return -1;
        if (c == '#') {
            do {
                c = getc(fp);
                n++;
            } while (c != EOF && c != '\n' && c != '\r');
            if (c == EOF)
                return -1;
        } else if (!is_ws(c)) {
            ungetc(c, fp);
            return n;
        }
        n++;
    }
}

/* One header number after at least one separator. what: "width", "height", "maxval". */
static int read_number(FILE *fp, const char *name, const char *what, const char *after,
                       uint32_t *out, char *err, size_t err_len)
{
    long sep = skip_separators(fp);
    if (sep < 0)
        return fw_errf(-EINVAL, err, err_len,
                       "%s: truncated header: the file ends before the %s, expected "
                       "\"P5 width height maxval\"", name, what);
    if (sep == 0)
        return fw_errf(-EINVAL, err, err_len,
                       "%s: header has no whitespace between the %s and the %s", name, after, what);
    uint32_t v = 0;
    int digits = 0, c;
    while ((c = getc(fp)) >= '0' && c <= '9') {
        if (++digits > 9)
            return fw_errf(-EINVAL, err, err_len, "%s: %s has more than 9 digits, expected at most %u",
                           name, what, strcmp(what, "maxval") ? FW_PGM_MAX_SIDE : FW_PGM_MAX_MAXVAL);
        v = v * 10 + (uint32_t)(c - '0');
    }
    if (digits == 0) {
        if (c == EOF)
            return fw_errf(-EINVAL, err, err_len, "%s: truncated header: the file ends before the %s",
                           name, what);
        return fw_errf(-EINVAL, err, err_len, "%s: %s starts with byte 0x%02x, expected a decimal number",
                       name, what, (unsigned)c);
    }
    if (c != EOF)
        ungetc(c, fp);
    *out = v;
    return 0;
}

int fw_pgm_read_header(FILE *fp, const char *name, struct fw_pgm_info *info, char *err,
                       size_t err_len)
{
    int m0 = getc(fp), m1 = getc(fp);
    if (m0 == EOF || m1 == EOF)
        return fw_errf(-EINVAL, err, err_len,
                       "%s: truncated header: %s bytes, expected at least the magic \"P5\"", name,
                       m0 == EOF ? "0" : "1");
    if (m0 != 'P' || m1 != '5') {
        const char *hint = (m0 == 'P' && m1 == '2') ? " (P2 is plain-text PGM)"
                           : (m0 == 'P' && (m1 == '6' || m1 == '3')) ? " (that is a colour PPM)"
                                                                    : "";
        return fw_errf(-EINVAL, err, err_len,
                       "%s: bad magic 0x%02x 0x%02x%s, expected \"P5\" (binary PGM)", name,
                       (unsigned)m0, (unsigned)m1, hint);
    }
    uint32_t w, h, maxval;
    int rc;
    if ((rc = read_number(fp, name, "width", "magic", &w, err, err_len)) ||
        (rc = read_number(fp, name, "height", "width", &h, err, err_len)) ||
        (rc = read_number(fp, name, "maxval", "height", &maxval, err, err_len)))
        return rc;
    if (w == 0 || h == 0 || w > FW_PGM_MAX_SIDE || h > FW_PGM_MAX_SIDE)
        return fw_errf(-EINVAL, err, err_len, "%s: size %ux%u, expected width and height 1 to %u",
                       name, w, h, FW_PGM_MAX_SIDE);
    if (maxval == 0 || maxval > FW_PGM_MAX_MAXVAL)
        return fw_errf(-EINVAL, err, err_len, "%s: maxval %u, expected 1 to %u", name, maxval,
                       FW_PGM_MAX_MAXVAL);
    int c = getc(fp);
    if (c == EOF)
        return fw_errf(-EINVAL, err, err_len,
                       "%s: truncated: expected one whitespace byte and %llu bytes of raster after "
                       "the maxval, found 0", name,
                       (unsigned long long)w * h * (maxval < 256 ? 1 : 2));
    if (!is_ws(c))
        return fw_errf(-EINVAL, err, err_len,
                       "%s: byte 0x%02x after the maxval, expected exactly one whitespace byte "
                       "(no comment may follow the maxval)", name, (unsigned)c);
    long pos = ftell(fp);
    info->width = w;
    info->height = h;
    info->maxval = maxval;
    info->bytes_per_sample = maxval < 256 ? 1 : 2;
    info->header_bytes = pos < 0 ? 0 : (uint64_t)pos;
    return 0;
}

int fw_pgm_read_stream(FILE *fp, const char *name, uint16_t *buf, size_t cap_samples,
                       struct fw_pgm_info *info, char *err, size_t err_len)
{
    int rc = fw_pgm_read_header(fp, name, info, err, err_len);
    if (rc)
        return rc;
    size_t n = (size_t)info->width * info->height;
    if (n > cap_samples)
        return fw_errf(-E2BIG, err, err_len,
                       "%s: %ux%u is %zu samples, expected at most %zu (the frame buffer's size)",
                       name, info->width, info->height, n, cap_samples);
    size_t bps = info->bytes_per_sample, want = n * bps;
    uint8_t *bytes = (uint8_t *)buf;
    size_t got = fread(bytes, 1, want, fp);
    if (got != want) {
        if (ferror(fp))
            return fw_errf(-EIO, err, err_len, "%s: read error after %zu bytes of raster", name, got);
        return fw_errf(-EINVAL, err, err_len,
                       "%s: truncated: expected %zu bytes of raster (%ux%u, %zu byte%s per sample), "
                       "found %zu", name, want, info->width, info->height, bps, bps == 1 ? "" : "s",
                       got);
    }
    uint64_t extra = 0;
    uint8_t sink[4096];
    size_t k;
    while ((k = fread(sink, 1, sizeof sink, fp)) > 0)
        extra += k;
    if (extra)
        return fw_errf(-EINVAL, err, err_len,
                       "%s: %llu bytes after the %ux%u raster, expected the file to end there "
                       "(one image per file; is the size or maxval in the header right?)",
                       name, (unsigned long long)extra, info->width, info->height);
    /* bytes to host uint16 in place: 16-bit from the front, 8-bit from the back */
    if (bps == 2) {
        for (size_t i = 0; i < n; i++)
            buf[i] = (uint16_t)(((unsigned)bytes[2 * i] << 8) | bytes[2 * i + 1]);
    } else {
        for (size_t i = n; i-- > 0;)
            buf[i] = bytes[i];
    }
    for (size_t i = 0; i < n; i++)
        if (buf[i] > info->maxval)
            return fw_errf(-EINVAL, err, err_len, "%s: sample (%zu, %zu) is %u, above maxval %u",
                           name, i % info->width, i / info->width, buf[i], info->maxval);
    return 0;
}

int fw_pgm_read(const char *path, uint16_t *buf, size_t cap_samples, struct fw_pgm_info *info,
                char *err, size_t err_len)
{
    FILE *fp = fopen(path, "rb");
    if (!fp) {
        int e = errno;
        return fw_errf(-e, err, err_len, "cannot open %s: %s", path, strerror(e));
    }
    struct stat st;
    if (fstat(fileno(fp), &st) == 0 && S_ISDIR(st.st_mode)) {
        fclose(fp);
        return fw_errf(-EISDIR, err, err_len, "%s is a directory, expected a PGM file", path);
    }
    int rc = fw_pgm_read_stream(fp, path, buf, cap_samples, info, err, err_len);
    fclose(fp);
    return rc;
}

struct pgm_out {
    const uint16_t *buf;
    uint32_t width, height, stride, maxval;
    const char *comment;
};

static int pgm_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    const struct pgm_out *o = ctx;
    (void)err;
    (void)err_len;
    fputs("P5\n", fp);
    if (o->comment) {
        fputs("# ", fp);
        for (const char *c = o->comment; *c; c++)
            fputc((*c == '\n' || *c == '\r') ? ' ' : *c, fp);
        fputc('\n', fp);
    }
    fprintf(fp, "%u %u\n%u\n", o->width, o->height, o->maxval);
    uint8_t chunk[8192];
    size_t used = 0, bps = o->maxval < 256 ? 1 : 2;
    for (uint32_t y = 0; y < o->height; y++) {
        const uint16_t *row = o->buf + (size_t)y * o->stride;
        for (uint32_t x = 0; x < o->width; x++) {
            if (used + bps > sizeof chunk) {
                fwrite(chunk, 1, used, fp);
                used = 0;
            }
            if (bps == 2)
                chunk[used++] = (uint8_t)(row[x] >> 8);
            chunk[used++] = (uint8_t)(row[x] & 0xff);
        }
    }
    fwrite(chunk, 1, used, fp);
    return 0;
}

int fw_pgm_write(const char *path, const uint16_t *buf, uint32_t width, uint32_t height,
                 uint32_t stride, uint32_t maxval, const char *comment, char *err, size_t err_len)
{
    if (width == 0 || height == 0 || width > FW_PGM_MAX_SIDE || height > FW_PGM_MAX_SIDE)
        return fw_errf(-EINVAL, err, err_len, "%s: size %ux%u, expected width and height 1 to %u",
                       path, width, height, FW_PGM_MAX_SIDE);
    if (maxval == 0 || maxval > FW_PGM_MAX_MAXVAL)
        return fw_errf(-EINVAL, err, err_len, "%s: maxval %u, expected 1 to %u", path, maxval,
                       FW_PGM_MAX_MAXVAL);
    if (stride < width)
        return fw_errf(-EINVAL, err, err_len, "%s: stride %u below width %u", path, stride, width);
    /* check first, so a bad sample never leaves a half-written temporary behind */
    for (uint32_t y = 0; y < height; y++)
        for (uint32_t x = 0; x < width; x++)
            if (buf[(size_t)y * stride + x] > maxval)
                return fw_errf(-EINVAL, err, err_len, "%s: sample (%u, %u) is %u, above maxval %u",
                               path, x, y, buf[(size_t)y * stride + x], maxval);
    struct pgm_out o = {buf, width, height, stride, maxval, comment};
    return fw_atomic_write_file(path, pgm_writer, &o, err, err_len);
}

int fw_pgm_same_shape(const char *a_name, const struct fw_pgm_info *a, const char *b_name,
                      const struct fw_pgm_info *b, char *err, size_t err_len)
{
    if (a->width == b->width && a->height == b->height && a->maxval == b->maxval)
        return 0;
    return fw_errf(-EINVAL, err, err_len, "%s is %ux%u maxval %u but %s is %ux%u maxval %u", a_name,
                   a->width, a->height, a->maxval, b_name, b->width, b->height, b->maxval);
}
