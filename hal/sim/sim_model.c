/* The bench's optics: the exact single-scattering halo (docs/PHYSICS.md "Exact geometry") of a
 * pencil beam, straight, through a glass bottom, or tilted, tabulated on a radial grid
 * (sim_grid.c) that integrates it over each pixel; and the direct spot as an exact disc. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "sim_internal.h"

/* ---- Gauss-Legendre rules, computed (not typed in) by Newton's method on P_n ---- */
void sim_gl_init(struct sim_gl *gl)
{
    memset(gl, 0, sizeof *gl);
    for (int n = 1; n <= SIM_GL_MAX; n++) {
        for (int i = 0; i < n; i++) {
            double z = cos(M_PI * (i + 0.75) / (n + 0.5)), dp = 1.0;
            for (int it = 0; it < 100; it++) {
                double p0 = 1.0, p1 = 0.0;
                for (int j = 1; j <= n; j++) {
                    double p2 = p1;
                    p1 = p0;
                    p0 = ((2.0 * j - 1.0) * z * p1 - (j - 1.0) * p2) / j;
                }
                dp = n * (z * p0 - p1) / (z * z - 1.0);
                double dz = p0 / dp;
                z -= dz;
                if (fabs(dz) < 1e-16)
                    break;
            }
            /* one more evaluation so dp belongs to the final z */
            double p0 = 1.0, p1 = 0.0;
            for (int j = 1; j <= n; j++) {
                double p2 = p1;
                p1 = p0;
                p0 = ((2.0 * j - 1.0) * z * p1 - (j - 1.0) * p2) / j;
            }
            dp = n * (z * p0 - p1) / (z * z - 1.0);
            gl->x[n][i] = 0.5 * (1.0 - z);
            gl->w[n][i] = 1.0 / ((1.0 - z * z) * dp * dp);
        }
    }
}

/* ---- theta quadrature ---- */

/* Angular width of the forward peak: panels and grid must resolve it. */
static double peak_width_rad(const pc_phase *ph)
{
    switch (ph->kind) {
    case PC_PHASE_HG:
        return 1.0 - fabs(ph->g);
    case PC_PHASE_TTHG: {
        double a = 1.0 - fabs(ph->g), b = 1.0 - fabs(ph->g2);
        return a < b ? a : b;
    }
    case PC_PHASE_TABLE: {
        /* the half width at half maximum: a table's node spacing says nothing of its peak */
        const double *t = ph->table_theta_rad, *p = ph->table_p;
        for (uint32_t i = 1; i < ph->table_n; i++)
            if (p[i] <= 0.5 * p[0])
                return t[i];
        return 1.0;
    }
    }
    return 1.0;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

#define SIM_TILT_PANEL_RAD 0.05 /* panels beyond pi/2 (a tilted beam only): p is smooth there */

int sim_halo_alloc(struct sim_halo *h, const struct sim_medium_view *md, const struct sim_scene *s,
                   const struct sim_gl *gl, double r_max_mm)
{
    memset(h, 0, sizeof *h);
    h->phase = md->phase;
    h->gl = gl;
    h->depth_mm = s->depth_mm;
    h->ss_per_mm = md->ss_per_mm;
    h->st_per_mm = md->st_per_mm;
    h->scale_e_per_mm_us = 0.5 * md->beam_power_e_per_us * md->ss_per_mm * exp(-md->st_per_mm * s->depth_mm);
    if (sim_scene_has(s, SIM_FX_BEAM_TILT))
        h->tilt_rad = s->beam_tilt_deg * (M_PI / 180.0);
    h->path_mm = s->depth_mm / cos(h->tilt_rad);
    if (sim_scene_has(s, SIM_FX_GLASS_BOTTOM)) {
        h->glass_mm = s->glass_thickness_mm;
        h->n_ratio = s->medium_index / s->glass_index;
    }

    const pc_phase *ph = md->phase;
    double width = peak_width_rad(ph);
    if (width < 1e-7)
        width = 1e-7;
    double theta_min = width / 20.0 < 1e-4 ? width / 20.0 : 1e-4;
    const double ratio = 1.15;
    uint32_t n_geo = (uint32_t)ceil(log(0.5 * M_PI / theta_min) / log(ratio)) + 1;
    uint32_t n_tab = ph->kind == PC_PHASE_TABLE ? ph->table_n : 0;
    double theta_end = 0.5 * M_PI + h->tilt_rad;
    uint32_t n_ext = h->tilt_rad > 0.0 ? (uint32_t)ceil(h->tilt_rad / SIM_TILT_PANEL_RAD) + 1 : 0;
    uint32_t cap = n_geo + n_tab + n_ext + 2;
    h->brk = malloc(cap * sizeof *h->brk);
    if (!h->brk)
        return -ENOMEM;
    uint32_t n = 0;
    h->brk[n++] = 0.0;
    for (uint32_t k = 0; k < n_geo; k++) {
        double t = theta_min * pow(ratio, (double)k);
        if (t < 0.5 * M_PI)
            h->brk[n++] = t;
    }
    /* a table is smooth only between its nodes: make them panel edges */
    for (uint32_t k = 0; k < n_tab; k++) {
        double t = ph->table_theta_rad[k];
        if (t > 0.0 && t < 0.5 * M_PI)
            h->brk[n++] = t;
    }
    h->brk[n++] = 0.5 * M_PI;
    qsort(h->brk, n, sizeof *h->brk, cmp_double);
    uint32_t m = 1;
    for (uint32_t k = 1; k < n; k++)
        if (h->brk[k] - h->brk[m - 1] > 1e-12 * h->brk[k])
            h->brk[m++] = h->brk[k];
    h->brk[m - 1] = 0.5 * M_PI;
    h->k_half = m - 1;
    /* a tilted beam reaches scattering angles up to pi/2 + tilt behind it */
    for (uint32_t k = 1; k < n_ext; k++)
        h->brk[m++] = 0.5 * M_PI + (theta_end - 0.5 * M_PI) * k / (n_ext - 1);
    h->n_brk = m;

    /* between table nodes p is exp(linear): 4 nodes suffice there, and halve the work */
    h->q_n = n_tab ? 4 : SIM_GL_MAX;
    size_t nq = (size_t)(m - 1) * h->q_n;
    h->q_f = malloc(nq * sizeof *h->q_f);
    h->q_t = malloc(nq * sizeof *h->q_t);
    int bad = !h->q_f || !h->q_t;
    if (h->tilt_rad > 0.0 || h->glass_mm > 0.0) {
        h->q_w = malloc(nq * sizeof *h->q_w);
        h->q_p = malloc(nq * sizeof *h->q_p);
        h->q_s = malloc(nq * sizeof *h->q_s);
        h->q_c = malloc(nq * sizeof *h->q_c);
        bad |= !h->q_w || !h->q_p || !h->q_s || !h->q_c;
    }

    /* u = sqrt(r): fine steps in r near the centre, where the forward peak lives */
    double lw_mm = s->depth_mm * width;
    double du = sqrt(lw_mm) / 100.0;
    if (du > 0.005)
        du = 0.005;
    if (bad || sim_grid_alloc(&h->grid, gl, du, r_max_mm, h->tilt_rad > 0.0 ? SIM_HARMONICS_MAX : 1) != 0) {
        sim_halo_free(h);
        return -ENOMEM;
    }
    return 0;
}

void sim_halo_free(struct sim_halo *h)
{
    free(h->brk);
    free(h->q_f);
    free(h->q_t);
    free(h->q_w);
    free(h->q_p);
    free(h->q_s);
    free(h->q_c);
    h->brk = h->q_f = h->q_t = h->q_w = h->q_p = h->q_s = h->q_c = NULL;
    sim_grid_free(&h->grid);
}

static void fill_theta_nodes(struct sim_halo *h)
{
    const int n = h->q_n;
    const double *x = h->gl->x[n], *w = h->gl->w[n];
    for (uint32_t j = 0; j + 1 < h->n_brk; j++) {
        double a = h->brk[j], len = h->brk[j + 1] - a;
        for (int i = 0; i < n; i++) {
            double th = a + len * x[i];
            size_t q = (size_t)j * (size_t)n + (size_t)i;
            double p = pc_phase_eval(h->phase, th);
            h->q_f[q] = w[i] * len * p * cos(th);
            h->q_t[q] = tan(0.5 * th);
            if (h->q_w) {
                h->q_w[q] = w[i] * len;
                h->q_p[q] = p;
                h->q_s[q] = sin(th);
                h->q_c[q] = cos(th);
            }
        }
    }
}

/* The panel j with brk[j] <= th < brk[j + 1], th in [0, brk[top]). */
static uint32_t find_panel(const struct sim_halo *h, double th, uint32_t top)
{
    uint32_t lo = 0, hi = top;
    while (hi - lo > 1) {
        uint32_t mid = lo + (hi - lo) / 2;
        if (h->brk[mid] <= th)
            lo = mid;
        else
            hi = mid;
    }
    return lo;
}

/* Phi(r) = (P0 ss e^{-st Z} / 2) Int_{theta0}^{pi/2} p cos(theta) e^{-st r tan(theta/2)} dtheta
 * and its r-derivative (docs/PHYSICS.md "Exact geometry"): the whole panels use the stored nodes,
 * the panel holding theta0 = atan(r/Z) gets its own rule. */
double sim_halo_phi_direct(const struct sim_halo *h, double r_mm, double *dphi_dr)
{
    const double z = h->depth_mm, st = h->st_per_mm;
    double th0 = atan(r_mm / z);
    uint32_t lo = 0, hi = h->k_half; /* brk[lo] <= th0 < brk[hi] */
    if (th0 >= h->brk[hi]) {
        if (dphi_dr)
            *dphi_dr = 0.0;
        return 0.0;
    }
    while (hi - lo > 1) {
        uint32_t mid = lo + (hi - lo) / 2;
        if (h->brk[mid] <= th0)
            lo = mid;
        else
            hi = mid;
    }
    double s0 = 0.0, s1 = 0.0;
    const int n = h->q_n;
    const double *x = h->gl->x[n], *w = h->gl->w[n];
    double len = h->brk[hi] - th0;
    for (int i = 0; i < n; i++) {
        double th = th0 + len * x[i], t = tan(0.5 * th);
        double f = w[i] * len * pc_phase_eval(h->phase, th) * cos(th) * exp(-st * r_mm * t);
        s0 += f;
        s1 += f * t;
    }
    size_t q0 = (size_t)hi * (size_t)n, q1 = (size_t)h->k_half * (size_t)n;
    for (size_t q = q0; q < q1; q++) {
        double f = h->q_f[q] * exp(-st * r_mm * h->q_t[q]);
        s0 += f;
        s1 += f * h->q_t[q];
    }
    if (dphi_dr) {
        double c0 = cos(th0);
        double edge = pc_phase_eval(h->phase, th0) * c0 * exp(-st * r_mm * tan(0.5 * th0)) * c0 * c0 / z;
        *dphi_dr = h->scale_e_per_mm_us * (-edge - st * s1);
    }
    return h->scale_e_per_mm_us * s0;
}

/* ---- a glass bottom (docs/PHYSICS.md "Exact geometry" with Snell's law at the medium/glass face):
 * a ray leaving height h at theta lands at r = h tan(theta) + t tan(theta_g), sin(theta_g) =
 * (n_medium / n_glass) sin(theta). At fixed r, h = (r - t T(theta)) / tan(theta), and the same
 * substitution as without glass gives
 *   Phi(r) = (P0 ss e^{-st Z} / 2) Int_{theta_min(r)}^{theta_max(r)} p cos(theta)
 *            e^{-st h (1/cos(theta) - 1)} dtheta,
 * theta_max where h = 0 (t T = r), theta_min where h = Z (Z tan + t T = r). The glass is clear
 * and Fresnel losses are left out. */
static double glass_T(double k, double th, double *dT)
{
    double sn = sin(th), q = 1.0 - k * k * sn * sn;
    double sq = sqrt(q);
    if (dT)
        *dT = k * cos(th) / (q * sq);
    return k * sn / sq;
}

double sim_halo_phi_glass(const struct sim_halo *h, double r_mm, double *dphi_dr)
{
    const double z = h->depth_mm, st = h->st_per_mm, t = h->glass_mm, k = h->n_ratio;
    if (dphi_dr)
        *dphi_dr = 0.0;
    if (!(r_mm > 0.0))
        return 0.0;
    /* theta_max: tan(theta_g) = r / t */
    double sg = (r_mm / t) / sqrt(1.0 + (r_mm / t) * (r_mm / t)), sn = sg / k;
    double th_max = sn >= 1.0 ? 0.5 * M_PI : asin(sn);
    /* theta_min: Z tan(theta) + t T(theta) = r, increasing in theta: Newton inside a bracket */
    double a = 0.0, b = th_max < 0.5 * M_PI ? th_max : 0.5 * M_PI - 1e-12;
    double th = atan(r_mm / (z + t * k));
    if (!(th > a && th < b))
        th = 0.5 * (a + b);
    for (int it = 0; it < 100; it++) {
        double dT, g = z * tan(th) + t * glass_T(k, th, &dT) - r_mm;
        if (g > 0.0)
            b = th;
        else
            a = th;
        double c = cos(th), dg = z / (c * c) + t * dT;
        double nt = th - g / dg;
        if (!(nt > a && nt < b))
            nt = 0.5 * (a + b);
        if (fabs(nt - th) < 1e-15 * (1.0 + th)) {
            th = nt;
            break;
        }
        th = nt;
    }
    double th_min = th;
    if (!(th_max > th_min))
        return 0.0;
    /* the panels of the ladder that fall inside [th_min, th_max], each with its own nodes */
    const int n = h->q_n;
    const double *x = h->gl->x[n], *w = h->gl->w[n];
    uint32_t j = find_panel(h, th_min, h->k_half);
    double s0 = 0.0, s1 = 0.0;
    for (; j < h->k_half; j++) {
        double lo = h->brk[j] > th_min ? h->brk[j] : th_min;
        double hi = h->brk[j + 1] < th_max ? h->brk[j + 1] : th_max;
        if (!(hi > lo))
            break;
        double len = hi - lo;
        for (int i = 0; i < n; i++) {
            double tq = lo + len * x[i], c = cos(tq), tn = tan(tq);
            double hh = (r_mm - t * glass_T(k, tq, NULL)) / tn;
            double f = w[i] * len * pc_phase_eval(h->phase, tq) * c * exp(-st * hh * (1.0 / c - 1.0));
            s0 += f;
            s1 += f * tan(0.5 * tq);
        }
        if (hi >= th_max)
            break;
    }
    if (dphi_dr) {
        /* edges: d theta_max / dr = 1 / (t T'), d theta_min / dr = 1 / (Z sec^2 + t T');
         * inside: d/dr of h (1/cos - 1) is tan(theta/2), as without glass */
        double d = -st * s1;
        if (th_max < 0.5 * M_PI) {
            double dT;
            glass_T(k, th_max, &dT);
            d += pc_phase_eval(h->phase, th_max) * cos(th_max) / (t * dT);
        }
        double dT, c = cos(th_min);
        glass_T(k, th_min, &dT);
        d -= pc_phase_eval(h->phase, th_min) * c * exp(-st * z * (1.0 / c - 1.0)) / (z / (c * c) + t * dT);
        *dphi_dr = h->scale_e_per_mm_us * d;
    }
    return h->scale_e_per_mm_us * s0;
}

/* ---- a tilted pencil beam, integrated exactly along its path ----
 * The beam meets the screen at the spot, direction d tilted by tau; it scatters at S = -s d,
 * s in [0, L], L = Z / cos(tau). For a screen point P at distance r from the spot, at azimuth
 * psi from the tilt direction, the angle theta between d and P - S satisfies
 * s = r (f + q cot(theta)), f = -sin(tau) cos(psi), q = sqrt(1 - sin^2(tau) cos^2(psi)) (q r is
 * P's distance from the beam line). With ds / |P - S|^2 = dtheta / (q r) and the obliquity
 * s cos(tau) / |P - S| the irradiance integral becomes
 *   Phi(r, psi) = 2 pi r Psi = (P0 ss e^{-st L} cos(tau) / (2 q^2))
 *                 Int_{theta_lo}^{theta_hi} p(theta) (f sin + q cos) e^{-st r (q tan(theta/2) - f)} dtheta,
 * theta_lo = atan2(r q, L - r f) (s = L, the top), theta_hi = atan2(q, -f) (s = 0). At tau = 0
 * this is the Phi of docs/PHYSICS.md "Exact geometry". */
double sim_halo_phi_tilt(const struct sim_halo *h, double r_mm, double cos_psi, double *dphi_dr)
{
    const double st = h->st_per_mm, big_l = h->path_mm, tau = h->tilt_rad;
    const double stau = sin(tau), ctau = cos(tau);
    const double f = -stau * cos_psi, q = sqrt(1.0 - stau * stau * cos_psi * cos_psi);
    const double c_all = 2.0 * h->scale_e_per_mm_us * exp(-st * (big_l - h->depth_mm)) * ctau / (2.0 * q * q);
    double th_lo = atan2(r_mm * q, big_l - r_mm * f), th_hi = atan2(q, -f);
    uint32_t top = h->n_brk - 1;
    if (th_hi > h->brk[top])
        th_hi = h->brk[top];
    if (!(th_hi > th_lo)) {
        if (dphi_dr)
            *dphi_dr = 0.0;
        return 0.0;
    }
    const int n = h->q_n;
    const double *x = h->gl->x[n], *w = h->gl->w[n];
    uint32_t jl = find_panel(h, th_lo, top), jh = find_panel(h, th_hi, top);
    double s0 = 0.0, s1 = 0.0;
    /* the two partial panels with their own nodes */
    for (int side = 0; side < 2; side++) {
        double lo, hi;
        if (jl == jh) {
            if (side)
                break;
            lo = th_lo;
            hi = th_hi;
        } else {
            lo = side ? h->brk[jh] : th_lo;
            hi = side ? th_hi : h->brk[jl + 1];
        }
        double len = hi - lo;
        for (int i = 0; i < n; i++) {
            double th = lo + len * x[i], a = q * tan(0.5 * th) - f;
            double v = w[i] * len * pc_phase_eval(h->phase, th) * (f * sin(th) + q * cos(th)) * exp(-st * r_mm * a);
            s0 += v;
            s1 += v * a;
        }
    }
    if (jh > jl + 1) {
        size_t q0 = (size_t)(jl + 1) * (size_t)n, q1 = (size_t)jh * (size_t)n;
        for (size_t k = q0; k < q1; k++) {
            double a = q * h->q_t[k] - f;
            double v = h->q_w[k] * h->q_p[k] * (f * h->q_s[k] + q * h->q_c[k]) * exp(-st * r_mm * a);
            s0 += v;
            s1 += v * a;
        }
    }
    if (dphi_dr) {
        /* d theta_lo / dr = q L cos^2(theta_lo) / (L - r f)^2 */
        double c = cos(th_lo), a = q * tan(0.5 * th_lo) - f, den = big_l - r_mm * f;
        double edge = pc_phase_eval(h->phase, th_lo) * (f * sin(th_lo) + q * c) * exp(-st * r_mm * a) * q * big_l *
                      c * c / (den * den);
        *dphi_dr = c_all * (-edge - st * s1);
    }
    return c_all * s0;
}

static double src_direct(const void *ctx, double r_mm, double *d) { return sim_halo_phi_direct(ctx, r_mm, d); }
static double src_glass(const void *ctx, double r_mm, double *d) { return sim_halo_phi_glass(ctx, r_mm, d); }

/* Harmonics of the tilted beam: Phi at SIM_HARMONICS_MAX azimuths over [0, pi] (Phi is even in
 * psi), a discrete cosine transform (DCT-I, exact at the sampled azimuths), and the harmonics
 * whose share exceeds SIM_HARMONIC_TOL of the mean somewhere are kept. */
#define SIM_HARMONIC_TOL 1e-7

static int tabulate_tilt(struct sim_halo *h)
{
    struct sim_grid *g = &h->grid;
    const uint32_t nps = SIM_HARMONICS_MAX, nu = g->n_u;
    double *a = malloc((size_t)nps * nu * 2 * sizeof *a); /* a[k][i], then the slopes */
    if (!a)
        return -ENOMEM;
    double *ad = a + (size_t)nps * nu;
    double cosk[SIM_HARMONICS_MAX][SIM_HARMONICS_MAX];
    for (uint32_t k = 0; k < nps; k++)
        for (uint32_t j = 0; j < nps; j++)
            cosk[k][j] = cos(M_PI * (double)(k * j % (2 * (nps - 1))) / (nps - 1));
    double keep[SIM_HARMONICS_MAX] = {0};
    for (uint32_t i = 0; i < nu; i++) {
        double u = i * g->du, r = u * u, y[SIM_HARMONICS_MAX], d[SIM_HARMONICS_MAX];
        for (uint32_t j = 0; j < nps; j++)
            y[j] = sim_halo_phi_tilt(h, r, cosk[1][j], &d[j]);
        for (uint32_t k = 0; k < nps; k++) {
            double sy = 0.5 * (y[0] + cosk[k][nps - 1] * y[nps - 1]);
            double sd = 0.5 * (d[0] + cosk[k][nps - 1] * d[nps - 1]);
            for (uint32_t j = 1; j + 1 < nps; j++) {
                sy += cosk[k][j] * y[j];
                sd += cosk[k][j] * d[j];
            }
            double c = (k == 0 || k == nps - 1 ? 1.0 : 2.0) / (nps - 1);
            a[(size_t)k * nu + i] = c * sy;
            ad[(size_t)k * nu + i] = c * sd;
        }
        double mean = fabs(a[i]);
        for (uint32_t k = 1; k < nps; k++)
            if (mean > 0.0 && fabs(a[(size_t)k * nu + i]) / mean > keep[k])
                keep[k] = fabs(a[(size_t)k * nu + i]) / mean;
    }
    uint32_t nk = 1;
    for (uint32_t k = 1; k < nps; k++)
        if (keep[k] > SIM_HARMONIC_TOL)
            nk = k + 1;
    for (uint32_t k = 0; k < nk; k++)
        sim_grid_add_nodes(g, k, a + (size_t)k * nu, ad + (size_t)k * nu, 1.0);
    free(a);
    return 0;
}

int sim_halo_tabulate(struct sim_halo *h)
{
    if (h->scale_e_per_mm_us == 0.0)
        return 0; /* no scatterer: the grid stays empty */
    fill_theta_nodes(h);
    if (h->tilt_rad > 0.0)
        return tabulate_tilt(h);
    sim_grid_add_fn(&h->grid, 0, h->glass_mm > 0.0 ? src_glass : src_direct, h, 1.0);
    return 0;
}

double sim_halo_phi(const struct sim_halo *h, double r_mm)
{
    if (!(r_mm >= 0.0) || !isfinite(r_mm))
        return NAN;
    if (h->scale_e_per_mm_us == 0.0)
        return 0.0;
    double s = sqrt(r_mm) * h->grid.inv_du;
    if (!(s < (double)(h->grid.n_u - 1)) && h->tilt_rad == 0.0)
        return h->glass_mm > 0.0 ? sim_halo_phi_glass(h, r_mm, NULL) : sim_halo_phi_direct(h, r_mm, NULL);
    return sim_grid_phi_k(&h->grid, 0, r_mm);
}

double sim_halo_flux(const struct sim_halo *h, double r_mm)
{
    const struct sim_grid *g = &h->grid;
    double s = sqrt(r_mm) * g->inv_du;
    if (s <= (double)(g->n_u - 1) || h->tilt_rad > 0.0 || h->glass_mm > 0.0)
        return sim_grid_flux_k(g, 0, r_mm);
    /* past the grid (not used by the renderer): the grid's end plus the rest by quadrature */
    double r0 = g->r_grid_mm, f = sim_grid_flux_k(g, 0, r0);
    const double *x = g->gl->x[SIM_GL_MAX], *w = g->gl->w[SIM_GL_MAX];
    for (int i = 0; i < SIM_GL_MAX; i++)
        f += w[i] * (r_mm - r0) * sim_halo_phi_direct(h, r0 + (r_mm - r0) * x[i], NULL);
    return f;
}

void sim_halo_render(const struct sim_halo *h, double pixel_mm, uint32_t w, uint32_t hgt, double cx_px,
                     double cy_px, double *map)
{
    sim_grid_render(&h->grid, pixel_mm, w, hgt, cx_px, cy_px, 1.0, 0.0, map);
}

/* ---- direct spot ---- */

/* Int_0^u sqrt(a^2 - s^2) ds, 0 <= u <= a. */
static double chord_integral(double a, double u)
{
    double q = a * a - u * u;
    return 0.5 * (u * sqrt(q > 0.0 ? q : 0.0) + a * a * asin(u / a));
}

/* Area of the disc inside [0, x] x [0, y], x, y >= 0. */
static double quadrant_area(double a, double x, double y)
{
    double xm = x < a ? x : a, ym = y < a ? y : a;
    if (xm * xm + ym * ym <= a * a)
        return xm * ym;
    double uc = sqrt(a * a - ym * ym); /* where the circle crosses v = ym, uc < xm */
    return uc * ym + chord_integral(a, xm) - chord_integral(a, uc);
}

static double signed_quadrant_area(double a, double x, double y)
{
    double v = quadrant_area(a, fabs(x), fabs(y));
    return ((x < 0.0) != (y < 0.0)) ? -v : v;
}

double sim_disc_rect_area(double a, double x0, double x1, double y0, double y1)
{
    return signed_quadrant_area(a, x1, y1) - signed_quadrant_area(a, x0, y1) -
           signed_quadrant_area(a, x1, y0) + signed_quadrant_area(a, x0, y0);
}

void sim_spot_render(double d_e_per_us, double a_px, uint32_t w, uint32_t hgt, double cx_px,
                     double cy_px, double *map)
{
    double i0 = floor(cx_px - a_px), i1 = ceil(cx_px + a_px);
    double j0 = floor(cy_px - a_px), j1 = ceil(cy_px + a_px);
    if (i0 < 0.0)
        i0 = 0.0;
    if (j0 < 0.0)
        j0 = 0.0;
    if (i1 > w)
        i1 = w;
    if (j1 > hgt)
        j1 = hgt;
    const double k = d_e_per_us / (M_PI * a_px * a_px);
    for (double j = j0; j < j1; j += 1.0)
        for (double i = i0; i < i1; i += 1.0) {
            double area = sim_disc_rect_area(a_px, i - cx_px, i + 1.0 - cx_px, j - cy_px, j + 1.0 - cy_px);
            map[(size_t)j * w + (size_t)i] += k * area;
        }
}
