#!/usr/bin/python3
"""Golden annular flux Phi(r) for tests/test_sim.c, computed independently of the simulator.

The simulator integrates over the scattering angle (docs/PHYSICS.md "Exact geometry"). This script
integrates the original physical integral over the scattering height h instead:

    Phi(r) = Int_0^Z dh  P0 ss e^{-st (Z-h)}  e^{-st h / cos th}  p(th) / (4 pi)
                         * 2 pi sin(th) * dth/dr,        th = atan(r / h),  dth/dr = h / (h^2 + r^2)

(beam attenuated down to height h, scattered into angle th, attenuated along the slant path
h / cos th = sqrt(h^2 + r^2) to the screen). P0 = 1 e-/us. Each h-range between the heights
where th crosses a geometric ladder of angles is integrated with scipy's adaptive quad; a
second pass with a finer ladder must agree, which bounds the error of the golden values.

Run: /usr/bin/python3 tests/golden/gen_sim_phi.py   (writes tests/golden/sim_phi.csv)
"""
import math
import os
import sys

import numpy as np
from scipy import integrate

# case, kind (0 HG, 1 TTHG), g1, g2, w, ss_per_mm, st_per_mm, depth_mm
CASES = [
    (0, 0, 0.6, 0.0, 1.0, 0.004, 0.0045, 50.0),
    (1, 0, 0.9, 0.0, 1.0, 0.004, 0.0045, 50.0),
    (2, 0, 0.99, 0.0, 1.0, 0.004, 0.0045, 50.0),
    (3, 0, 0.0, 0.0, 1.0, 0.004, 0.0045, 50.0),      # isotropic
    (4, 1, 0.95, -0.3, 0.9, 0.004, 0.0045, 50.0),    # two-term HG
    (5, 0, 0.9, 0.0, 1.0, 0.004, 0.004, 50.0),       # st = ss
    (6, 0, 0.9, 0.0, 1.0, 0.008, 0.03, 50.0),        # strong slant attenuation
    (7, 0, 0.99, 0.0, 1.0, 0.002, 0.02, 50.0),
    (8, 1, 0.8, 0.2, 0.5, 0.005, 0.006, 20.0),       # shallow tank
]
RADII_MM = np.geomspace(0.05, 60.0, 36)


def hg(g, c):
    d = 1.0 + g * g - 2.0 * g * c
    return (1.0 - g * g) / (d * math.sqrt(d))


def phase(kind, g1, g2, w, c):
    if kind == 0:
        return hg(g1, c)
    return w * hg(g1, c) + (1.0 - w) * hg(g2, c)


def phi(r, kind, g1, g2, w, ss, st, z, ladder_ratio):
    def f(h):
        rho = math.hypot(h, r)          # slant path from height h to radius r
        c = h / rho                     # cos th
        s = r / rho                     # sin th
        dth_dr = h / (rho * rho)
        p = phase(kind, g1, g2, w, c)
        return ss * math.exp(-st * (z - h)) * math.exp(-st * rho) * p / (4 * math.pi) \
            * 2 * math.pi * s * dth_dr

    # heights where th = atan(r/h) crosses a geometric ladder of angles (fine near the peak)
    ths = [1e-5]
    while ths[-1] < math.pi / 2:
        ths.append(ths[-1] * ladder_ratio)
    cuts = sorted({0.0, z} | {r / math.tan(t) for t in ths if 0 < r / math.tan(t) < z})
    total = 0.0
    for a, b in zip(cuts[:-1], cuts[1:]):
        v, _ = integrate.quad(f, a, b, epsabs=0.0, epsrel=1e-13, limit=400)
        total += v
    return total


def main():
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "sim_phi.csv")
    worst = 0.0
    rows = []
    for case in CASES:
        cid, kind, g1, g2, w, ss, st, z = case
        for r in RADII_MM:
            a = phi(r, kind, g1, g2, w, ss, st, z, 1.25)
            b = phi(r, kind, g1, g2, w, ss, st, z, 1.1)
            worst = max(worst, abs(a - b) / abs(b))
            rows.append((cid, kind, g1, g2, w, ss, st, z, r, b))
    if worst > 1e-10:
        sys.exit("gen_sim_phi: the two ladders disagree by %.2e, expected below 1e-10" % worst)
    with open(out, "w") as fh:
        fh.write("case,kind,g1,g2,w,ss_per_mm,st_per_mm,depth_mm,r_mm,phi_e_per_mm_us\n")
        for row in rows:
            fh.write("%d,%d,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n" % row)
    print("gen_sim_phi: %d rows to %s, self-consistency %.2e" % (len(rows), out, worst))


if __name__ == "__main__":
    main()
