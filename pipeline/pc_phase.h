/* Phase-function models: what the pipeline fits and the simulator renders (docs/PHYSICS.md
 * "Geometry"). The one pipeline header the HAL may include. */
#ifndef PC_PHASE_H
#define PC_PHASE_H

#include <stdint.h>

typedef enum { PC_PHASE_HG = 0, PC_PHASE_TTHG = 1, PC_PHASE_TABLE = 2 } pc_phase_kind;

/* p is normalised so that its integral over the sphere is 4*pi. Two-term HG:
 * p = w * HG(g) + (1 - w) * HG(g2). A table holds n points (theta_rad ascending, p > 0),
 * interpolated linearly in log p; the caller owns both arrays and normalises them. */
typedef struct {
    pc_phase_kind kind;
    double g, g2, w;
    const double *table_theta_rad, *table_p;
    uint32_t table_n;
} pc_phase;

double pc_hg(double g, double cos_theta);
double pc_phase_eval(const pc_phase *ph, double theta_rad);
/* Integral of p over the sphere (4*pi for a normalised model); 2000-node Gauss-Legendre in theta. */
double pc_phase_sphere_integral(const pc_phase *ph);

#endif
