/* Image writers for tests, independent of the readers under test: 16-bit PNG through libpng's
 * writer and a minimal DNG (TIFF, uncompressed 16-bit CFA) byte by byte. Static functions: a
 * suite includes this header once, after cmocka.h (they assert). */
#ifndef IMAGE_WRITERS_H
#define IMAGE_WRITERS_H

#include <png.h>
#include <stdint.h>
#include <stdio.h>

struct png_spec {
    int depth, color, interlace, sbit; /* sbit 0: no sBIT chunk */
    const char *exposure_us;           /* tEXt exposure_us, NULL: none */
};

static int png_body(png_structp png, png_infop info, FILE *fp, const uint16_t *px, uint32_t w,
                    uint32_t h, const struct png_spec *sp, uint8_t *row)
{
    if (setjmp(png_jmpbuf(png)))
        return -1;
    png_init_io(png, fp);
    png_set_compression_level(png, 1);
    png_set_IHDR(png, info, w, h, sp->depth, sp->color, sp->interlace, PNG_COMPRESSION_TYPE_DEFAULT,
                 PNG_FILTER_TYPE_DEFAULT);
    if (sp->sbit) {
        png_color_8 sig = {0};
        sig.gray = (png_byte)sp->sbit;
        sig.red = sig.green = sig.blue = (png_byte)sp->sbit;
        png_set_sBIT(png, info, &sig);
    }
    png_text t = {0};
    if (sp->exposure_us) {
        t.compression = PNG_TEXT_COMPRESSION_NONE;
        t.key = "exposure_us";
        t.text = (char *)sp->exposure_us;
        png_set_text(png, info, &t, 1);
    }
    png_write_info(png, info);
    int channels = sp->color == PNG_COLOR_TYPE_RGB ? 3 : 1, bytes = sp->depth / 8;
    int passes = sp->interlace ? png_set_interlace_handling(png) : 1;
    for (int pass = 0; pass < passes; pass++)
        for (uint32_t y = 0; y < h; y++) {
            for (uint32_t x = 0; x < w; x++)
                for (int c = 0; c < channels; c++) {
                    uint16_t v = px[(size_t)y * w + x];
                    uint8_t *o = row + ((size_t)x * channels + c) * bytes;
                    if (bytes == 2) {
                        o[0] = (uint8_t)(v >> 8);
                        o[1] = (uint8_t)v;
                    } else {
                        o[0] = (uint8_t)v;
                    }
                }
            png_write_row(png, row);
        }
    png_write_end(png, NULL);
    return 0;
}

static void write_png(const char *path, const uint16_t *px, uint32_t w, uint32_t h,
                      const struct png_spec *sp)
{
    static uint8_t row[2028 * 6];
    assert_true(w <= 2028);
    FILE *fp = fopen(path, "wb");
    assert_non_null(fp);
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png_create_info_struct(png);
    assert_non_null(info);
    int rc = png_body(png, info, fp, px, w, h, sp, row);
    png_destroy_write_struct(&png, &info);
    fclose(fp);
    assert_int_equal(rc, 0);
}

struct tiff_tag {
    uint16_t tag, type;
    uint32_t count;
    const void *data; /* count values of the type's size, little-endian host order */
};

static void put16(FILE *fp, uint32_t v) { fputc((int)(v & 0xff), fp); fputc((int)(v >> 8 & 0xff), fp); }
static void put32(FILE *fp, uint32_t v) { put16(fp, v & 0xffff); put16(fp, v >> 16); }

static size_t type_size(uint16_t type)
{
    switch (type) {
    case 1: case 2: return 1;  /* BYTE, ASCII */
    case 3: return 2;          /* SHORT */
    case 4: return 4;          /* LONG */
    default: return 8;         /* RATIONAL, SRATIONAL */
    }
}

static void put_values(FILE *fp, const struct tiff_tag *t)
{
    for (uint32_t i = 0; i < t->count; i++) {
        switch (type_size(t->type)) {
        case 1: fputc(((const uint8_t *)t->data)[i], fp); break;
        case 2: put16(fp, ((const uint16_t *)t->data)[i]); break;
        case 4: put32(fp, ((const uint32_t *)t->data)[i]); break;
        default:
            put32(fp, ((const uint32_t *)t->data)[2 * i]);
            put32(fp, ((const uint32_t *)t->data)[2 * i + 1]);
        }
    }
}

/* One IFD at offset 8, values that do not fit in 4 bytes after it, then the raster. Tags must
 * come sorted; the strip offset (tag 273) is filled in here. */
/* The CFA pattern write_dng writes (TIFF/EP: 0 red, 1 green, 2 blue, row by row): RGGB. */
static uint8_t dng_cfa_pattern[4] = {0, 1, 1, 2};
/* 1: a monochrome sensor's DNG instead (LinearRaw, one sample per pixel, no CFA pattern). */
static int dng_mono;

static void write_dng(const char *path, const uint16_t *px, uint32_t w, uint32_t h,
                      uint32_t exposure_den, uint16_t black, uint16_t white)
{
    static const uint16_t one16[] = {1}, bps[] = {16}, cfa_photo[] = {32803}, cfa_dim[] = {2, 2};
    static const uint16_t linear_photo[] = {34892};
    static const uint8_t dng_ver[] = {1, 4, 0, 0};
    const uint8_t *cfa = dng_cfa_pattern;
    static const int32_t identity[18] = {1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 1, 1};
    uint32_t zero32[] = {0}, width[] = {w}, height[] = {h}, strip[] = {0}, bytes[] = {w * h * 2u};
    uint32_t exposure[] = {1, exposure_den};
    uint16_t black_v[] = {black}, white_v[] = {white};
    struct tiff_tag tags[] = {
        {254, 4, 1, zero32},       {256, 4, 1, width},        {257, 4, 1, height},
        {258, 3, 1, bps},          {259, 3, 1, one16},        {262, 3, 1, cfa_photo},
        {271, 2, 9, "Phasecam"},   {272, 2, 9, "Test DNG"},   {273, 4, 1, strip},
        {277, 3, 1, one16},        {278, 4, 1, height},       {279, 4, 1, bytes},
        {284, 3, 1, one16},        {33421, 3, 2, cfa_dim},    {33422, 1, 4, cfa},
        {33434, 5, 1, exposure},   {50706, 1, 4, dng_ver},    {50708, 2, 18, "Phasecam Test DNG"},
        {50714, 3, 1, black_v},    {50717, 3, 1, white_v},    {50721, 10, 9, identity},
    };
    size_t n = sizeof tags / sizeof tags[0];
    if (dng_mono) { /* LinearRaw, and the two CFA tags left out */
        size_t k = 0;
        for (size_t i = 0; i < n; i++) {
            if (tags[i].tag == 33421 || tags[i].tag == 33422) continue;
            tags[k] = tags[i];
            if (tags[k].tag == 262) tags[k].data = linear_photo;
            k++;
        }
        n = k;
    }
    uint32_t data_at = 8u + 2u + (uint32_t)n * 12u + 4u, extra = 0;
    for (size_t i = 0; i < n; i++) {
        size_t len = type_size(tags[i].type) * tags[i].count;
        if (len > 4)
            extra += (uint32_t)((len + 1u) & ~(size_t)1u);
    }
    strip[0] = data_at + extra;
    FILE *fp = fopen(path, "wb");
    assert_non_null(fp);
    fputs("II", fp);
    put16(fp, 42);
    put32(fp, 8);
    put16(fp, (uint32_t)n);
    uint32_t at = data_at;
    for (size_t i = 0; i < n; i++) {
        size_t len = type_size(tags[i].type) * tags[i].count;
        put16(fp, tags[i].tag);
        put16(fp, tags[i].type);
        put32(fp, tags[i].count);
        if (len > 4) {
            put32(fp, at);
            at += (uint32_t)((len + 1u) & ~(size_t)1u);
        } else {
            put_values(fp, &tags[i]);
            for (size_t k = len; k < 4; k++)
                fputc(0, fp);
        }
    }
    put32(fp, 0); /* no next IFD */
    for (size_t i = 0; i < n; i++) {
        size_t len = type_size(tags[i].type) * tags[i].count;
        if (len > 4) {
            put_values(fp, &tags[i]);
            if (len & 1u)
                fputc(0, fp);
        }
    }
    assert_int_equal(ftell(fp), (long)strip[0]);
    for (size_t i = 0; i < (size_t)w * h; i++)
        put16(fp, px[i]);
    fclose(fp);
}

#endif
