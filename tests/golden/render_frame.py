#!/usr/bin/python3
"""Independent forward model for the pipeline's golden test (numpy/scipy, shares no code with
hal/sim): Phi(r) by Simpson quadrature of the exact integral of docs/PHYSICS.md "Exact geometry",
Psi = Phi / (2 pi r), each pixel the 2x2 Gauss-Legendre mean of Psi, plus a uniform disc for
the direct spot. Writes frame.f32 (little-endian float32, row-major) and truth.csv.

usage: render_frame.py OUTDIR W H CX CY PIXEL_MM DEPTH_MM SS ST P0 MEDIUM...
       MEDIUM: hg G | tthg G1 G2 W
"""
import sys, os
import numpy as np
from scipy import integrate

out, W, H, cx, cy, pix, Z, ss, st, P0 = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), *map(float, sys.argv[4:11])
med = sys.argv[11:]

def hg(g, c):
    return (1 - g * g) / (1 + g * g - 2 * g * c) ** 1.5

if med[0] == "hg":
    p = lambda c: hg(float(med[1]), c)
elif med[0] == "tthg":
    g1, g2, w = map(float, med[1:4])
    p = lambda c: w * hg(g1, c) + (1 - w) * hg(g2, c)
else:
    sys.exit("medium must be hg or tthg")

rmax = np.hypot(W, H) * pix
r = np.concatenate([np.geomspace(1e-4, 0.5, 400), np.linspace(0.5, rmax + 1, 6000)[1:]])
phi = np.empty_like(r)
for i, rr in enumerate(r):
    tt = np.linspace(np.arctan(rr / Z), np.pi / 2, 4001)
    f = p(np.cos(tt)) * np.cos(tt) * np.exp(-st * rr * np.tan(tt / 2))
    phi[i] = P0 * ss * np.exp(-st * Z) / 2 * integrate.simpson(f, x=tt)
psi = phi / (2 * np.pi * r)          # per mm^2
lr, lpsi = np.log(r), np.log(psi)
img = np.zeros((H, W))
ys = np.arange(H)[:, None] + 0.5
xs = np.arange(W)[None, :] + 0.5
for a in (-0.2886751345948129, 0.2886751345948129):
    for b in (-0.2886751345948129, 0.2886751345948129):
        R = np.hypot(xs + a - cx, ys + b - cy) * pix
        img += 0.25 * np.exp(np.interp(np.log(R + 1e-12), lr, lpsi))
img *= pix * pix
spot_r = 0.2 / pix
inside = np.hypot(xs - cx, ys - cy) < spot_r
img[inside] += P0 * np.exp(-st * Z) / inside.sum()
os.makedirs(out, exist_ok=True)
img.astype("<f4").tofile(os.path.join(out, "frame.f32"))
th = np.arange(0.1, 60.0, 0.05)
np.savetxt(os.path.join(out, "truth.csv"), np.c_[th, p(np.cos(np.radians(th)))], delimiter=",",
           header="theta_deg,p", comments="", fmt="%.10g")
