/* Exact annular flux: each bin's integral of the light over the part of its annulus inside the
 * frame, from the bin's straight line in r^2 (pc_annuli's sums, as bin_profile fits it) and the
 * exact area of that part, instead of a sum over pixel centres (which errs by the annuli's
 * pixelisation, 3e-3 at 256 bins on tests/bench_frame.h's frame).
 *
 * A sample is its pixel's area average, m + lap(m) / 24 to second order; for m(s), s = r^2,
 * lap(m) = 4 m' + 4 s m''. So the bin's line, fitted to the samples, is the light's mean plus
 * (m' + s m'') / 6 at the bin: the slope m' is the line's own, m'' comes from the means of the
 * bin and its two neighbours (a parabola in s). Read at the area's mean s (uniform in area, so
 * the line's value there is the mean of a profile curving in s too, to the samples'
 * discreteness) and times the area: the flux. The geometry, area and first moment of r^2 of
 * disc and frame, is integrated per edge in the chord's pieces with u = R sin(t), which makes
 * each piece a smooth trigonometric polynomial that 16-point Gauss-Legendre integrates to
 * rounding. */
#include <math.h>
#include "pc_internal.h"

static const double gl_node[8] = {0.0950125098376374, 0.2816035507792589, 0.4580167776572274,
                                  0.6178762444026438, 0.7554044083550030, 0.8656312023878318,
                                  0.9445750230732326, 0.9894009349916499};
static const double gl_weight[8] = {0.1894506104550685, 0.1826034150449236, 0.1691565193950025,
                                    0.1495959888165767, 0.1246289712555339, 0.0951585116824928,
                                    0.0622535239386479, 0.0271524594117541};

/* Over the piece t in [t0, t1] (u = R sin t) of the disc of radius R about the origin inside
 * [x0, x1] x [y0, y1]: area and integral of r^2. Inside a piece the chord's ends are each one of
 * +-s, y0, y1 (s = R cos t). */
static void piece(double r, double t0, double t1, double y0, double y1, double *area, double *mom)
{
    const double mid = 0.5 * (t0 + t1), half = 0.5 * (t1 - t0);
    for (int i = 0; i < 16; i++) {
        const double t = mid + (i < 8 ? -half * gl_node[i] : half * gl_node[i - 8]);
        const double w = gl_weight[i < 8 ? i : i - 8] * half;
        const double u = r * sin(t), s = r * cos(t), du = r * cos(t);
        const double top = s < y1 ? s : y1, bot = -s > y0 ? -s : y0;
        if (!(top > bot)) continue;
        *area += w * du * (top - bot);
        *mom += w * du * (u * u * (top - bot) + (top * top * top - bot * bot * bot) / 3.0);
    }
}

/* Area and integral of r^2 of the disc of radius r about (cx, cy) inside [0, w) x [0, h). */
static void disc_in_frame(double cx, double cy, double r, double w, double h, double *area,
                          double *mom)
{
    *area = 0;
    *mom = 0;
    if (!(r > 0)) return;
    const double x0 = -cx, x1 = w - cx, y0 = -cy, y1 = h - cy;
    /* the pieces' ends in u: the frame's sides, the disc's, where the chord meets y0 or y1 */
    double cut[8];
    int n = 0;
    cut[n++] = x0 > -r ? x0 : -r;
    cut[n++] = x1 < r ? x1 : r;
    if (cut[1] <= cut[0]) return;
    const double ys[2] = {y0, y1};
    for (int i = 0; i < 2; i++)
        if (fabs(ys[i]) < r) {
            const double u = sqrt(r * r - ys[i] * ys[i]);
            if (u > cut[0] && u < cut[1]) cut[n++] = u;
            if (-u > cut[0] && -u < cut[1]) cut[n++] = -u;
        }
    for (int i = 1; i < n; i++) /* sort the few cuts */
        for (int j = i; j > 0 && cut[j] < cut[j - 1]; j--) {
            const double t = cut[j]; cut[j] = cut[j - 1]; cut[j - 1] = t;
        }
    for (int i = 0; i + 1 < n; i++) {
        const double ua = cut[i] / r, ub = cut[i + 1] / r;
        piece(r, asin(ua < -1 ? -1 : ua), asin(ub > 1 ? 1 : ub), y0, y1, area, mom);
    }
}

void pc_annulus_geometry(double cx_px, double cy_px, uint32_t width, uint32_t height,
                         double dr_px, uint32_t bins, double *area_px2, double *mean_r2_px2)
{
    double a_in, m_in;
    disc_in_frame(cx_px, cy_px, 0.0, width, height, &a_in, &m_in);
    for (uint32_t k = 0; k < bins; k++) {
        double a_out, m_out;
        disc_in_frame(cx_px, cy_px, dr_px * (double)(k + 1), width, height, &a_out, &m_out);
        area_px2[k] = a_out - a_in;
        mean_r2_px2[k] = area_px2[k] > 0 ? (m_out - m_in) / area_px2[k] : 0;
        a_in = a_out;
        m_in = m_out;
    }
}

/* The bin's line in r^2: mean v, mean q (q = r^2 - edge^2), slope, and the spread's sums. */
typedef struct { double n, mv, mq, slope, sqq, var; int ok; } bin_line;

static bin_line line_of(const pc_annuli *a, uint32_t k)
{
    bin_line l = {0, 0, 0, 0, 0, 0, 0};
    if (a->count[k] < 3) return l;
    l.n = (double)a->count[k];
    l.mv = a->sum[k] / l.n;
    l.mq = a->sum_r2[k] / l.n;
    l.sqq = a->sum_r4[k] - a->sum_r2[k] * l.mq;
    const double svq = a->sum_v_r2[k] - a->sum[k] * l.mq;
    const double svv = a->sum_sq[k] - a->sum[k] * l.mv;
    l.slope = l.sqq > 1e-9 * (a->sum_r4[k] + 1e-300) ? svq / l.sqq : 0.0;
    const double res = svv - l.slope * svq;
    l.var = (res > 0 ? res : 0) / (l.n - 2);
    l.ok = isfinite(l.mv) && isfinite(l.slope);
    return l;
}

void pc_annular_flux(const pc_annuli *a, const double *area_px2, const double *mean_r2_px2,
                     double *flux_dn, double *flux_err_dn)
{
    const uint32_t n = a->bins;
    const double frames = a->frames > 0 ? (double)a->frames : 1.0;
    for (uint32_t k = 0; k < n; k++) {
        flux_dn[k] = 0;
        flux_err_dn[k] = 0;
        const bin_line l = line_of(a, k);
        if (!l.ok || !(area_px2[k] > 0)) continue;
        const double e2 = a->dr_px * (double)k * a->dr_px * (double)k;
        const double q_area = mean_r2_px2[k] - e2;
        const double mean = l.mv + l.slope * (q_area - l.mq);
        /* m'' from the parabola through this bin's mean and its neighbours' (at the ends, the
         * nearest three) */
        double curv = 0;
        if (n >= 3) {
            const uint32_t j0 = k == 0 ? 0 : k + 1 >= n ? n - 3 : k - 1;
            bin_line p[3];
            double s[3], m[3];
            int ok = 1;
            for (uint32_t i = 0; i < 3 && ok; i++) {
                p[i] = line_of(a, j0 + i);
                const double ej = a->dr_px * (double)(j0 + i);
                s[i] = mean_r2_px2[j0 + i];
                m[i] = p[i].mv + p[i].slope * (s[i] - ej * ej - p[i].mq);
                ok = p[i].ok && area_px2[j0 + i] > 0;
            }
            if (ok && s[1] > s[0] && s[2] > s[1])
                curv = 2.0 * ((m[2] - m[1]) / (s[2] - s[1]) - (m[1] - m[0]) / (s[1] - s[0])) /
                       (s[2] - s[0]);
            if (!isfinite(curv)) curv = 0;
        }
        const double light = mean - (l.slope + mean_r2_px2[k] * curv) / 6.0;
        const double lever = l.sqq > 0 ? (q_area - l.mq) * (q_area - l.mq) / l.sqq : 0;
        flux_dn[k] = light * area_px2[k] / frames;
        flux_err_dn[k] = sqrt(l.var * (1.0 / l.n + lever) + 1.0 / (12.0 * l.n)) * area_px2[k] / frames;
    }
}
