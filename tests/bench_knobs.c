/* make bench, accuracy against time: every accuracy knob of the instrument on simulated scenes
 * with known truth. Time = the capture time the exposures would take on the bench (dark +
 * frame per exposure and frame) + the pipeline's compute (median of 3 runs, one per seed; the
 * simulator's render time is left out). Prints a Markdown table; writes build/bench/knobs.svg. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include "pc.h"
#include "pc_limits.h"
#include "sim/sim.h"
#include "testutil.h"
#include "bench_util.h"

static pc_result res;

typedef struct {
    const char *knob, *setting, *scene; /* scene: a path, or a label when run.scene differs */
    int is_default, done;
    tu_run run;
    tu_outcome o;
} row;

#define MAX_ROWS 48
static row rows[MAX_ROWS];
static int nrows;

static void st_8(struct sim_scene *s) { s->st_per_mm = 0.008; }

static tu_run *add(const char *knob, const char *setting, const char *scene, int is_default)
{
    row *r = &rows[nrows++];
    r->knob = knob;
    r->setting = setting;
    r->scene = scene;
    r->is_default = is_default;
    tu_run_default(&r->run, scene);
    return &r->run;
}

/* Each row runs three times with seeds 1, 2, 3 (noise and sensor patterns): the error columns
 * are means over the seeds (one run's RMS is noise-limited and moves by 1-3 %), the compute time
 * the median. The row's own scene edit runs first. */
static void (*row_edit)(struct sim_scene *);
static uint64_t row_seed;
static void seeded(struct sim_scene *s)
{
    if (row_edit) row_edit(s);
    s->seed = row_seed;
    s->sensor_seed = row_seed + 100;
}

/* hot pixels with dark-current noise and dead pixels, 0.2 % each (as tests/test_knobs.c) */
static void defects(struct sim_scene *s)
{
    s->hot_fraction = 0.002;
    s->hot_pixel_e_per_s = 2e6;
    s->dead_fraction = 0.002;
    s->effects |= (1u << SIM_FX_HOT_PIXELS) | (1u << SIM_FX_DEAD_PIXELS);
}

/* A point on the log-log plot needs a positive, finite time and error. */
static int plottable(double t, double e) { return t > 0 && isfinite(t) && e > 0 && isfinite(e); }

/* bench_knobs [TEXT]: only the knobs whose name holds TEXT (make bench runs them all) */
int main(int argc, char **argv)
{
    bu_line_buffered();
    const char *s97 = "tests/scenes/hg097_12bit.scene", *milk = "tests/scenes/bench_milk_hg09.scene";
    tu_run *t;
    const uint32_t bins[] = {64, 128, 256, 512};
    const char *bins_s[] = {"64", "128", "256", "512"};
    for (int i = 0; i < 4; i++) (t = add("bins", bins_s[i], s97, bins[i] == 256))->settings.bins = bins[i];
    (t = add("centre refinement", "off (centroid)", "tests/scenes/offcenter_hg09_12bit.scene", 0))->settings.refine_center = 0;
    add("centre refinement", "on (halo symmetry)", "tests/scenes/offcenter_hg09_12bit.scene", 1);
    (t = add("outlier rejection", "off", "hg097_12bit + 0.2 % hot, 0.2 % dead", 0))->settings.outlier_sigma = 0;
    t->scene = s97;
    t->edit = defects;
    (t = add("outlier rejection", "6 sigma", "hg097_12bit + 0.2 % hot, 0.2 % dead", 1))->edit = defects;
    t->scene = s97;
    const double rel[] = {0, 0.03, 0.01, 0.003};
    const char *rel_s[] = {"fixed +-2 bins", "widen to 3 %", "widen to 1 %", "widen to 0.3 %"};
    for (int i = 0; i < 4; i++) (t = add("derivative regulariser", rel_s[i], s97, rel[i] == 0.01))->settings.deriv_rel_err = rel[i];
    /* the window rule (issue 10): the noise target alone against the bias-variance rule, on a
     * smooth medium and on Mie lobes (tests/test_mie.c), with the scene's own exposure */
    const char *mie = "tests/scenes/mie_ps5um_12bit.scene";
    for (int m = 0; m < 2; m++) {
        const char *knob = m ? "window rule, Mie lobes (7.5-35 deg)" : "window rule, smooth HG";
        const char *sc = m ? mie : milk;
        (t = add(knob, "bias-variance (bias sigma 1)", sc, 1))->settings.deriv_bias_sigma = PC_DERIV_BIAS_SIGMA_ON;
        if (m) t->lo_deg = 7.5;
        (t = add(knob, "noise target alone (bias sigma 0)", sc, 0))->settings.deriv_bias_sigma = 0;
        if (m) t->lo_deg = 7.5;
    }
    (t = add("geometry", "small-angle (paper Eq. 9)", "tests/scenes/hg09_ideal.scene", 0))->settings.exact_geometry = 0;
    t->float_frames = 1;
    (t = add("geometry", "exact", "tests/scenes/hg09_ideal.scene", 1))->float_frames = 1;
    (t = add("slant correction", "off (st 0.008/mm)", "tests/scenes/hg09_ideal.scene", 0))->edit = st_8;
    t->float_frames = 1;
    t->st_from_scene = 0;
    (t = add("slant correction", "on", "tests/scenes/hg09_ideal.scene", 1))->edit = st_8;
    t->float_frames = 1;
    const uint32_t br[3][4] = {{20000}, {5, 20000}, {5, 100, 1000, 20000}};
    const uint32_t nbr[3] = {1, 2, 4};
    const char *br_s[] = {"1 (20000 us)", "2 (5, 20000 us)", "4 (5 to 20000 us)"};
    for (int i = 0; i < 3; i++) {
        t = add("exposures in the bracket", br_s[i], milk, i == 2);
        t->n_exposures = nbr[i];
        memcpy(t->exposures_us, br[i], sizeof br[i]);
    }
    const uint32_t fr[] = {1, 2, 4, 8};
    const char *fr_s[] = {"1", "2", "4", "8"};
    for (int i = 0; i < 4; i++) (t = add("frames averaged", fr_s[i], s97, fr[i] == 1))->frames = fr[i];
    const char *glare = "tests/scenes/bench_glare_milk_hg09.scene", *glare_ref = "tests/scenes/bench_glare_clear_water.scene";
    {
        for (int on = 0; on < 2; on++) {
            t = add("reference subtraction", on ? "on" : "off", glare, on);
            t->reference_scene = glare_ref;
            t->reference_subtraction = on;
            t->n_exposures = 2;
            t->exposures_us[0] = 5;
            t->exposures_us[1] = 20000;
        }
    }
    const char *ms = "tests/scenes/bench_ms_milk_hg09.scene";
    {
        for (int on = 0; on < 2; on++) {
            t = add("multiple-scattering correction", on ? "on" : "off", ms, on);
            t->ms_correction = on;
            t->n_exposures = 2;
            t->exposures_us[0] = 5;
            t->exposures_us[1] = 20000;
        }
    }

    if (argc > 1) { /* keep the rows of the knobs asked for */
        int kept = 0;
        for (int i = 0; i < nrows; i++)
            if (strstr(rows[i].knob, argv[1])) rows[kept++] = rows[i];
        nrows = kept;
    }
    printf("accuracy against time: RMS of log p over 1.5-35 deg (scale removed) on scenes with known truth,\n"
           "means over seeds 1-3; 'within 3 %% from': the innermost angle from which every valid bin out to\n"
           "10 deg is within 3 %% (or 3 sigma) of the truth\n");
    printf("| knob | setting | scene | RMS error | bins valid | within 3 %% from | centre error px | capture s | compute s (median of 3) | time / default |\n");
    printf("|---|---|---|---|---|---|---|---|---|---|\n");
    /* each knob's default runs first, so every row's time / default is known when the row is done
     * and the row prints then (make bench pipes stdout: line-buffered, main) */
    int order[MAX_ROWS], n_order = 0;
    for (int i = 0; i < nrows; i++) {
        if (i > 0 && !strcmp(rows[i - 1].knob, rows[i].knob)) continue; /* a knob's first row */
        for (int k = i; k < nrows && !strcmp(rows[k].knob, rows[i].knob); k++)
            if (rows[k].is_default) order[n_order++] = k;
        for (int k = i; k < nrows && !strcmp(rows[k].knob, rows[i].knob); k++)
            if (!rows[k].is_default) order[n_order++] = k;
    }
    for (int n = 0; n < n_order; n++) {
        row *r = &rows[order[n]];
        bu_progress("bench_knobs: row %d of %d: %s / %s (3 seeds)", n + 1, n_order, r->knob, r->setting);
        double c[3];
        tu_outcome mean;
        memset(&mean, 0, sizeof mean);
        row_edit = r->run.edit;
        tu_run run = r->run;
        run.edit = seeded;
        for (int k = 0; k < 3; k++) {
            row_seed = (uint64_t)k + 1;
            (void)tu_run_scene(&run, &res, &r->o);
            c[k] = r->o.compute_s;
            mean.rms += r->o.rms / 3;
            mean.coverage += r->o.coverage / 3;
            mean.theta_accurate_deg += r->o.theta_accurate_deg / 3;
            mean.center_err_px += r->o.center_err_px / 3;
        }
        qsort(c, 3, sizeof c[0], bu_cmp_double);
        r->o.rms = mean.rms;
        r->o.coverage = mean.coverage;
        r->o.theta_accurate_deg = mean.theta_accurate_deg;
        r->o.center_err_px = mean.center_err_px;
        r->o.compute_s = c[1];
        r->done = 1;
        /* time against the knob's default, same process: the ratio is what survives a shared machine */
        double t_def = 0;
        for (int k = 0; k < nrows; k++)
            if (rows[k].done && rows[k].is_default && !strcmp(rows[k].knob, r->knob))
                t_def = rows[k].o.capture_s + rows[k].o.compute_s;
        const char *sc = strrchr(r->scene, '/');
        printf("| %s | %s%s | %s | %.3f %% | %.1f %% | %.2f deg | %.3f | %.3f | %.3f | %.2f |\n", r->knob,
               r->setting, r->is_default ? " (default)" : "", sc ? sc + 1 : r->scene, 100 * r->o.rms,
               100 * r->o.coverage, r->o.theta_accurate_deg, r->o.center_err_px, r->o.capture_s,
               r->o.compute_s, t_def > 0 ? (r->o.capture_s + r->o.compute_s) / t_def : NAN);
    }
    fflush(stdout);

    /* the plot: error against total time, one polyline per knob, log-log */
    mkdir("build", 0755);
    mkdir("build/bench", 0755);
    FILE *fp = fopen("build/bench/knobs.svg", "w");
    if (!fp) { perror("build/bench/knobs.svg"); return 1; }
    /* tall enough for the label column: a heading per knob and a row per setting */
    int n_knobs = 0;
    for (int i = 0; i < nrows; i++) n_knobs += i == 0 || strcmp(rows[i - 1].knob, rows[i].knob);
    const double W = 980, L = 80, R = 300, T = 40, B = 60;
    const double H = fmax(600.0, T + 30 + 17.0 * n_knobs + 13.0 * nrows + B);
    double tmin = 1e9, tmax = 0, emin = 1e9, emax = 0;
    int plotted = 0;
    for (int i = 0; i < nrows; i++) {
        double tt = rows[i].o.capture_s + rows[i].o.compute_s, e = 100 * rows[i].o.rms;
        if (!plottable(tt, e)) continue;
        plotted++;
        if (tt < tmin) tmin = tt;
        if (tt > tmax) tmax = tt;
        if (e < emin) emin = e;
        if (e > emax) emax = e;
    }
    if (plotted == 0) { /* nothing for a log-log axis: say so instead of log10(0) */
        fprintf(fp, "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%.0f\" height=\"%.0f\" font-family=\"sans-serif\">"
                    "<text x=\"%.0f\" y=\"40\">phasecam knobs: n/a (no row with a positive, finite error and time)</text></svg>\n",
                W, H, L);
        fclose(fp);
        printf("wrote build/bench/knobs.svg: n/a, no row to plot\n");
        return 0;
    }
    double lt0 = floor(log10(tmin)), lt1 = ceil(log10(tmax)), le0 = floor(log10(emin)), le1 = ceil(log10(emax));
    if (lt1 <= lt0) lt1 = lt0 + 1;
    if (le1 <= le0) le1 = le0 + 1;
#define X(v) (L + (W - L - R) * (log10(v) - lt0) / (lt1 - lt0))
#define Y(v) (H - B - (H - T - B) * (log10(v) - le0) / (le1 - le0))
    fprintf(fp, "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%.0f\" height=\"%.0f\" font-family=\"sans-serif\" font-size=\"12\">\n", W, H);
    fprintf(fp, "<rect width=\"100%%\" height=\"100%%\" fill=\"white\"/>\n");
    fprintf(fp, "<text x=\"%.0f\" y=\"22\" font-size=\"15\">phasecam: RMS error of p against time (capture + compute), per knob</text>\n", L);
    for (double d = lt0; d <= lt1; d++)
        fprintf(fp, "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#ddd\"/><text x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%g s</text>\n",
                X(pow(10, d)), T, X(pow(10, d)), H - B, X(pow(10, d)), H - B + 18, pow(10, d));
    for (double d = le0; d <= le1; d++)
        fprintf(fp, "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#ddd\"/><text x=\"%.1f\" y=\"%.1f\" text-anchor=\"end\">%g %%</text>\n",
                L, Y(pow(10, d)), W - R, Y(pow(10, d)), L - 6, Y(pow(10, d)) + 4, pow(10, d));
    fprintf(fp, "<rect x=\"%.0f\" y=\"%.0f\" width=\"%.0f\" height=\"%.0f\" fill=\"none\" stroke=\"black\"/>\n", L, T, W - L - R, H - T - B);
    fprintf(fp, "<text x=\"%.0f\" y=\"%.0f\" text-anchor=\"middle\">time per measurement (log)</text>\n", (L + W - R) / 2, H - 18);
    fprintf(fp, "<text x=\"18\" y=\"%.0f\" transform=\"rotate(-90 18 %.0f)\" text-anchor=\"middle\">RMS error of log p (log)</text>\n", (T + H - B) / 2, (T + H - B) / 2);
    static const char *colours[] = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"};
    int knob = -1;
    const char *last = NULL;
    for (int i = 0; i < nrows; i++) {
        if (!last || strcmp(last, rows[i].knob)) {
            if (last) fputs("\"/>\n", fp);
            knob++;
            last = rows[i].knob;
            fprintf(fp, "<polyline fill=\"none\" stroke=\"%s\" stroke-width=\"1.5\" points=\"", colours[knob % 10]);
        }
        double tt = rows[i].o.capture_s + rows[i].o.compute_s, e = 100 * rows[i].o.rms;
        if (plottable(tt, e)) fprintf(fp, "%.1f,%.1f ", X(tt), Y(e));
    }
    if (last) fputs("\"/>\n", fp);
    /* The labels: not beside the points (they cluster into a knot) but in the right-hand column,
     * one row each under its knob's name, a thin leader from the point to its row: rows are
     * ROW px apart, so no two texts can overlap. */
    const double ROW = 13.0, col_x = W - R + 16;
    double y = T + 4;
    knob = -1;
    last = NULL;
    for (int i = 0; i < nrows; i++) {
        if (!last || strcmp(last, rows[i].knob)) {
            knob++;
            last = rows[i].knob;
            y += ROW + 4;
        }
        const char *col = colours[knob % 10];
        if (i == 0 || strcmp(rows[i - 1].knob, rows[i].knob)) {
            fprintf(fp, "<rect x=\"%.0f\" y=\"%.1f\" width=\"10\" height=\"10\" fill=\"%s\"/>"
                        "<text x=\"%.0f\" y=\"%.1f\" font-weight=\"bold\">%s</text>\n",
                    col_x, y - 9, col, col_x + 16, y, last);
        }
        y += ROW;
        double tt = rows[i].o.capture_s + rows[i].o.compute_s, e = 100 * rows[i].o.rms;
        if (plottable(tt, e))
            fprintf(fp, "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\" "
                        "stroke-opacity=\"0.35\" stroke-width=\"0.7\"/>"
                        "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"%d\" fill=\"%s\"/>\n",
                    X(tt), Y(e), col_x + 12, y - 4, col, X(tt), Y(e), rows[i].is_default ? 5 : 3, col);
        fprintf(fp, "<text x=\"%.0f\" y=\"%.1f\" font-size=\"10\">%s%s%s</text>\n", col_x + 16, y,
                rows[i].setting, rows[i].is_default ? " (default)" : "",
                plottable(tt, e) ? "" : ": n/a");
    }
    fputs("</svg>\n", fp);
    fclose(fp);
    printf("wrote build/bench/knobs.svg\n");
    return 0;
}
