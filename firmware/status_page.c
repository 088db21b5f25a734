/* serve --http's page (status_page.h). */
#include "status_page.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>
#include "fw_util.h"
#include "report.h"
#include "result_set.h"

#define PAGE_MAX (768u * 1024u)

/* the server's one thread builds one page at a time */
static char page[PAGE_MAX];
static size_t page_len;
static int page_full;
static pc_result shown[PC_MAX_CHANNELS]; /* mono: [0]; a colour result's channels */

static void put(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static void put(const char *fmt, ...)
{
    if (page_full)
        return;
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(page + page_len, PAGE_MAX - page_len, fmt, ap);
    va_end(ap);
    if (n < 0 || (size_t)n >= PAGE_MAX - page_len)
        page_full = 1;
    else
        page_len += (size_t)n;
}

/* Text into HTML: & < > " escaped, bytes outside printable ASCII as '?'. */
static void put_text(const char *s)
{
    for (; s && *s; s++) {
        unsigned char c = (unsigned char)*s;
        switch (c) {
        case '&': put("&amp;"); break;
        case '<': put("&lt;"); break;
        case '>': put("&gt;"); break;
        case '"': put("&quot;"); break;
        default: put("%c", c >= 0x20 && c < 0x7F ? c : '?');
        }
    }
}

static void put_num(double v, const char *fmt)
{
    if (isfinite(v))
        put(fmt, v);
    else
        put("&ndash;");
}

static const char *const set_files[] = {"result.svg", "result.csv", "result.json",
                                        "result.tabphase.xml", "result_beta.csv", "result.state"};
static const char *const set_types[] = {"image/svg+xml", "text/csv; charset=utf-8",
                                        "application/json", "application/xml",
                                        "text/csv; charset=utf-8", "text/plain; charset=utf-8"};
#define N_SET_FILES (sizeof set_files / sizeof set_files[0])

static const char *named(const struct mb_named *t, size_t n, uint16_t code)
{
    for (size_t i = 0; i < n; i++)
        if (t[i].code == code)
            return t[i].name;
    return "?";
}

/* ---- the history: the newest sets in out_dir ---- */
struct set_entry {
    uint64_t seq;
    char id[FW_SET_ID_MAX];
};
static struct set_entry sets[FW_STATUS_HISTORY];

static unsigned newest_sets(const char *dir)
{
    unsigned n = 0;
    DIR *d = dir ? opendir(dir) : NULL;
    if (!d)
        return 0;
    struct dirent *e;
    while ((e = readdir(d))) {
        uint64_t seq;
        if (strlen(e->d_name) >= FW_SET_ID_MAX || fw_set_id_parse(e->d_name, &seq))
            continue;
        /* insertion into the list, newest first; the oldest falls off the end */
        unsigned at = n;
        while (at > 0 && sets[at - 1].seq < seq)
            at--;
        if (at >= FW_STATUS_HISTORY)
            continue;
        unsigned last = n < FW_STATUS_HISTORY ? n : FW_STATUS_HISTORY - 1;
        memmove(&sets[at + 1], &sets[at], (last - at) * sizeof sets[0]);
        sets[at].seq = seq;
        snprintf(sets[at].id, sizeof sets[at].id, "%s", e->d_name);
        if (n < FW_STATUS_HISTORY)
            n++;
    }
    closedir(d);
    return n;
}

static int set_has(const char *dir, const char *id, const char *file)
{
    char p[1024];
    struct stat st;
    return snprintf(p, sizeof p, "%s/%s/%s", dir, id, file) < (int)sizeof p &&
           stat(p, &st) == 0 && S_ISREG(st.st_mode);
}

/* ---- the page ---- */
/* A row of a name/value table, open for its value. */
static void put_row(const char *name)
{
    put("<tr><th>");
    put_text(name);
    put("</th><td>");
}

/* One value of a row, per channel. */
typedef void (*cell_fn)(const pc_result *r);

static void cell_g(const pc_result *r)
{
    if (r->fit.ok) {
        put_num(r->fit.g, "%.4f");
        put(" &plusmn; ");
        put_num(r->fit.g_err, "%.4f");
        put(", reduced chi-square ");
        put_num(r->fit.chi2_red, "%.3g");
    } else {
        put("the fit failed");
    }
}

static void cell_st(const pc_result *r)
{
    if (r->st_measured) {
        put_num(r->st_per_mm, "%.4g");
        put(" &plusmn; ");
        put_num(r->st_err_per_mm, "%.2g");
        put(" /mm");
    } else {
        put("not measured (no reference)");
    }
}

static void cell_ss(const pc_result *r)
{
    if (r->absolute_ok) {
        put_num(r->ss_per_mm, "%.4g");
        put(" &plusmn; ");
        put_num(r->ss_err_per_mm, "%.2g");
        put(" /mm");
    } else {
        put("not measured (no unsaturated direct spot against a reference)");
    }
}

static void cell_transmission(const pc_result *r)
{
    if (r->st_measured) {
        put_num(r->transmission, "%.4f");
        put(" &plusmn; ");
        put_num(r->transmission_err, "%.2g");
    } else {
        put("not measured");
    }
}

static void cell_tau(const pc_result *r)
{
    if (r->absolute_ok)
        put_num(r->tau_s, "%.3g");
    else
        put("not measured");
}

static void cell_bins(const pc_result *r) { put("%u valid of %u", r->n_valid, r->bins); }

static void cell_flags(const pc_result *r)
{
    char flags[512];
    fw_flag_list(flags, sizeof flags, r->global_flags, 1);
    put_text(flags[0] ? flags : "none");
}

/* A row named name with one cell per channel (mono: one). */
static void put_cells(const char *name, const pc_result *r, uint32_t n, cell_fn cell)
{
    put_row(name);
    for (uint32_t ch = 0; ch < n; ch++) {
        if (ch) put("</td><td>");
        cell(&r[ch]);
    }
    put("</td></tr>\n");
}

static uint32_t channels_of(const struct fw_status_view *v)
{
    return v->channels > 1 && v->channels <= PC_MAX_CHANNELS ? v->channels : 1;
}

static const char *channel_of(const struct fw_status_view *v, uint32_t ch)
{
    return pc_channel_name(v->channel[ch] < PC_MAX_CHANNELS ? v->channel[ch] : ch);
}

/* r: channels_of(v) results (a colour result: a column per channel) */
static void put_result(const struct fw_status_view *v, const pc_result *r)
{
    put("<h2>Last result</h2>\n");
    if (!v->have_result) {
        put("<p>No result yet.</p>\n");
        return;
    }
    const uint32_t n = channels_of(v);
    put("<table class=\"kv\">\n");
    put_row("result_seq");
    put("%llu</td></tr>\n", (unsigned long long)v->result_seq);
    if (n > 1) {
        put_row("channel");
        for (uint32_t ch = 0; ch < n; ch++) put("%s<b>%s</b>", ch ? "</td><td>" : "", channel_of(v, ch));
        put("</td></tr>\n");
    }
    put_cells("g (HG)", r, n, cell_g);
    put_cells("st (extinction)", r, n, cell_st);
    put_cells("ss (scattering)", r, n, cell_ss);
    put_cells("transmission", r, n, cell_transmission);
    put_cells("tau_s (ss Z)", r, n, cell_tau);
    put_row("beam centre");
    if (r->center.found) {
        put_num(r->center.x_px, "%.1f");
        put(", ");
        put_num(r->center.y_px, "%.1f");
        put(" px");
    } else {
        put("not found");
    }
    put("</td></tr>\n");
    put_cells("bins", r, n, cell_bins);
    put_cells("flags", r, n, cell_flags);
    put_row("duration");
    put("%u ms%s</td></tr>\n</table>\n", v->duration_ms,
        v->reference_used ? ", against the clear-water reference" : ", without a reference");
}

/* channel: NULL for mono, else the channel's name */
static void put_bins(const pc_result *r, const char *channel)
{
    if (channel)
        put("<details><summary>Per-bin table, channel %s (%u bins)</summary>\n"
            "<table class=\"grid\">\n", channel, r->bins);
    else
        put("<details><summary>Per-bin table (%u bins)</summary>\n<table class=\"grid\">\n",
            r->bins);
    put("<tr><th>bin</th><th>theta_deg</th><th>p</th><th>p_err</th><th>flags</th>"
        "<th>valid</th></tr>\n");
    for (uint32_t i = 0; i < r->bins && i < PC_MAX_BINS; i++) {
        put("<tr><td>%u</td><td>", i);
        put_num(r->theta_deg[i], "%.3f");
        put("</td><td>");
        put_num(r->p[i], "%.5g");
        put("</td><td>");
        put_num(hypot(r->p_err[i], r->p_sys_ms[i]), "%.2g");
        put("</td><td>%u</td><td>%s</td></tr>\n", r->flags[i], r->valid[i] ? "yes" : "no");
    }
    put("</table></details>\n");
}

static void put_history(const struct fw_status_page *pg, unsigned n)
{
    put("<h2>History</h2>\n");
    if (!pg->out_dir) {
        put("<p>serve runs without --out: no result sets are written.</p>\n");
        return;
    }
    if (n == 0) {
        put("<p>No result set in ");
        put_text(pg->out_dir);
        put(" yet.</p>\n");
        return;
    }
    put("<p>The newest %u result sets in ", n);
    put_text(pg->out_dir);
    put(":</p>\n<table class=\"grid\">\n<tr><th>set</th><th>files</th></tr>\n");
    for (unsigned i = 0; i < n; i++) {
        put("<tr><td>");
        put_text(sets[i].id);
        put("</td><td>");
        for (size_t f = 0; f < N_SET_FILES; f++)
            if (set_has(pg->out_dir, sets[i].id, set_files[f])) {
                put("<a href=\"/sets/");
                put_text(sets[i].id);
                put("/%s\">%s</a> ", set_files[f], set_files[f]);
            }
        put("</td></tr>\n");
    }
    put("</table>\n");
}

static void put_registers(void)
{
    put("<details><summary>Modbus register map (map version %u)</summary>\n<table class=\"grid\">\n"
        "<tr><th>table</th><th>address</th><th>reference</th><th>count</th><th>name</th>"
        "<th>type</th><th>access</th><th>unit</th><th>description</th></tr>\n", MB_MAP_VERSION);
    for (size_t i = 0; i < MB_R_COUNT; i++) {
        const struct mb_reg *r = &mb_regs[i];
        put("<tr><td>%s</td><td>%u</td><td>%u</td><td>%u</td><td>", mb_table_name(r->table),
            (unsigned)r->address, (unsigned)mb_reference(r->table, r->address), mb_reg_span(r));
        put_text(r->name);
        put("</td><td>%s%s", mb_type_name(r->type), r->elements > 1 ? "[]" : "");
        put("</td><td>%s</td><td>", r->access == MB_RW ? "rw" : "r");
        put_text(r->unit);
        put("</td><td>");
        put_text(r->description);
        put("</td></tr>\n");
    }
    put("</table></details>\n");
}

static void build_page(const struct fw_status_page *pg)
{
    struct fw_status_view v;
    memset(&v, 0, sizeof v);
    pg->snapshot(pg->ctx, &v, shown);
    unsigned n = newest_sets(pg->out_dir);
    page_len = 0;
    page_full = 0;
    char now[32];
    time_t t = time(NULL);
    struct tm tm;
    strftime(now, sizeof now, "%Y-%m-%d %H:%M:%S UTC", gmtime_r(&t, &tm));
    put("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n"
        "<meta http-equiv=\"refresh\" content=\"5\">\n<title>phasecam: ");
    put_text(pg->board_name);
    put("</title>\n<style>\nbody{font-family:sans-serif;margin:1.5em;max-width:70em}\n"
        "table{border-collapse:collapse}th,td{padding:.2em .6em;text-align:left;"
        "vertical-align:top}\n.grid td,.grid th{border:1px solid #bbb;font-size:90%%}\n"
        ".kv th{color:#444}\n.state{font-size:130%%;font-weight:bold}\n.fault{color:#b00}\n"
        "img{max-width:100%%;border:1px solid #ccc}\n</style></head><body>\n<h1>phasecam: ");
    put_text(pg->board_name);
    put("</h1>\n<p class=\"state\" id=\"state\">state: %s",
        mb_states[v.state < MB_STATES ? v.state : 0].name);
    if (v.state == MB_STATE_CAPTURING || v.state == MB_STATE_PROCESSING)
        put(", %u %%", v.progress_pct);
    put("</p>\n<table class=\"kv\">\n");
    put_row("board");
    put_text(pg->board_path);
    put("</td></tr>\n");
    put_row("error_code");
    put("%u (%s)</td></tr>\n", v.error_code, named(mb_errors, mb_error_count, v.error_code));
    if (v.fault_text[0]) {
        put_row("fault_text");
        put("<span class=\"fault\">");
        put_text(v.fault_text);
        put("</span></td></tr>\n");
    }
    put_row("reference");
    put("%s</td></tr>\n", v.reference_valid ? "stored" : "none");
    put_row("Modbus writes");
    put("%s</td></tr>\n", v.read_only ? "refused (--read-only)" : "taken");
    put_row("page made");
    put("%s (refreshed every 5 s)</td></tr>\n</table>\n", now);

    put_result(&v, shown);
    if (v.have_result && n > 0 && set_has(pg->out_dir, sets[0].id, "result.svg")) {
        put("<h2>Plot</h2>\n<p><img src=\"/sets/");
        put_text(sets[0].id);
        put("/result.svg\" alt=\"p(theta) of result set ");
        put_text(sets[0].id);
        put("\"></p>\n");
    }
    for (uint32_t ch = 0; v.have_result && ch < channels_of(&v); ch++)
        put_bins(&shown[ch], channels_of(&v) > 1 ? channel_of(&v, ch) : NULL);
    put_history(pg, n);
    put_registers();
    put("</body></html>\n");
}

/* "/sets/ID/FILE": the file, or 404. */
static void set_file(const struct fw_status_page *pg, const char *path, struct http_answer *a)
{
    const char *id = path + strlen("/sets/");
    const char *slash = strchr(id, '/');
    if (!pg->out_dir || !slash || (size_t)(slash - id) >= FW_SET_ID_MAX)
        return;
    char idbuf[FW_SET_ID_MAX];
    memcpy(idbuf, id, (size_t)(slash - id));
    idbuf[slash - id] = '\0';
    uint64_t seq;
    if (fw_set_id_parse(idbuf, &seq))
        return;
    for (size_t f = 0; f < N_SET_FILES; f++) {
        if (strcmp(slash + 1, set_files[f]))
            continue;
        char p[1024];
        if (snprintf(p, sizeof p, "%s/%s/%s", pg->out_dir, idbuf, set_files[f]) >= (int)sizeof p)
            return;
        int fd = open(p, O_RDONLY | O_NOFOLLOW | O_CLOEXEC);
        struct stat st;
        if (fd < 0)
            return;
        if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
            close(fd);
            return;
        }
        a->status = 200;
        a->content_type = set_types[f];
        a->fd = fd;
        a->fd_size = (uint64_t)st.st_size;
        return;
    }
}

void fw_status_route(void *ctx, const char *path, struct http_answer *a)
{
    const struct fw_status_page *pg = ctx;
    if (!strcmp(path, "/")) {
        build_page(pg);
        if (page_full) {
            a->status = 500;
            a->body = "500: the page outgrew its buffer\n";
            a->len = strlen(a->body);
            return;
        }
        a->status = 200;
        a->content_type = "text/html; charset=utf-8";
        a->body = page;
        a->len = page_len;
    } else if (!strncmp(path, "/sets/", 6)) {
        set_file(pg, path, a);
    }
}
