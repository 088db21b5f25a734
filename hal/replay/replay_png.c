/* 16-bit (or 8-bit) greyscale PNG frames through libpng (replay_internal.h). libpng's memory
 * comes from one arena made at init and emptied before each file; its free is a no-op. */
#include "replay_internal.h"

#include <errno.h>
#include <png.h>
#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "pc_limits.h"

#define XSTR(x) #x
#define STR(x) XSTR(x)

/* Two rows of the widest image plus zlib's window and libpng's structs fit many times over. */
#define PNG_ARENA_BYTES ((size_t)1 << 20)
#define PNG_MAX_SIDE ((unsigned)PC_SENSOR_PX_MAX)
#define PNG_CHUNK_MAX ((png_alloc_size_t)64 * 1024)

static unsigned char *arena;
static size_t arena_used;

struct png_ctx {
    char msg[160];
};

int rp_png_arena_init(void)
{
    if (!arena)
        arena = malloc(PNG_ARENA_BYTES);
    return arena ? 0 : -ENOMEM;
}

void rp_png_arena_free(void)
{
    free(arena);
    arena = NULL;
}

static png_voidp arena_alloc(png_structp png, png_alloc_size_t n)
{
    (void)png;
    size_t at = (arena_used + 15u) & ~(size_t)15u;
    if (!arena || n > PNG_ARENA_BYTES - at || at > PNG_ARENA_BYTES)
        return NULL; /* libpng turns this into "out of memory" */
    arena_used = at + n;
    return arena + at;
}

static void arena_release(png_structp png, png_voidp p)
{
    (void)png;
    (void)p;
}

static void on_error(png_structp png, png_const_charp msg)
{
    struct png_ctx *c = png_get_error_ptr(png);
    snprintf(c->msg, sizeof c->msg, "%s", msg);
    png_longjmp(png, 1);
}

static void on_warning(png_structp png, png_const_charp msg)
{
    (void)png;
    (void)msg;
}

/* Everything that may call png_error; a longjmp lands in read_guarded. */
static int read_checked(png_structp png, png_infop info, const char *path, uint16_t *buf,
                        size_t cap, struct rp_image *img, char *err, size_t n)
{
    png_set_user_limits(png, PNG_MAX_SIDE, PNG_MAX_SIDE);
    png_set_chunk_malloc_max(png, PNG_CHUNK_MAX);
    png_read_info(png, info);
    png_uint_32 w, h;
    int depth, ctype, interlace;
    png_get_IHDR(png, info, &w, &h, &depth, &ctype, &interlace, NULL, NULL);
    if (ctype != PNG_COLOR_TYPE_GRAY || (depth != 8 && depth != 16))
        return hal_errf(-EINVAL, err, n, "%s: PNG colour type %d, %d bits, expected 8- or 16-bit "
                       "greyscale", path, ctype, depth);
    if (interlace != PNG_INTERLACE_NONE)
        return hal_errf(-EINVAL, err, n, "%s: interlaced PNG, expected a non-interlaced one", path);
    int bits = depth;
    png_color_8p sig = NULL;
    if (png_get_sBIT(png, info, &sig) & PNG_INFO_sBIT && sig && sig->gray >= 1 && sig->gray < depth)
        bits = sig->gray;
    png_textp text = NULL;
    int ntext = 0;
    png_get_text(png, info, &text, &ntext);
    for (int i = 0; i < ntext; i++) {
        if (!strcmp(text[i].key, "exposure_us")) {
            if (rp_parse_u32(text[i].text, PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX, &img->exposure_us))
                return hal_errf(-EINVAL, err, n, "%s: tEXt exposure_us '%.40s', expected whole "
                               "microseconds " STR(PC_EXPOSURE_US_MIN) " to "
                               STR(PC_EXPOSURE_US_MAX), path, text[i].text);
            img->has_exposure = 1;
        } else if (!strcmp(text[i].key, "analogue_gain")) {
            char *end;
            double g = strtod(text[i].text, &end);
            if (end == text[i].text || *end ||
                !(g >= PC_ANALOGUE_GAIN_MIN && g <= PC_ANALOGUE_GAIN_MAX))
                return hal_errf(-EINVAL, err, n, "%s: tEXt analogue_gain '%.40s', expected "
                               STR(PC_ANALOGUE_GAIN_MIN) " to " STR(PC_ANALOGUE_GAIN_MAX),
                               path, text[i].text);
            img->has_gain = 1;
            img->gain = g;
        }
    }
    img->width = w;
    img->height = h;
    img->saturation_dn = (double)((1u << bits) - 1u);
    if (!buf)
        return 0;
    if ((size_t)w * h > cap)
        return hal_errf(-E2BIG, err, n, "%s: %ux%u is larger than the frame buffer (%zu samples)",
                       path, (unsigned)w, (unsigned)h, cap);
    unsigned shift = (unsigned)(depth - bits);
    for (png_uint_32 y = 0; y < h; y++) {
        uint16_t *row = buf + (size_t)y * w;
        uint8_t *bytes = (uint8_t *)row;
        png_read_row(png, bytes, NULL);
        /* in place: big-endian pairs, or bytes widened from the end backwards */
        if (depth == 16)
            for (png_uint_32 x = 0; x < w; x++)
                row[x] = (uint16_t)(((unsigned)bytes[2 * x] << 8 | bytes[2 * x + 1]) >> shift);
        else
            for (png_uint_32 x = w; x-- > 0;)
                row[x] = (uint16_t)(bytes[x] >> shift);
    }
    png_read_end(png, NULL);
    return 0;
}

static int read_guarded(png_structp png, png_infop info, const char *path, uint16_t *buf,
                        size_t cap, struct rp_image *img, const struct png_ctx *ctx, char *err,
                        size_t n)
{
    if (setjmp(png_jmpbuf(png)))
        return hal_errf(-EINVAL, err, n, "%s: not a readable PNG: %s", path, ctx->msg);
    return read_checked(png, info, path, buf, cap, img, err, n);
}

int rp_png_read(const char *path, uint16_t *buf, size_t cap_samples, struct rp_image *img,
                char *err, size_t err_len)
{
    memset(img, 0, sizeof *img);
    if (!arena)
        return hal_errf(-EINVAL, err, err_len, "%s: PNG reader not initialised", path);
    FILE *fp = fopen(path, "rb");
    if (!fp) {
        int e = errno;
        return hal_errf(-e, err, err_len, "%s: cannot open: %s", path, strerror(e));
    }
    arena_used = 0;
    struct png_ctx ctx = {""};
    png_structp png = png_create_read_struct_2(PNG_LIBPNG_VER_STRING, &ctx, on_error, on_warning,
                                               NULL, arena_alloc, arena_release);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    int rc;
    if (!png || !info) {
        rc = hal_errf(-ENOMEM, err, err_len, "%s: libpng could not start", path);
    } else {
        png_init_io(png, fp);
        rc = read_guarded(png, info, path, buf, cap_samples, img, &ctx, err, err_len);
    }
    if (png)
        png_destroy_read_struct(&png, info ? &info : NULL, NULL);
    fclose(fp);
    return rc;
}
