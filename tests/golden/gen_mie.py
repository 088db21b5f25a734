#!/usr/bin/python3
"""Mie scattering by a homogeneous sphere, written from the textbook series (numpy/scipy only,
no code shared with the project): C. F. Bohren and D. R. Huffman, "Absorption and Scattering of
Light by Small Particles" (Wiley 1983), chapter 4 and appendix A (BHMIE):

  a_n = ((D_n(mx)/m + n/x) psi_n(x) - psi_{n-1}(x)) / ((D_n(mx)/m + n/x) xi_n(x) - xi_{n-1}(x))
  b_n = ((m D_n(mx) + n/x) psi_n(x) - psi_{n-1}(x)) / ((m D_n(mx) + n/x) xi_n(x) - xi_{n-1}(x))

with the logarithmic derivative D_n(z) = psi_n'(z)/psi_n(z) by downward recursion
D_{n-1} = n/z - 1/(D_n + n/z) from n = max(n_stop, |mx|) + 10 |mx|^(1/3) + 15 (stable for any m),
psi_n (Riccati-Bessel) and chi_n upward (stable for real x up to n_stop = x + 4 x^(1/3) + 2),
xi_n = psi_n - i chi_n, and the amplitudes

  S1 = sum (2n+1)/(n(n+1)) (a_n pi_n + b_n tau_n),  S2 = sum (2n+1)/(n(n+1)) (a_n tau_n + b_n pi_n)

from pi_n = ((2n-1) mu pi_{n-1} - n pi_{n-2}) / (n-1), tau_n = n mu pi_n - (n+1) pi_{n-1}.
The unpolarised phase function in the project's convention (2 pi Int p sin dtheta = 4 pi,
docs/PHYSICS.md "Geometry") is p = 2 (|S1|^2 + |S2|^2) / (x^2 Q_sca), checked by quadrature.

Checks against printed reference values (run on every call; the script exits 1 if one fails).
The absorbing index is m = n + ik here (B&H's convention); Wiscombe writes n - ik, and his
amplitudes are the complex conjugates of B&H's, so S is compared as (Re S, |Im S|).
- Bohren & Huffman appendix A, BHMIE's printed example: m = 1.55, x = 2 pi 0.525 / 0.6328
  (= 5.2128): Q_ext = Q_sca = 3.10543, Q_back = 2.92534, g = 0.63314 (printed to 5 decimals:
  tolerance 1e-5 absolute); and m = 1.55 + 0.1i at the same x (the same program, run by
  others to 11 digits): Q_ext 2.86165188243, Q_sca 1.66424911991, Q_back 0.20599534080,
  g 0.80128972639 (tolerance 1e-9).
- Wiscombe 1979, "Mie scattering calculations: advances in technique and fast, vector-speed
  computer codes", NCAR/TN-140+STR, the MIEV0 test cases (printed to 6 decimals: tolerance
  1.5e-6 absolute in Q and g, 1e-5 relative in S):
  case 6, m = 0.75, x = 0.101: Q_sca 0.000008, g 0.001507, S1(180) = 2.04875e-8 -+ 1.74965e-4 i;
  case 7, m = 0.75, x = 10: Q_sca 2.232265, g 0.896473, S1(180) = -1.07857 -+ 3.60881e-2 i;
  case 8, m = 0.75, x = 1000: Q_sca 1.997908, g 0.844944, S1(180) = 1.70578e1 -+ 4.84251e2 i;
  case 9, m = 1.33 + 1e-5 i, x = 1: Q_sca 0.093923, g 0.184517;
  case 10, same m, x = 100: Q_sca 2.096594, g 0.868959;
  case 11, same m, x = 10000: Q_sca 1.723857, g 0.907840.
- Internal: the optical theorem (Q_ext = 4 Re S(0) / x^2), S1(0) = S2(0), Q_back from S1(180),
  the phase function's integral over the sphere (4 pi, to 1e-7) and its mean cosine against
  the series' g (1e-7), at m = 1.5, x = 10 and at the golden's m and x.

Usage: gen_mie.py [--check] [--out FILE.csv]
  --check only runs the checks. Without --out the golden of the Mie scene is written to
  tests/golden/mie_ps5um.csv (the command that made the committed file:
  /usr/bin/python3 tests/golden/gen_mie.py --out tests/golden/mie_ps5um.csv).

The golden: polystyrene spheres of diameter 5.00 um (n = 1.598 at 532 nm) in water (n = 1.334),
lambda = 532 nm in vacuum (a green laser; board/sim.conf names no wavelength), monodisperse:
m = 1.598 / 1.334 = 1.19790, x = 2 pi a n_water / lambda = 39.388 (Q_sca 2.1978, g 0.87961). Its lobes are about
180 / x = 4.6 degrees apart, inside the bench's 0.75 to 37 degrees. 1801 rows, 0 to 180 degrees
by 0.1 degree (the table medium interpolates linearly in log p between rows; a lobe is ~46 rows).
"""
import sys
import numpy as np


def mie_ab(m, x):
    """a_n, b_n for n = 1..n_stop (Bohren & Huffman's BHMIE recurrences, written anew)."""
    m = complex(m)
    n_stop = int(np.ceil(x + 4.0 * x ** (1.0 / 3.0) + 2.0))
    mx = m * x
    # B&H start at max(n_stop, |mx|) + 15; for real m with |mx| > n_stop that leaves D_1 wrong
    # by 1e-4 at x = 100, m = 1.5 (Q_ext 2.0943875 instead of 2.0943878): start 10 |mx|^(1/3)
    # further out (the rounding of D_n dies out over a distance of order |mx|^(1/3) beyond |mx|)
    n_mx = int(max(n_stop, abs(mx)) + 10.0 * abs(mx) ** (1.0 / 3.0)) + 15
    d = np.zeros(n_mx + 1, dtype=complex)
    for n in range(n_mx, 0, -1):  # downward: D_{n-1} = n/z - 1/(D_n + n/z)
        d[n - 1] = n / mx - 1.0 / (d[n] + n / mx)
    psi_m1, psi0 = np.cos(x), np.sin(x)   # psi_{-1}, psi_0
    chi_m1, chi0 = -np.sin(x), np.cos(x)  # chi_{-1}, chi_0
    a = np.zeros(n_stop, dtype=complex)
    b = np.zeros(n_stop, dtype=complex)
    for n in range(1, n_stop + 1):
        psi = (2.0 * n - 1.0) / x * psi0 - psi_m1
        chi = (2.0 * n - 1.0) / x * chi0 - chi_m1
        xi, xi0 = complex(psi, -chi), complex(psi0, -chi0)
        da = d[n] / m + n / x
        db = m * d[n] + n / x
        a[n - 1] = (da * psi - psi0) / (da * xi - xi0)
        b[n - 1] = (db * psi - psi0) / (db * xi - xi0)
        psi_m1, psi0 = psi0, psi
        chi_m1, chi0 = chi0, chi
    return a, b


def efficiencies(m, x):
    """Q_ext, Q_sca, Q_back, g (B&H Eqs. 4.61, 4.62, 4.74, and the asymmetry's series)."""
    a, b = mie_ab(m, x)
    n = np.arange(1, len(a) + 1, dtype=float)
    q_ext = 2.0 / x ** 2 * np.sum((2 * n + 1) * (a + b).real)
    q_sca = 2.0 / x ** 2 * np.sum((2 * n + 1) * (abs(a) ** 2 + abs(b) ** 2))
    q_back = abs(np.sum((2 * n + 1) * (-1.0) ** n * (a - b))) ** 2 / x ** 2
    g1 = np.sum(n[:-1] * (n[:-1] + 2) / (n[:-1] + 1) * (a[:-1] * a[1:].conj() + b[:-1] * b[1:].conj()).real)
    g2 = np.sum((2 * n + 1) / (n * (n + 1)) * (a * b.conj()).real)
    g = 4.0 / (x ** 2 * q_sca) * (g1 + g2)
    return q_ext, q_sca, q_back, g


def amplitudes(m, x, mu):
    """S1(mu), S2(mu) for an array of cosines (B&H Eq. 4.74, pi_n and tau_n upward)."""
    a, b = mie_ab(m, x)
    mu = np.asarray(mu, dtype=float)
    s1 = np.zeros(mu.shape, dtype=complex)
    s2 = np.zeros(mu.shape, dtype=complex)
    pi_m1 = np.zeros(mu.shape)  # pi_0
    pi0 = np.ones(mu.shape)     # pi_1
    for n in range(1, len(a) + 1):
        if n == 1:
            pi_n = pi0
        else:
            pi_n = ((2.0 * n - 1.0) * mu * pi0 - n * pi_m1) / (n - 1.0)
            pi_m1, pi0 = pi0, pi_n
        tau_n = n * mu * pi_n - (n + 1.0) * pi_m1
        f = (2.0 * n + 1.0) / (n * (n + 1.0))
        s1 += f * (a[n - 1] * pi_n + b[n - 1] * tau_n)
        s2 += f * (a[n - 1] * tau_n + b[n - 1] * pi_n)
    return s1, s2


def phase_function(m, x, theta_deg):
    """p(theta) with 2 pi Int p sin dtheta = 4 pi: p = 2 (|S1|^2 + |S2|^2) / (x^2 Q_sca)."""
    s1, s2 = amplitudes(m, x, np.cos(np.radians(theta_deg)))
    _, q_sca, _, _ = efficiencies(m, x)
    return 2.0 * (abs(s1) ** 2 + abs(s2) ** 2) / (x ** 2 * q_sca)


def check(name, got, want, rel):
    ok = abs(got - want) <= rel * abs(want)
    print("%-52s %.7g (reference %.7g, tolerance %.0e relative) %s" % (name, got, want, rel, "ok" if ok else "FAILED"))
    return ok


def check_abs(name, got, want, tol):
    ok = abs(got - want) <= tol
    print("%-52s %.10g (reference %.10g, tolerance %.1e) %s" % (name, got, want, tol, "ok" if ok else "FAILED"))
    return ok


def run_checks():
    ok = True
    x_bh = 2 * np.pi * 0.525 / 0.6328
    qe, qs, qb, g = efficiencies(1.55, x_bh)
    for what, got, want in (("Q_ext", qe, 3.10543), ("Q_sca", qs, 3.10543), ("Q_back", qb, 2.92534), ("g", g, 0.63314)):
        ok &= check_abs("B&H appendix A, m 1.55, x 5.2128: " + what, got, want, 1e-5)
    qe, qs, qb, g = efficiencies(1.55 + 0.1j, x_bh)
    for what, got, want in (("Q_ext", qe, 2.86165188243), ("Q_sca", qs, 1.66424911991),
                            ("Q_back", qb, 0.20599534080), ("g", g, 0.80128972639)):
        ok &= check_abs("BHMIE, m 1.55+0.1i, x 5.2128: " + what, got, want, 1e-9)
    cases = ((6, 0.75, 0.101, 0.000008, 0.001507, 2.04875e-8, 1.74965e-4),
             (7, 0.75, 10.0, 2.232265, 0.896473, -1.07857, 3.60881e-2),
             (8, 0.75, 1000.0, 1.997908, 0.844944, 1.70578e1, 4.84251e2),
             (9, 1.33 + 1e-5j, 1.0, 0.093923, 0.184517, None, None),
             (10, 1.33 + 1e-5j, 100.0, 2.096594, 0.868959, None, None),
             (11, 1.33 + 1e-5j, 10000.0, 1.723857, 0.907840, None, None))
    for case, m, x, want_qs, want_g, s_re, s_im in cases:
        _, qs, _, g = efficiencies(m, x)
        tag = "Wiscombe MIEV0 case %d, m %s, x %g: " % (case, m, x)
        ok &= check_abs(tag + "Q_sca", qs, want_qs, 1.5e-6)
        ok &= check_abs(tag + "g", g, want_g, 1.5e-6)
        if s_re is not None:
            s1, _ = amplitudes(m, x, np.array([-1.0]))
            ok &= check(tag + "Re S1(180)", s1[0].real, s_re, 1e-5)
            ok &= check(tag + "|Im S1(180)|", abs(s1[0].imag), s_im, 1e-5)
    # the amplitudes against the efficiencies: optical theorem and the normalisation over the sphere
    from scipy.integrate import quad
    for m, x in ((1.5, 10.0), (N_PS / N_WATER, 2 * np.pi * (DIAMETER_UM / 2) * N_WATER / LAMBDA_UM)):
        s1, s2 = amplitudes(m, x, np.array([1.0, -1.0]))
        qe, qs, qb, g = efficiencies(m, x)
        ok &= check("optical theorem m=%g x=%g: 4 Re S(0)/x^2" % (m, x), 4.0 * s1[0].real / x ** 2, qe, 1e-10)
        ok &= check("S1(0) = S2(0) m=%g x=%g" % (m, x), abs(s2[0]), abs(s1[0]), 1e-10)
        ok &= check("Q_back from S1(180) m=%g x=%g" % (m, x), 4.0 * abs(s1[1]) ** 2 / x ** 2, qb, 1e-9)
        pts = np.linspace(0, 180, int(4 * x) + 2)
        f = lambda t: phase_function(m, x, np.degrees(t)) * np.sin(t)
        tot = sum(quad(f, np.radians(a), np.radians(b), limit=200)[0] for a, b in zip(pts[:-1], pts[1:]))
        ok &= check("2 pi Int p sin dtheta / 4 pi m=%g x=%g" % (m, x), 2 * np.pi * tot / (4 * np.pi), 1.0, 1e-7)
        fg = lambda t: phase_function(m, x, np.degrees(t)) * np.sin(t) * np.cos(t)
        tg = sum(quad(fg, np.radians(a), np.radians(b), limit=200)[0] for a, b in zip(pts[:-1], pts[1:]))
        ok &= check("g by quadrature m=%g x=%g" % (m, x), tg / 2.0, g, 1e-7)
    return ok


# the golden's suspension (see the docstring)
LAMBDA_UM, N_PS, N_WATER, DIAMETER_UM = 0.532, 1.598, 1.334, 5.00


def main(argv):
    if not run_checks():
        print("gen_mie.py: a reference check failed", file=sys.stderr)
        return 1
    if "--check" in argv:
        return 0
    out = "tests/golden/mie_ps5um.csv"
    if "--out" in argv:
        out = argv[argv.index("--out") + 1]
    m = N_PS / N_WATER
    x = 2 * np.pi * (DIAMETER_UM / 2) * N_WATER / LAMBDA_UM
    theta = np.round(np.arange(0, 1801) * 0.1, 1)
    p = phase_function(m, x, theta)
    qe, qs, _, g = efficiencies(m, x)
    with open(out, "w") as fp:
        fp.write("theta_deg,p\n")
        fp.write("# Mie phase function, polystyrene spheres d = %.2f um (n %.3f) in water (n %.3f), lambda %.0f nm,\n"
                 % (DIAMETER_UM, N_PS, N_WATER, LAMBDA_UM * 1000))
        fp.write("# monodisperse: m = %.5f, x = %.3f; Q_sca = %.6f, g = %.6f; 2 pi Int p sin = 4 pi.\n" % (m, x, qs, g))
        fp.write("# Made by: /usr/bin/python3 tests/golden/gen_mie.py --out %s (Bohren-Huffman series, checked\n" % out)
        fp.write("# against B&H appendix A and Wiscombe 1979's MIEV0 cases, see the script)\n")
        for t, v in zip(theta, p):
            fp.write("%.1f,%.9e\n" % (t, v))
    print("wrote %s: m = %.5f, x = %.3f, g = %.6f" % (out, m, x, g))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
