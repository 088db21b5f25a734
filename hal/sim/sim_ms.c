/* Multiple scattering by Monte Carlo photon transport through the slab (docs/PHYSICS.md "Limits to
 * report"): a pencil beam enters at the top, free paths are exponential in st, each collision
 * keeps the share ss/st of the weight (implicit capture) and turns the photon by the scene's
 * phase function. Two standard variance reductions keep it unbiased: every flight is forced to
 * collide inside the slab (weight times the collision probability) and, before that, the
 * expected escape through the bottom (weight times e^{-st s_exit}) is tallied where it lands.
 * Order 0 is the direct beam (the spot stage renders it), order 1 is what single scattering
 * renders exactly; orders >= ms_min_order are tallied into radial bins of ms_bin_mm. Memory is
 * allocated by sim_ms_alloc (bench creation); the run itself allocates nothing. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "sim_internal.h"

static sim_photon_progress_fn photon_progress;
static void *photon_progress_ctx;

void sim_set_photon_progress(sim_photon_progress_fn fn, void *ctx)
{
    photon_progress = fn;
    photon_progress_ctx = ctx;
}

/* ---- phase-function sampling ---- */

#define SIM_CDF_SUB 16        /* fine nodes per table interval */
#define SIM_CDF_MAX (1u << 16)

int sim_sampler_init(struct sim_phase_sampler *s, const pc_phase *ph)
{
    memset(s, 0, sizeof *s);
    s->kind = ph->kind;
    s->g = ph->g;
    s->g2 = ph->g2;
    s->w = ph->w;
    if (ph->kind != PC_PHASE_TABLE)
        return 0;
    /* inverse CDF of theta on a fine grid: each table interval cut in SIM_CDF_SUB, the mass of
     * each piece 2 pi Int p sin(theta) by 4-point Gauss-Legendre */
    uint32_t sub = SIM_CDF_SUB;
    while ((ph->table_n - 1) * sub + 1 > SIM_CDF_MAX && sub > 1)
        sub /= 2;
    uint32_t n = (ph->table_n - 1) * sub + 1;
    s->theta = malloc(n * sizeof *s->theta);
    s->cdf = malloc(n * sizeof *s->cdf);
    if (!s->theta || !s->cdf) {
        sim_sampler_free(s);
        return -ENOMEM;
    }
    static const double x4[4] = {0.0694318442029737, 0.3300094782075719, 0.6699905217924281, 0.9305681557970263};
    static const double w4[4] = {0.1739274225687269, 0.3260725774312731, 0.3260725774312731, 0.1739274225687269};
    s->theta[0] = ph->table_theta_rad[0];
    s->cdf[0] = 0.0;
    uint32_t m = 1;
    for (uint32_t i = 0; i + 1 < ph->table_n; i++) {
        double a = ph->table_theta_rad[i], b = ph->table_theta_rad[i + 1];
        for (uint32_t k = 0; k < sub; k++) {
            double lo = a + (b - a) * k / sub, hi = a + (b - a) * (k + 1) / sub, mass = 0.0;
            for (int q = 0; q < 4; q++) {
                double th = lo + (hi - lo) * x4[q];
                mass += w4[q] * (hi - lo) * pc_phase_eval(ph, th) * sin(th);
            }
            s->theta[m] = hi;
            s->cdf[m] = s->cdf[m - 1] + mass;
            m++;
        }
    }
    for (uint32_t i = 1; i < m; i++)
        s->cdf[i] /= s->cdf[m - 1];
    s->n = m;
    return 0;
}

void sim_sampler_free(struct sim_phase_sampler *s)
{
    free(s->theta);
    free(s->cdf);
    s->theta = s->cdf = NULL;
}

/* HG by its closed-form inverse CDF (cos theta = (1 + g^2 - ((1 - g^2) / (1 - g + 2 g U))^2) / 2g). */
static double hg_cos(double g, double u)
{
    if (fabs(g) < 1e-6)
        return 2.0 * u - 1.0;
    double t = (1.0 - g * g) / (1.0 - g + 2.0 * g * u);
    double c = (1.0 + g * g - t * t) / (2.0 * g);
    return c < -1.0 ? -1.0 : (c > 1.0 ? 1.0 : c);
}

double sim_sampler_cos(const struct sim_phase_sampler *s, struct sim_rng *r)
{
    switch (s->kind) {
    case PC_PHASE_HG:
        return hg_cos(s->g, sim_rng_uniform(r));
    case PC_PHASE_TTHG: {
        /* a mixture: pick the term by its weight, then sample it */
        double pick = sim_rng_uniform(r);
        return hg_cos(pick < s->w ? s->g : s->g2, sim_rng_uniform(r));
    }
    case PC_PHASE_TABLE: {
        double u = sim_rng_uniform(r);
        uint32_t lo = 0, hi = s->n - 1;
        while (hi - lo > 1) {
            uint32_t mid = lo + (hi - lo) / 2;
            if (s->cdf[mid] <= u)
                lo = mid;
            else
                hi = mid;
        }
        double span = s->cdf[hi] - s->cdf[lo];
        double f = span > 0.0 ? (u - s->cdf[lo]) / span : 0.5;
        return cos(s->theta[lo] + f * (s->theta[hi] - s->theta[lo]));
    }
    }
    return 1.0;
}

/* ---- transport ---- */

#define SIM_MS_EVENTS 256      /* tallies one photon may hold before they are summed in */
#define SIM_MS_ROULETTE_W 1e-3 /* below this weight a photon plays Russian roulette ... */
#define SIM_MS_ROULETTE_P 0.1  /* ... and survives with this chance, its weight divided by it */

int sim_ms_alloc(struct sim_ms *m, const struct sim_scene *s, const pc_phase *ph, double r_max_mm)
{
    memset(m, 0, sizeof *m);
    m->photons = s->ms_photons;
    m->min_order = s->ms_min_order;
    m->max_order = s->ms_max_order;
    m->bin_mm = s->ms_bin_mm;
    double nb = ceil(r_max_mm / m->bin_mm);
    m->n_bins = nb < 1.0 ? 1u : (uint32_t)nb;
    m->ev_cap = SIM_MS_EVENTS;
    m->sum_w = calloc(m->n_bins, sizeof *m->sum_w);
    m->sum_w2 = calloc(m->n_bins, sizeof *m->sum_w2);
    m->bin_e = calloc(m->n_bins, sizeof *m->bin_e);
    m->bin_err = calloc(m->n_bins, sizeof *m->bin_err);
    m->ev_bin = malloc(m->ev_cap * sizeof *m->ev_bin);
    m->ev_w = malloc(m->ev_cap * sizeof *m->ev_w);
    if (!m->sum_w || !m->sum_w2 || !m->bin_e || !m->bin_err || !m->ev_bin || !m->ev_w ||
        sim_sampler_init(&m->sampler, ph) != 0) {
        sim_ms_free(m);
        return -ENOMEM;
    }
    return 0;
}

void sim_ms_free(struct sim_ms *m)
{
    free(m->sum_w);
    free(m->sum_w2);
    free(m->bin_e);
    free(m->bin_err);
    free(m->ev_bin);
    free(m->ev_w);
    m->sum_w = m->sum_w2 = m->bin_e = m->bin_err = m->ev_w = NULL;
    m->ev_bin = NULL;
    sim_sampler_free(&m->sampler);
}

/* One photon's tallies, same bins merged, go in as one sample per bin (so the spread of the
 * photons gives each bin's error even when a photon lands there twice). */
static void flush_events(struct sim_ms *m, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++) {
        if (m->ev_w[i] == 0.0)
            continue;
        double w = m->ev_w[i];
        for (uint32_t j = i + 1; j < n; j++)
            if (m->ev_bin[j] == m->ev_bin[i]) {
                w += m->ev_w[j];
                m->ev_w[j] = 0.0;
            }
        m->sum_w[m->ev_bin[i]] += w;
        m->sum_w2[m->ev_bin[i]] += w * w;
    }
}

/* New direction at cos(theta) = mu from u, azimuth uniform (the pair (cos, sin) of the azimuth
 * from a point drawn in the unit disc: no trigonometry). */
static void turn(double *u, double mu, struct sim_rng *r)
{
    double a, b, q;
    do {
        a = 2.0 * sim_rng_uniform(r) - 1.0;
        b = 2.0 * sim_rng_uniform(r) - 1.0;
        q = a * a + b * b;
    } while (q >= 1.0 || q == 0.0);
    double cp = (a * a - b * b) / q, sp = 2.0 * a * b / q;
    double st = sqrt(fmax(0.0, 1.0 - mu * mu));
    double ux = u[0], uy = u[1], uz = u[2], n[3];
    if (fabs(uz) > 0.99999) {
        n[0] = st * cp;
        n[1] = st * sp;
        n[2] = uz > 0.0 ? mu : -mu;
    } else {
        double t = sqrt(1.0 - uz * uz);
        n[0] = st * (ux * uz * cp - uy * sp) / t + ux * mu;
        n[1] = st * (uy * uz * cp + ux * sp) / t + uy * mu;
        n[2] = -st * cp * t + uz * mu;
    }
    double len = 1.0 / sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    u[0] = n[0] * len;
    u[1] = n[1] * len;
    u[2] = n[2] * len;
}

void sim_ms_run(struct sim_ms *m, const struct sim_ms_geometry *geo)
{
    if (m->done)
        return;
    m->done = 1;
    memset(m->sum_w, 0, m->n_bins * sizeof *m->sum_w);
    memset(m->sum_w2, 0, m->n_bins * sizeof *m->sum_w2);
    memset(m->order_w, 0, sizeof m->order_w);
    memset(m->order_w2, 0, sizeof m->order_w2);
    const double z_mm = geo->depth_mm, st = geo->st_per_mm;
    memset(m->bin_e, 0, m->n_bins * sizeof *m->bin_e);
    memset(m->bin_err, 0, m->n_bins * sizeof *m->bin_err);
    if (!(geo->ss_per_mm > 0.0) || m->photons == 0)
        return;
    const double albedo = geo->ss_per_mm / st, inv_bin = 1.0 / m->bin_mm;
    const double stau = sin(geo->tilt_rad), ctau = cos(geo->tilt_rad);
    const double gk = geo->glass_mm > 0.0 ? geo->n_ratio : 0.0, gt = geo->glass_mm;
    struct sim_rng rng;
    sim_rng_seed(&rng, m->seed);
    double po[SIM_MS_ORDERS];
    for (uint64_t ph = 0; ph < m->photons; ph++) {
        if (photon_progress && (ph & 0xffffu) == 0 && ph > 0)
            photon_progress(photon_progress_ctx, ph, m->photons);
        /* the beam meets the screen at the origin; it enters the top at -Z tan(tau) along the azimuth */
        double p[3] = {-z_mm * stau / ctau * geo->az_x, -z_mm * stau / ctau * geo->az_y, z_mm};
        double u[3] = {stau * geo->az_x, stau * geo->az_y, -ctau};
        double w = 1.0;
        uint32_t order = 0, nev = 0, top_order = 0;
        memset(po, 0, sizeof po);
        for (;;) {
            double s_exit = u[2] < 0.0 ? p[2] / -u[2] : (u[2] > 0.0 ? (z_mm - p[2]) / u[2] : INFINITY);
            double esc = isfinite(s_exit) ? exp(-st * s_exit) : 0.0;
            if (order >= 1 && u[2] < 0.0) {
                double we = w * esc;
                uint32_t oi = order < SIM_MS_ORDERS ? order : SIM_MS_ORDERS - 1;
                po[oi] += we;
                top_order = oi > top_order ? oi : top_order;
                if (order >= m->min_order) {
                    double x = p[0] + s_exit * u[0], y = p[1] + s_exit * u[1];
                    if (gk > 0.0) {
                        /* Snell at the medium/glass face: sideways t tan(theta_g) more */
                        double s2 = u[0] * u[0] + u[1] * u[1];
                        double k = gt * gk / sqrt(1.0 - gk * gk * s2);
                        x += k * u[0];
                        y += k * u[1];
                    }
                    double rb = sqrt(x * x + y * y) * inv_bin;
                    if (rb < (double)m->n_bins) {
                        if (nev == m->ev_cap) {
                            flush_events(m, nev);
                            nev = 0;
                        }
                        m->ev_bin[nev] = (uint32_t)rb;
                        m->ev_w[nev] = we;
                        nev++;
                    }
                }
            }
            if (order >= m->max_order)
                break;
            /* forced collision inside the slab: s from the truncated exponential */
            double pc = 1.0 - esc;
            w *= pc;
            double s = -log1p(-sim_rng_uniform(&rng) * pc) / st;
            p[0] += s * u[0];
            p[1] += s * u[1];
            p[2] += s * u[2];
            order++;
            w *= albedo;
            if (w < SIM_MS_ROULETTE_W) {
                if (sim_rng_uniform(&rng) >= SIM_MS_ROULETTE_P)
                    break;
                w /= SIM_MS_ROULETTE_P;
            }
            turn(u, sim_sampler_cos(&m->sampler, &rng), &rng);
        }
        flush_events(m, nev);
        for (uint32_t k = 1; k <= top_order; k++) {
            m->order_w[k] += po[k];
            m->order_w2[k] += po[k] * po[k];
        }
    }
    if (photon_progress)
        photon_progress(photon_progress_ctx, m->photons, m->photons);
    /* per bin: the mean over photons and its standard error, in e-/us */
    const double n = (double)m->photons, p0 = geo->power_e_per_us;
    for (uint32_t k = 0; k < m->n_bins; k++) {
        double mean = m->sum_w[k] / n, var = m->sum_w2[k] / n - mean * mean;
        m->bin_e[k] = p0 * mean;
        m->bin_err[k] = n > 1.0 && var > 0.0 ? p0 * sqrt(var / (n - 1.0)) : 0.0;
    }
}

/* The tally as a profile at unit scale (bin_e is in e-/us once the bench has scaled it):
 * Phi per mm at the bin centres, linear between them, extrapolated to r = 0 (never below 0). */
double sim_ms_phi(const void *ctx, double r_mm, double *dphi_dr)
{
    const struct sim_ms *m = ctx;
    double x = r_mm / m->bin_mm - 0.5;
    *dphi_dr = 0.0;
    if (m->n_bins < 2)
        return m->bin_e[0] / m->bin_mm;
    uint32_t k = x < 0.0 ? 0u : (uint32_t)x;
    if (k >= m->n_bins - 1)
        return m->bin_e[m->n_bins - 1] / m->bin_mm;
    double a = m->bin_e[k] / m->bin_mm, b = m->bin_e[k + 1] / m->bin_mm;
    double v = a + (b - a) * (x - k);
    if (v <= 0.0)
        return 0.0;
    *dphi_dr = (b - a) / m->bin_mm;
    return v;
}
