#!/usr/bin/python3
"""make bench-pyfai: pyFAI on the analytic frame bench_bin wrote, beside our binning's times
(DIR/ours.tsv). pyFAI's CPU methods without pixel splitting are timed and the fastest is the
reference; its exact ("full") splitting is in the table for its accuracy. Medians of RUNS.
Per-bin golden values from the profile's closed-form integral, computed here on its own:
sum_k = pi A a^2 ln((a^2 + r_{k+1}^2) / (a^2 + r_k^2)), mean_k = sum_k / (pi (r_{k+1}^2 - r_k^2)).
Usage: bench_pyfai.py DIR"""
import math
import os
import sys
import time

import numpy as np

# the frame of tests/bench_frame.h
W, H, CX, CY, R_MAX, A_DN, WIDTH_PX = 2028, 1520, 1001.3, 772.6, 747.0, 60000.0, 60.0
RUNS = 7
BINS = (64, 256, 1024)
# pyFAI's CPU engines without splitting (the fastest is the reference) and its exact splitting
FAST_METHODS = [("no", "histogram", "cython"), ("no", "csr", "cython"), ("no", "lut", "cython")]
FULL_METHOD = ("full", "csr", "cython")


def golden(bins):
    edges = np.linspace(0.0, R_MAX, bins + 1)
    a2 = WIDTH_PX * WIDTH_PX
    sums = math.pi * A_DN * a2 * np.log((a2 + edges[1:] ** 2) / (a2 + edges[:-1] ** 2))
    return sums, sums / (math.pi * (edges[1:] ** 2 - edges[:-1] ** 2))


def rms_rel(x, ref, lo=0):
    """RMS relative error over the bins from lo on."""
    return float(np.sqrt(np.mean(((x[lo:] - ref[lo:]) / ref[lo:]) ** 2)))


# pyFAI's splitting errs most in its innermost bins: the RMS is also given beyond r = 10 px
R_INNER_PX = 10.0


def first_outer_bin(bins):
    return int(math.ceil(R_INNER_PX / (R_MAX / bins)))


def time_pyfai(ai, frame, dark, bins, method):
    # one bin more than asked, dropped after: pyFAI's splitting puts the parts of pixels beyond
    # the range's end into its last bin (+22 % at 256 bins)
    kw = dict(npt=bins + 1, unit="r_mm", radial_range=(0.0, R_MAX * (bins + 1) / bins),
              method=method, dark=dark, correctSolidAngle=False, polarization_factor=None)
    t0 = time.perf_counter()
    res = ai.integrate1d(frame, **kw)  # builds the engine (the setup) and integrates once
    first = time.perf_counter() - t0
    times = []
    for _ in range(RUNS):
        t0 = time.perf_counter()
        res = ai.integrate1d(frame, **kw)
        times.append(time.perf_counter() - t0)
    per_frame = float(np.median(times))
    return max(first - per_frame, 0.0), per_frame, res


def main():
    d = sys.argv[1]
    try:
        import pyFAI
        from pyFAI.azimuthalIntegrator import AzimuthalIntegrator
        from pyFAI.detectors import Detector
    except ImportError as e:
        sys.exit("bench_pyfai: pyFAI not importable (%s): apt-get install python3-pyfai" % e)
    frame = np.fromfile(os.path.join(d, "frame.u16"), dtype=np.uint16).reshape(H, W)
    dark = np.fromfile(os.path.join(d, "dark.u16"), dtype=np.uint16).reshape(H, W)
    frame_f, dark_f = frame.astype(np.float32), dark.astype(np.float32)
    ours = []
    with open(os.path.join(d, "ours.tsv")) as fp:
        for line in fp:
            f = line.rstrip("\n").split("\t")
            ours.append(dict(method=f[1], bins=int(f[2]), threads=f[3], setup=float(f[4]),
                             frame_s=float(f[5]), plain_s=float(f[6]),
                             sums=np.array([float(v) for v in f[7].split(",")]),
                             counts=np.array([float(v) for v in f[8].split(",")])))
    # 1 mm pixels and the radius in the detector plane: r_mm is the radius in pixels; the PONI
    # (the beam's foot) at the centre, pixel (i, j) covering [i, i+1) x [j, j+1) as ours
    det = Detector(pixel1=1e-3, pixel2=1e-3, max_shape=(H, W))
    ai = AzimuthalIntegrator(dist=1.0, poni1=CY * 1e-3, poni2=CX * 1e-3, detector=det)
    threads = os.environ.get("OMP_NUM_THREADS", str(os.cpu_count()))
    mpix = W * H / 1e6
    print("binning the analytic %dx%d frame (I = A / (1 + (r/a)^2), A %.0f DN, a %.0f px, dark "
          "subtracted, r < %.0f px), pyFAI %s through /usr/bin/python3, GLIBC_TUNABLES=%s; "
          "medians of %d (ours: 9 interleaved with the plain sum); wall time"
          % (W, H, A_DN, WIDTH_PX, R_MAX, pyFAI.version, os.environ.get("GLIBC_TUNABLES", "unset"),
             RUNS))
    print("| method | bins | threads | setup s | ms per frame | Mpix/s | ratio to pyFAI's fastest "
          "| ratio to the plain sum | RMS rel. error of sums | ... beyond r = %g px | RMS rel. error of means |"
          % R_INNER_PX)
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for bins in BINS:
        gs, gm = golden(bins)
        lo = first_outer_bin(bins)
        rows = []
        for m in FAST_METHODS + [FULL_METHOD]:
            try:
                setup, per, res = time_pyfai(ai, frame_f, dark_f, bins, m)
            except Exception as e:  # a method this pyFAI lacks: said, not hidden
                print("| pyFAI %s | %d | - | - | - | - | - | - | failed: %s | |" % ("/".join(m), bins, e))
                continue
            sums = np.asarray(res.sum_signal).reshape(-1)[:bins] if res.sum_signal is not None else None
            rows.append(("pyFAI " + "/".join(m), m, setup, per, sums, np.asarray(res.intensity)[:bins]))
        fast = [r for r in rows if r[1] in FAST_METHODS]
        if not fast:
            sys.exit("bench_pyfai: no pyFAI CPU method ran")
        t_ref = min(r[3] for r in fast)
        plain = [o["plain_s"] for o in ours if o["bins"] == bins][0]
        for name, m, setup, per, sums, means in rows:
            tag = " (fastest)" if m in FAST_METHODS and per == t_ref else ""
            es = "%.2e" % rms_rel(sums, gs) if sums is not None else "n/a"
            eo = "%.2e" % rms_rel(sums, gs, lo) if sums is not None else "n/a"
            print("| %s%s | %d | %s | %.3f | %.2f | %.0f | %.2f | %.1f | %s | %s | %.2e |"
                  % (name, tag, bins, threads, setup, 1e3 * per, mpix / per, per / t_ref,
                     per / plain, es, eo, rms_rel(means, gm)))
        for o in [o for o in ours if o["bins"] == bins]:
            means = o["sums"] / np.maximum(o["counts"], 1e-300)  # counts, or the exact areas
            print("| ours: %s | %d | %s | %.3f | %.2f | %.0f | %.2f | %.1f | %.2e | %.2e | %.2e |"
                  % (o["method"], bins, o["threads"], o["setup"], 1e3 * o["frame_s"],
                     mpix / o["frame_s"], o["frame_s"] / t_ref, o["frame_s"] / o["plain_s"],
                     rms_rel(o["sums"], gs), rms_rel(o["sums"], gs, lo), rms_rel(means, gm)))
        print("| plain sum of frame - dark (ours' baseline) | %d | 1 | 0 | %.2f | %.0f | %.2f | 1.0 | | | |"
              % (bins, 1e3 * plain, mpix / plain, plain / t_ref))
    print("(ratio to pyFAI's fastest below 1: faster than pyFAI; pixel-centre binning's sums err "
          "by the annuli's pixelisation, which exact splitting and the exact annular flux remove; "
          "ours' setup: the annuli's exact geometry, once per geometry)")


if __name__ == "__main__":
    main()
