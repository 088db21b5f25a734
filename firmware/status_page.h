/* serve --http: the instrument's read-only status page (proto/http_server.h serves it). One HTML
 * page at "/": the state, the last result's table and plot (the newest result set's SVG), the
 * history of the newest result sets with links to their files, the per-bin table and the
 * register map; no script, nothing fetched from elsewhere, refreshed by the browser every 5 s.
 * "/sets/ID/FILE": a file of a result set in --out (ID a set's folder name, FILE one of the
 * files a set holds); anything else 404. The page is built in a static buffer by the server's
 * one thread. */
#ifndef STATUS_PAGE_H
#define STATUS_PAGE_H

#include <stdint.h>
#include "http_server.h"
#include "pc.h"
#include "regmap.h"

/* What the page shows, copied under the server's lock. */
struct fw_status_view {
    enum mb_state state;
    uint16_t error_code, progress_pct;
    char fault_text[MB_FAULT_TEXT_CHARS + 1];
    int reference_valid, read_only;
    int have_result;
    uint64_t result_seq;
    uint32_t duration_ms;
    int reference_used;
    uint32_t channels;                /* 0 or 1: mono; a colour result's 2 or 3 */
    uint8_t channel[PC_MAX_CHANNELS]; /* channel k's colour (PC_CH_*), which names it */
};
/* Fills v and, when v->have_result, copies the published result into r[0] (a colour result's
 * channels into r[0] to r[v->channels - 1]; r holds PC_MAX_CHANNELS). */
typedef void (*fw_status_snapshot_fn)(void *ctx, struct fw_status_view *v, pc_result *r);

struct fw_status_page {
    fw_status_snapshot_fn snapshot;
    void *ctx;
    const char *board_name, *board_path;
    const char *out_dir;              /* the result sets; NULL: none */
};

/* Newest sets listed on the page, at most. */
#define FW_STATUS_HISTORY 20u

/* http_route_fn over a struct fw_status_page. */
void fw_status_route(void *ctx, const char *path, struct http_answer *a);

#endif
