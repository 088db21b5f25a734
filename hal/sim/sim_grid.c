/* Radial profiles on a grid in u = sqrt(r) and their exact-enough integrals over pixels. Every
 * optical source that is (a sum of harmonics of) a function of the distance to the spot lands
 * here: the single-scattering halo (docs/PHYSICS.md "Exact geometry"), the tilted beam's harmonics,
 * the Monte Carlo tally and the glare. Sources add linearly, so one render serves them all. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "sim_internal.h"

int sim_grid_alloc(struct sim_grid *g, const struct sim_gl *gl, double du, double r_max_mm, uint32_t n_k_cap)
{
    memset(g, 0, sizeof *g);
    g->gl = gl;
    if (r_max_mm < 1.0)
        r_max_mm = 1.0;
    if (n_k_cap < 1)
        n_k_cap = 1;
    double nu = ceil(sqrt(r_max_mm) / du) + 2.0;
    if (nu > 1 << 17) {
        nu = 1 << 17;
        du = sqrt(r_max_mm) / (nu - 2.0);
    }
    g->n_u = (uint32_t)nu;
    g->du = du;
    g->inv_du = 1.0 / du;
    g->r_grid_mm = ((g->n_u - 1) * du) * ((g->n_u - 1) * du);
    g->n_k_cap = n_k_cap;
    g->n_k = 1;
    size_t n = (size_t)(g->n_u - 1) * n_k_cap;
    g->phi_c = calloc(n * 4, sizeof *g->phi_c);
    g->flux_c = calloc(n * 6, sizeof *g->flux_c);
    if (!g->phi_c || !g->flux_c) {
        sim_grid_free(g);
        return -ENOMEM;
    }
    return 0;
}

int sim_grid_alloc_like(struct sim_grid *g, const struct sim_grid *like, uint32_t n_k_cap)
{
    memset(g, 0, sizeof *g);
    g->gl = like->gl;
    g->n_u = like->n_u;
    g->du = like->du;
    g->inv_du = like->inv_du;
    g->r_grid_mm = like->r_grid_mm;
    g->n_k_cap = n_k_cap < 1 ? 1 : n_k_cap;
    g->n_k = 1;
    size_t n = (size_t)(g->n_u - 1) * g->n_k_cap;
    g->phi_c = calloc(n * 4, sizeof *g->phi_c);
    g->flux_c = calloc(n * 6, sizeof *g->flux_c);
    if (!g->phi_c || !g->flux_c) {
        sim_grid_free(g);
        return -ENOMEM;
    }
    return 0;
}

void sim_grid_free(struct sim_grid *g)
{
    free(g->phi_c);
    free(g->flux_c);
    g->phi_c = g->flux_c = NULL;
}

/* Adds the Hermite cubic of one interval (values y0, y, slopes m0, m per unit t) and its
 * integral F(t) = F_k + du Int_0^t Phi(s) (2 u_k + 2 du s) ds, a quintic. */
static void add_interval(struct sim_grid *g, uint32_t k, uint32_t i, double y0, double m0, double y, double m,
                         double *flux)
{
    const double du = g->du;
    double c[4];
    c[0] = y0;
    c[1] = m0;
    c[2] = 3.0 * (y - y0) - 2.0 * m0 - m;
    c[3] = 2.0 * (y0 - y) + m0 + m;
    double a = 2.0 * i * du, b = 2.0 * du;
    double d0 = a * c[0], d1 = a * c[1] + b * c[0], d2 = a * c[2] + b * c[1];
    double d3 = a * c[3] + b * c[2], d4 = b * c[3];
    double e[6];
    e[0] = *flux;
    e[1] = du * d0;
    e[2] = du * d1 / 2.0;
    e[3] = du * d2 / 3.0;
    e[4] = du * d3 / 4.0;
    e[5] = du * d4 / 5.0;
    *flux = e[0] + e[1] + e[2] + e[3] + e[4] + e[5];
    size_t at = (size_t)i * g->n_k_cap + k;
    double *pc = g->phi_c + 4 * at, *fc = g->flux_c + 6 * at;
    for (int q = 0; q < 4; q++)
        pc[q] += c[q];
    for (int q = 0; q < 6; q++)
        fc[q] += e[q];
}

static void mark(struct sim_grid *g, uint32_t k)
{
    g->nonzero = 1;
    if (k + 1 > g->n_k)
        g->n_k = k + 1;
}

void sim_grid_add_fn(struct sim_grid *g, uint32_t k, sim_radial_fn f, const void *ctx, double scale)
{
    if (k >= g->n_k_cap)
        return;
    const double du = g->du;
    double y0 = 0.0, m0 = 0.0, flux = 0.0;
    for (uint32_t i = 0; i < g->n_u; i++) {
        double u = i * du, d;
        double y = scale * f(ctx, u * u, &d);
        double m = du * 2.0 * u * (scale * d); /* dPhi/dt, t = (u - u_i) / du */
        if (i > 0)
            add_interval(g, k, i - 1, y0, m0, y, m, &flux);
        y0 = y;
        m0 = m;
    }
    mark(g, k);
}

void sim_grid_add_nodes(struct sim_grid *g, uint32_t k, const double *y, const double *dy_dr, double scale)
{
    if (k >= g->n_k_cap)
        return;
    const double du = g->du;
    double flux = 0.0;
    for (uint32_t i = 1; i < g->n_u; i++) {
        double u0 = (i - 1) * du, u1 = i * du;
        add_interval(g, k, i - 1, scale * y[i - 1], du * 2.0 * u0 * scale * dy_dr[i - 1], scale * y[i],
                     du * 2.0 * u1 * scale * dy_dr[i], &flux);
    }
    mark(g, k);
}

void sim_grid_add_grid(struct sim_grid *dst, const struct sim_grid *src, double scale)
{
    if (!src->nonzero || src->n_u != dst->n_u)
        return;
    uint32_t nk = src->n_k < dst->n_k_cap ? src->n_k : dst->n_k_cap;
    for (uint32_t i = 0; i + 1 < dst->n_u; i++)
        for (uint32_t k = 0; k < nk; k++) {
            const double *sp = src->phi_c + 4 * ((size_t)i * src->n_k_cap + k);
            const double *sf = src->flux_c + 6 * ((size_t)i * src->n_k_cap + k);
            double *dp = dst->phi_c + 4 * ((size_t)i * dst->n_k_cap + k);
            double *df = dst->flux_c + 6 * ((size_t)i * dst->n_k_cap + k);
            for (int q = 0; q < 4; q++)
                dp[q] += scale * sp[q];
            for (int q = 0; q < 6; q++)
                df[q] += scale * sf[q];
        }
    for (uint32_t k = 0; k < nk; k++)
        mark(dst, k);
}

double sim_grid_phi_k(const struct sim_grid *g, uint32_t k, double r_mm)
{
    double s = sqrt(r_mm) * g->inv_du;
    if (k >= g->n_k || !(s < (double)(g->n_u - 1)))
        return 0.0;
    uint32_t i = (uint32_t)s;
    double t = s - i;
    const double *c = g->phi_c + 4 * ((size_t)i * g->n_k_cap + k);
    return c[0] + t * (c[1] + t * (c[2] + t * c[3]));
}

double sim_grid_flux_k(const struct sim_grid *g, uint32_t k, double r_mm)
{
    if (k >= g->n_k)
        return 0.0;
    double s = sqrt(r_mm) * g->inv_du;
    uint32_t last = g->n_u - 2;
    uint32_t i = s < (double)last ? (uint32_t)s : last;
    double t = s - i;
    if (t > 1.0)
        t = 1.0;
    const double *e = g->flux_c + 6 * ((size_t)i * g->n_k_cap + k);
    return e[0] + t * (e[1] + t * (e[2] + t * (e[3] + t * (e[4] + t * e[5]))));
}

/* Sum over harmonics with T_k(c) = cos(k psi) by the Chebyshev recurrence (no trig). */
static inline double harmonic_sum(const double *c, uint32_t stride, uint32_t nk, double t, double cos_psi)
{
    double tk1 = 1.0, tk = cos_psi, sum = c[0] + t * (c[1] + t * (c[2] + t * c[3]));
    for (uint32_t k = 1; k < nk; k++) {
        const double *q = c + (size_t)k * stride;
        sum += tk * (q[0] + t * (q[1] + t * (q[2] + t * q[3])));
        double next = 2.0 * cos_psi * tk - tk1;
        tk1 = tk;
        tk = next;
    }
    return sum;
}

double sim_grid_phi(const struct sim_grid *g, double r_mm, double cos_psi)
{
    double s = sqrt(r_mm) * g->inv_du;
    if (!(s < (double)(g->n_u - 1)))
        return 0.0;
    uint32_t i = (uint32_t)s;
    return harmonic_sum(g->phi_c + 4 * (size_t)i * g->n_k_cap, 4, g->n_k, s - i, cos_psi);
}

static double grid_flux(const struct sim_grid *g, double r_mm, double cos_psi)
{
    if (g->n_k == 1)
        return sim_grid_flux_k(g, 0, r_mm);
    double s = sqrt(r_mm) * g->inv_du;
    uint32_t last = g->n_u - 2;
    uint32_t i = s < (double)last ? (uint32_t)s : last;
    double t = s - i;
    if (t > 1.0)
        t = 1.0;
    const double *e = g->flux_c + 6 * (size_t)i * g->n_k_cap;
    double tk1 = 1.0, tk = cos_psi, sum = 0.0;
    for (uint32_t k = 0; k < g->n_k; k++) {
        const double *q = e + 6 * (size_t)k;
        double v = q[0] + t * (q[1] + t * (q[2] + t * (q[3] + t * (q[4] + t * q[5]))));
        if (k == 0) {
            sum += v;
            continue;
        }
        sum += tk * v;
        double next = 2.0 * cos_psi * tk - tk1;
        tk1 = tk;
        tk = next;
    }
    return sum;
}

/* ---- pixel integration ---- */

/* Flux through the triangle (0,0), (sx a, 0), (sx a, sy b) (t_edge = 0) or (0,0), (0, sy a),
 * (sx b, sy a) (t_edge = 1), a > 0: in polar form (1/2pi) Int F(R(phi), psi(phi)) dphi; with
 * tan(phi) = sinh(t) the integrand F(a cosh t) / cosh t is smooth even when a -> 0. */
static double triangle_flux(const struct sim_grid *g, double a_mm, double b_mm, double tiny_mm, double sx,
                            double sy, int y_edge, double ax, double ay)
{
    if (a_mm <= tiny_mm || b_mm <= 0.0)
        return 0.0; /* a sliver: at most Phi(0) a ln(b/a) / 2pi, below 1e-7 of a pixel */
    double t_max = asinh(b_mm / a_mm);
    int panels = (int)ceil(t_max / 0.5);
    double len = t_max / panels, sum = 0.0;
    const double *x = g->gl->x[SIM_GL_MAX], *w = g->gl->w[SIM_GL_MAX];
    for (int p = 0; p < panels; p++)
        for (int i = 0; i < SIM_GL_MAX; i++) {
            double tt = (p + x[i]) * len, ch = cosh(tt);
            double f;
            if (g->n_k == 1) {
                f = sim_grid_flux_k(g, 0, a_mm * ch);
            } else {
                /* direction of the edge point: (1/cosh, tanh) along the edge's own axes */
                double e0 = 1.0 / ch, e1 = tanh(tt);
                double dx = y_edge ? sx * e1 : sx * e0, dy = y_edge ? sy * e0 : sy * e1;
                f = grid_flux(g, a_mm * ch, dx * ax + dy * ay);
            }
            sum += w[i] * f / ch;
        }
    return sum * len / (2.0 * M_PI);
}

/* Flux through the rectangle between the centre and the point (x, y), signed by the
 * quadrant, so that any rectangle is four of these (inclusion-exclusion). */
static double corner_flux(const struct sim_grid *g, double x_mm, double y_mm, double tiny_mm, double ax,
                          double ay)
{
    double a = fabs(x_mm), b = fabs(y_mm);
    double sx = x_mm < 0.0 ? -1.0 : 1.0, sy = y_mm < 0.0 ? -1.0 : 1.0;
    double v = triangle_flux(g, a, b, tiny_mm, sx, sy, 0, ax, ay) + triangle_flux(g, b, a, tiny_mm, sx, sy, 1, ax, ay);
    return ((x_mm < 0.0) != (y_mm < 0.0)) ? -v : v;
}

/* Phi and its first two r-derivatives from the grid (the Hermite cubic's own derivatives). */
static inline double phi_d2(const double *c, double inv_du, double u, double r_mm, double t, double *d1, double *d2)
{
    double du1 = (c[1] + t * (2.0 * c[2] + 3.0 * t * c[3])) * inv_du; /* dPhi/du */
    double du2 = (2.0 * c[2] + 6.0 * t * c[3]) * inv_du * inv_du;
    *d1 = du1 / (2.0 * u);
    *d2 = (du2 - du1 / u) / (4.0 * r_mm);
    return c[0] + t * (c[1] + t * (c[2] + t * c[3]));
}

static inline double phi_radial(const struct sim_grid *g, double r_mm)
{
    double s = sqrt(r_mm) * g->inv_du;
    if (!(s < (double)(g->n_u - 1)))
        return 0.0;
    uint32_t k = (uint32_t)s;
    double t = s - k;
    const double *c = g->phi_c + 4 * (size_t)k * g->n_k_cap;
    return c[0] + t * (c[1] + t * (c[2] + t * c[3]));
}

/* Rules by the pixel's nearest distance to the centre (px). On r^-3, the halo's steepest
 * fall, each rule's error is below 2e-6 relative beyond its radius (GL n: the n-point
 * tensor rule; far: the midpoint plus its Laplacian term, error ~ 0.5 / r^4). */
#define SIM_R_EXACT_PX 4.0 /* closer: the exact polar form above */
#define SIM_R_GL4_PX 8.0
#define SIM_R_GL3_PX 20.0
#define SIM_R_GL2_PX 32.0

void sim_grid_render(const struct sim_grid *g, double pixel_mm, uint32_t w, uint32_t hgt, double cx_px,
                     double cy_px, double ax, double ay, double *map)
{
    if (!g->nonzero)
        return;
    const double k_area = pixel_mm * pixel_mm / (2.0 * M_PI); /* Psi = Phi / (2 pi r) */
    const double h2_24 = pixel_mm * pixel_mm / 24.0;
    const double tiny_mm = 1e-9 * pixel_mm;
    const double r_grid_px = g->r_grid_mm / pixel_mm - 1.0; /* the far rule reads the grid only */
    const uint32_t nk = g->n_k, stride = g->n_k_cap;
    for (uint32_t j = 0; j < hgt; j++) {
        double y0 = j - cy_px, y1 = y0 + 1.0;
        double dy = y0 > 0.0 ? y0 : (y1 < 0.0 ? -y1 : 0.0);
        double *row = map + (size_t)j * w;
        for (uint32_t i = 0; i < w; i++) {
            double x0 = i - cx_px, x1 = x0 + 1.0;
            double dx = x0 > 0.0 ? x0 : (x1 < 0.0 ? -x1 : 0.0);
            double rmin2 = dx * dx + dy * dy;
            double v;
            if (rmin2 >= SIM_R_GL2_PX * SIM_R_GL2_PX && rmin2 < r_grid_px * r_grid_px) {
                /* Int over the pixel = Psi + (h^2/24) Lap Psi at the centre; for Psi_k =
                 * Phi_k cos(k psi) / (2 pi r), Lap Psi_k = (Phi_k''/r - Phi_k'/r^2 + (1 - k^2) Phi_k/r^3)
                 * cos(k psi) / (2 pi) */
                double px = x0 + 0.5, py = y0 + 0.5, rp = sqrt(px * px + py * py);
                double r_mm = rp * pixel_mm, ir = 1.0 / r_mm;
                double u = sqrt(r_mm), s = u * g->inv_du;
                uint32_t kk = (uint32_t)s;
                double t = s - kk;
                const double *c = g->phi_c + 4 * (size_t)kk * stride;
                double d1, d2, f = phi_d2(c, g->inv_du, u, r_mm, t, &d1, &d2);
                double acc = f + h2_24 * (d2 - ir * (d1 - ir * f));
                if (nk > 1) {
                    double cp = (px * ax + py * ay) / rp, tk1 = 1.0, tk = cp;
                    for (uint32_t k = 1; k < nk; k++) {
                        f = phi_d2(c + 4 * (size_t)k, g->inv_du, u, r_mm, t, &d1, &d2);
                        acc += tk * (f + h2_24 * (d2 - ir * (d1 - ir * (1.0 - (double)k * k) * f)));
                        double next = 2.0 * cp * tk - tk1;
                        tk1 = tk;
                        tk = next;
                    }
                }
                v = k_area * ir * acc;
            } else if (rmin2 >= SIM_R_EXACT_PX * SIM_R_EXACT_PX) {
                int n = rmin2 >= SIM_R_GL3_PX * SIM_R_GL3_PX ? 2
                        : rmin2 >= SIM_R_GL4_PX * SIM_R_GL4_PX ? 3 : 4;
                const double *gx = g->gl->x[n], *gw = g->gl->w[n];
                v = 0.0;
                for (int b = 0; b < n; b++) {
                    double yy = y0 + gx[b], s = 0.0;
                    for (int a = 0; a < n; a++) {
                        double xx = x0 + gx[a];
                        double rr = sqrt(xx * xx + yy * yy), r_mm = rr * pixel_mm;
                        double f = nk == 1 ? phi_radial(g, r_mm) : sim_grid_phi(g, r_mm, (xx * ax + yy * ay) / rr);
                        s += gw[a] * f / r_mm;
                    }
                    v += gw[b] * s;
                }
                v *= k_area;
            } else {
                double p = pixel_mm;
                v = corner_flux(g, x1 * p, y1 * p, tiny_mm, ax, ay) - corner_flux(g, x0 * p, y1 * p, tiny_mm, ax, ay) -
                    corner_flux(g, x1 * p, y0 * p, tiny_mm, ax, ay) + corner_flux(g, x0 * p, y0 * p, tiny_mm, ax, ay);
            }
            row[i] += v;
        }
    }
}
