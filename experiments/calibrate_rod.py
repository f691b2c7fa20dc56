"""Calibrate the finite-element Terfenol-D rod against the lumped Table-2 design model.

What is fitted
--------------
The distributed rod (paper eqs. 10-13; ``hysteresis_ocp.plant.structure.rod_state_space``:
fixed at x = 0, Kelvin-Voigt damping c_D, parallel tip spring/dashpot/mass k_L, c_L, m_L,
force at the tip) is meant to be the "truth" plant for controllers designed on the lumped
oscillator of Table 2 (k = 1.96e7 N/m, m = 0.013 kg, c = 2.3e3 N s/m). We want

  (1) a resonance peak of the tip compliance |G| (a local maximum) near 4 kHz (3.6-4.4 kHz),
      like the measured open-loop response (Section 4.1);
  (2) G_rod / G_lumped close to 1 (complex ratio) at 100, 200, 300, 500, 700, 1000 Hz;
  (3) static compliance = 1/k exactly.

Geometry l = 0.1 m, A = 1.27e-4 m^2 and density 9250 kg/m^3 are fixed; E is restricted to
15-55 GPa (Delta-E range of Terfenol-D). Constraint (3) is imposed exactly by eliminating
k_L = k - E A / l, so E <= k l / A = 15.4 GPa and the free parameters are E, c_D, c_L, m_L.

Why the targets conflict (and what this script quantifies)
----------------------------------------------------------
* (1)+(3): with k_L = m_L = 0 and E = k l / A the undamped first mode is
  f1 = sqrt(k / (rho A l)) / 4 = 3.23 kHz, and k_L > 0 or m_L > 0 only lower it; so no
  parameter set satisfying (3) at rho = 9250 reaches 3.6 kHz.
* (1)+(2): the lumped dashpot (corner 1.4 kHz) gives zeta ~ 1 on the rod's first mode, so
  the heavily damped rod that matches (2) has no peak; a peak needs about half the damping.

The script runs
  A. the best low-frequency fit (2)+(3) with no peak requirement (least squares);
  B. a Pareto sweep: best fit (2)+(3) subject to a discernible peak (prominence >= 1 dB
     over the preceding trough) at f_peak >= f_min, f_min = 0 ... 3.15 kHz (SLSQP);
     "B(3 kHz)" is the closest-to-4-kHz compromise;
  C. what density / stiffness a 3.6-4.4 kHz first mode would need under (3);
  D. a demonstration (NOT a package change) of the smallest extension that reconciles (2)
     with a damped peak (prominence fixed at 10 dB, Q ~ 3): a first-order lag on the tip
     force (eddy currents / magnetization relaxation, cf. tau = 1.15e-4 s of Table 1)
     times a lightly damped rod; (3) is kept, so the peak is still only ~3.2 kHz;
  E. convergence of the fitted sets in n_elements = 10, 20, 40.

Run:  PYTHONPATH=/work/main /work/venv/bin/python experiments/calibrate_rod.py   (< 1 min)
"""
from __future__ import annotations

import time

import numpy as np
from scipy.optimize import least_squares, minimize

from hysteresis_ocp.config.schema import Lumped, Rod
from hysteresis_ocp.plant.structure import (StateSpace, first_mode_Hz, lumped_state_space,
                                            rod_state_space, static_compliance)

# --- fixed data -------------------------------------------------------------------------
LENGTH, AREA, RHO = 0.1, 1.27e-4, 9250.0           # m, m^2, kg/m^3
LUMPED = Lumped(stiffness_N_per_m=1.96e7, mass_kg=0.013, damping_N_s_per_m=2.3e3)  # Table 2
K, M_LUMP, C_LUMP = LUMPED.stiffness_N_per_m, LUMPED.mass_kg, LUMPED.damping_N_s_per_m
E_MIN, E_STATIC = 15e9, K * LENGTH / AREA          # E_STATIC: rod alone gives 1/k (k_L = 0)
N_FIT = 20

F_FIT = np.array([100, 200, 300, 500, 700, 1000.0])                  # Hz, fitted
F_REPORT = np.array([100, 200, 300, 500, 700, 1000, 2000, 4000.0])   # Hz, printed
F_PEAK = np.arange(1000.0, 6000.0 + 1e-9, 10.0)                      # first-mode search band
G_LUMP_FIT = lumped_state_space(LUMPED).frequency_response(F_FIT)
G_LUMP_REPORT = lumped_state_space(LUMPED).frequency_response(F_REPORT)


# --- helpers -----------------------------------------------------------------------------
def frf(ss: StateSpace, f_Hz) -> np.ndarray:
    """C (j w I - A)^-1 B at f_Hz, vectorized through the eigendecomposition of ss.A.

    Same quantity as StateSpace.frequency_response (checked in main), about 20x faster;
    falls back to the package routine if the eigenvectors are ill-conditioned."""
    lam, V = np.linalg.eig(ss.A)
    if np.linalg.cond(V) > 1e8:
        return ss.frequency_response(f_Hz)
    left = (ss.C @ V)[0]
    right = np.linalg.solve(V, ss.B)[:, 0]
    s = 2j * np.pi * np.atleast_1d(f_Hz)
    return ((left * right)[None, :] / (s[:, None] - lam[None, :])).sum(axis=1)


def make_rod(x, n: int = N_FIT) -> Rod:
    """x = (E / E_STATIC, c_D A / l / C_LUMP, c_L / C_LUMP, m_L / M_LUMP); k_L from (3)."""
    E = float(x[0]) * E_STATIC
    x = np.where(np.asarray(x, float) < 1e-7, 0.0, x)      # optimizer round-off at the bound
    return Rod(youngs_modulus_Pa=E, density_kg_per_m3=RHO,
               damping_Pa_s=float(max(x[1], 0.0)) * C_LUMP * LENGTH / AREA,
               tip_stiffness_N_per_m=float(max(K - E * AREA / LENGTH, 0.0)),
               tip_damping_N_s_per_m=float(max(x[2], 0.0)) * C_LUMP,
               tip_mass_kg=float(max(x[3], 0.0)) * M_LUMP, n_elements=n)


def rod_ss(x, n: int = N_FIT) -> StateSpace:
    return rod_state_space(make_rod(x, n), LENGTH, AREA)


def lag(f_Hz, fc_Hz):
    """First-order lag 1 / (1 + s / w_c) (extension D only)."""
    return 1.0 / (1.0 + 1j * np.atleast_1d(f_Hz) / fc_Hz)


def peak(G: np.ndarray):
    """(f_peak, prominence dB over the preceding trough, height dB over |G(0)| = 1/k).

    Largest |G| in F_PEAK; no peak (nan, 0, ...) if it is at the band edge. Parabolic
    interpolation in dB keeps the values smooth in the parameters."""
    db = 20 * np.log10(np.abs(G) * K)
    i = int(np.argmax(db))
    if i == 0 or i == db.size - 1:
        return np.nan, 0.0, float(db[i])

    def vertex(j):
        a, b, c = db[j - 1], db[j], db[j + 1]
        den = a - 2 * b + c
        d = 0.5 * (a - c) / den if den != 0 else 0.0
        return F_PEAK[j] + d * (F_PEAK[1] - F_PEAK[0]), b - 0.25 * (a - c) * d

    f_pk, h_pk = vertex(i)
    j = int(np.argmin(db[:i + 1]))
    h_tr = vertex(j)[1] if 0 < j < i else db[j]
    return f_pk, h_pk - h_tr, h_pk


def lf_residual(G_fit: np.ndarray) -> np.ndarray:
    r = G_fit / G_LUMP_FIT - 1.0
    return np.concatenate([r.real, r.imag])


def summary(G_fit):
    e = np.abs(G_fit / G_LUMP_FIT - 1.0)
    return 100 * np.sqrt(np.mean(e ** 2)), 100 * e.max()


def describe(x, n=N_FIT, fc_Hz=None):
    p = make_rod(x, n)
    ss = rod_state_space(p, LENGTH, AREA)
    extra = (lambda f: lag(f, fc_Hz)) if fc_Hz else (lambda f: 1.0)
    G_fit = frf(ss, F_FIT) * extra(F_FIT)
    f_pk, prom, height = peak(frf(ss, F_PEAK) * extra(F_PEAK))
    rms, mx = summary(G_fit)
    return dict(p=p, ss=ss, f1=first_mode_Hz(ss), f_pk=f_pk, prom=prom, height=height,
                rms=rms, max=mx, static=static_compliance(ss) * K, extra=extra)


def print_set(title, x, fc_Hz=None):
    d = describe(x, fc_Hz=fc_Hz)
    p = d["p"]
    print(f"\n=== {title} ===")
    print(f"  E = {p.youngs_modulus_Pa:.3g} Pa, rho = {p.density_kg_per_m3:.4g} kg/m^3, "
          f"c_D = {p.damping_Pa_s:.3g} Pa s (= {p.damping_Pa_s * AREA / LENGTH:.3g} N s/m), "
          f"k_L = {p.tip_stiffness_N_per_m:.3g} N/m, c_L = {p.tip_damping_N_s_per_m:.3g} N s/m, "
          f"m_L = {p.tip_mass_kg:.3g} kg, n_elements = {p.n_elements}"
          + (f", force lag corner = {fc_Hz:.4g} Hz" if fc_Hz else ""))
    pk = (f"peak {d['f_pk']:.0f} Hz, {d['height']:+.2f} dB above static, "
          f"prominence {d['prom']:.2f} dB" if np.isfinite(d["f_pk"]) else "no peak in 1-6 kHz")
    print(f"  static compliance * k = {d['static']:.4f}; first oscillatory pole "
          f"{d['f1']:.0f} Hz; {pk}")
    R = frf(d["ss"], F_REPORT) * d["extra"](F_REPORT) / G_LUMP_REPORT
    print("  f [Hz]      " + " ".join(f"{f:7.0f}" for f in F_REPORT))
    print("  |rod/lump|  " + " ".join(f"{v:7.3f}" for v in np.abs(R)))
    print("  phase [deg] " + " ".join(f"{v:7.1f}" for v in np.degrees(np.angle(R))))
    print(f"  0-1 kHz complex-ratio error: rms {d['rms']:.1f} %, max {d['max']:.1f} %")
    return d


# bounds in the scaled variables of make_rod
LB = np.array([E_MIN / E_STATIC, 0.0, 0.0, 0.0])
UB = np.array([1.0, 3.0, 3.0, 10.0])


def fit_lf(x0):
    """A: least squares on the complex ratio at F_FIT, no peak requirement."""
    res = least_squares(lambda x: lf_residual(frf(rod_ss(x), F_FIT)), x0, bounds=(LB, UB),
                        x_scale=[0.01, 0.3, 0.3, 1.0], diff_step=1e-6)
    return res.x


def fit_with_peak(starts, prom_min=1.0, f_min=0.0, prom_eq=None, fc_free=False):
    """B/D: min sum |G_rod/G_lump - 1|^2 over F_FIT subject to a peak in F_PEAK with
    prominence >= prom_min (or == prom_eq) at f_peak >= f_min.

    fc_free: also fit a force-lag corner (extension D), variable x[4] = fc / 1 kHz."""
    def G(x, f):
        g = frf(rod_ss(x[:4]), f)
        return g * lag(f, x[4] * 1e3) if fc_free else g

    def pk(x):
        f_pk, prom, _ = peak(G(x, F_PEAK))
        return (f_pk if np.isfinite(f_pk) else F_PEAK[0]), prom

    obj = lambda x: float(np.sum(lf_residual(G(x, F_FIT)) ** 2))
    cons = [{"type": "ineq", "fun": lambda x: (pk(x)[0] - f_min) / 100.0}]
    if prom_eq is None:
        cons.append({"type": "ineq", "fun": lambda x: pk(x)[1] - prom_min})
    else:
        cons.append({"type": "eq", "fun": lambda x: pk(x)[1] - prom_eq})
    lb, ub = (np.r_[LB, 0.3], np.r_[UB, 20.0]) if fc_free else (LB, UB)
    best = None
    for x0 in starts:
        r = minimize(obj, x0, method="SLSQP", bounds=list(zip(lb, ub)), constraints=cons,
                     options=dict(maxiter=200, ftol=1e-10, eps=1e-5))
        ok = all(c["fun"](r.x) >= -1e-3 if c["type"] == "ineq" else abs(c["fun"](r.x)) < 1e-2
                 for c in cons)
        if ok and (best is None or r.fun < best.fun):
            best = r
    if best is None:
        raise RuntimeError("no feasible start converged")
    return best.x


def main():
    t0 = time.time()
    # sanity: batched FRF equals the package's StateSpace.frequency_response
    ss = rod_ss([1.0, 0.3, 0.2, 0.0])
    assert np.allclose(frf(ss, F_REPORT), ss.frequency_response(F_REPORT), rtol=1e-10)

    print("Lumped Table-2 model: poles", np.round(np.linalg.eigvals(lumped_state_space(LUMPED).A)),
          "rad/s")
    m_rod = RHO * AREA * LENGTH
    f1_max = np.sqrt(K / m_rod) / 4
    print(f"Rod mass {m_rod:.4f} kg; quasi-static tip mass rho A l / 3 = {m_rod / 3:.4f} kg "
          f"(lumped m = {M_LUMP} kg)")
    print(f"Under (3): E <= {E_STATIC:.3g} Pa; highest undamped first mode (k_L = m_L = 0) "
          f"= {f1_max:.0f} Hz")

    # --- A: best low-frequency fit ---
    xA = fit_lf([0.99, 0.5, 0.5, 0.0])
    print_set("A: best 0-1 kHz fit with exact static compliance (no peak constraint)", xA)

    # --- B: Pareto sweep: how close to 4 kHz can a (discernible) peak be, at what cost ---
    starts = [[1.0, 0.0, 0.2, 0.0], [1.0, 0.2, 0.0, 0.0], [1.0, 0.1, 0.1, 0.0],
              [0.98, 0.05, 0.2, 0.5]]
    print("\n=== B: Pareto front, best 0-1 kHz fit subject to a peak (prominence >= 1 dB) "
          "at f_peak >= f_min ===")
    print("  f_min [Hz]  f_peak [Hz]  height [dB]  prom [dB]  rms err [%]  max err [%]  "
          "E [GPa]  c_D A/l  c_L [N s/m]  m_L [kg]")
    fronts = {}
    for f_min in (0.0, 2000.0, 2500.0, 2800.0, 3000.0, 3150.0):
        x = fit_with_peak(starts, prom_min=1.0, f_min=f_min)
        fronts[f_min] = x
        d = describe(x)
        p = d["p"]
        print(f"  {f_min:10.0f} {d['f_pk']:12.0f} {d['height']:12.2f} {d['prom']:10.2f} "
              f"{d['rms']:12.1f} {d['max']:12.1f}  {p.youngs_modulus_Pa / 1e9:7.2f} "
              f"{p.damping_Pa_s * AREA / LENGTH:8.0f} {p.tip_damping_N_s_per_m:11.0f} "
              f"{p.tip_mass_kg:9.2g}")
    xB = fronts[3000.0]
    print_set("B(3 kHz): closest-to-4-kHz peak truth plant under (3) (f_peak >= 3 kHz)", xB)

    # --- C: what a 3.6-4.4 kHz first mode needs ---
    print("\n=== C: first mode in 3.6-4.4 kHz (undamped, k_L = m_L = 0) would need ===")
    for f in (3600.0, 4000.0, 4400.0):
        rho_req = K / (16 * f ** 2 * AREA * LENGTH)
        E_req = RHO * (4 * LENGTH * f) ** 2
        print(f"  {f:.0f} Hz: rho = {rho_req:.0f} kg/m^3 with (3), or at rho = {RHO:.0f}: "
              f"E = {E_req / 1e9:.1f} GPa and static compliance {E_STATIC / E_req:.2f}/k")

    # --- D: extension demo: force lag x moderately damped rod (peak 10 dB, Q ~ 3) ---
    startsD = [np.r_[x0[:3], 0.0, 1.4] for x0 in starts[:3]]
    xD = fit_with_peak(startsD, f_min=3000.0, prom_eq=10.0, fc_free=True)
    print_set("D (extension, not in the package): 1/(1+s/w_c) lag on the tip force x rod, "
              "peak prominence fixed at 10 dB", xD[:4], fc_Hz=xD[4] * 1e3)

    # --- E: convergence in n_elements ---
    print("\n=== E: convergence in n_elements (parameters fitted at n = 20) ===")
    print("  set  n   f1 [Hz]  f_peak [Hz]  height [dB]  |R(1 kHz)|  ph R(1 kHz)  rms [%]  max [%]")
    for name, x in (("A", xA), ("B", xB)):
        for n in (10, 20, 40):
            d = describe(x, n)
            R = frf(d["ss"], [1000.0])[0] / G_LUMP_REPORT[5]
            print(f"  {name:3s} {n:2d} {d['f1']:9.0f} {d['f_pk']:12.0f} {d['height']:12.2f} "
                  f"{abs(R):11.4f} {np.degrees(np.angle(R)):12.2f} {d['rms']:8.2f} {d['max']:8.2f}")
    print(f"\n(done in {time.time() - t0:.1f} s)")


if __name__ == "__main__":
    main()
