"""What limits the hybrid's PI perturbation loop, measured: the loop linearized along the
optimal trajectory at points of the cycle, and the rig's error by frequency band for the
PI perturbation at several gains and for the LTV LQG perturbation (hybrid_ltv).

Per frequency: the optimal input on the design model oty77-rod.yaml for the measured
displacement (uncalibrated, as experiments/table3_uncalibrated.yaml), then

* the frozen-time loop: at 8 points of the last period, the design step's Jacobians
  (``control.ltv.linearize_along``) as an LTI system DAC V -> measured m; its gain at
  the reference's frequency and at 1 kHz, and the PI loop's gain margin, phase margin and
  phase crossover with the perturbation loop's gains (control.hybrid, K_P 0.00616 V/ppm);
* on the rig oty77-rig.yaml (seeded noise, the same for every run): open loop, the
  hybrid with K_P = 0.5, 1, 1.75 and 3.25 times 0.00616 V/ppm (0.00308 ... 0.02, the
  paper's; K_P/K_I = 30 s) and hybrid_ltv; the percent RMS error (35) on the measurement
  and its parts in four frequency bands (RMS of the FFT bins in the band, % of the
  reference's peak to peak; the four add in squares to the total about the mean), the
  error over the run's second half, and the first six harmonics' RMS.

Run:  python experiments/ltv_loop.py [--freqs 100 300 1000] [--no-frozen]
          [--ltv harmonics=40 harmonics_up_to_Hz=4000]   (control.hybrid_ltv settings)
      (prints Markdown tables; about 1.5 minutes of CPU per frequency on the 2-core machine)
"""
from __future__ import annotations

import argparse

import numpy as np

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import override_config
from hysteresis_ocp.control import ClosedLoop, PIGains, ltv
from hysteresis_ocp.control import design as D
from hysteresis_ocp.control.pi import pi_frequency_response
from hysteresis_ocp.ocp import tracking_problem
from hysteresis_ocp.ocp.windows import solve_tracking
from hysteresis_ocp.plant import build_plant
from hysteresis_ocp.plant.base import sensor_noise

BANDS = ((0, 450), (450, 1050), (1050, 2050), (2050, 5001))
K_P_HYBRID = 0.00616      # V/ppm, control.hybrid of experiments/table3_true.yaml (Ms 1.4)
FACTORS = (0.5, 1.0, 1.75, 3.25)


def bands(e, dt, pp):
    E = np.fft.rfft(e - e.mean())
    f = np.fft.rfftfreq(e.size, dt)
    power = np.abs(E) ** 2 / e.size ** 2
    power[1:] *= 2
    return [100 * np.sqrt(power[(f >= lo) & (f < hi)].sum()) / pp for lo, hi in BANDS]


def harmonics(e, f0, dt, pp, count=6):
    """RMS of the first ``count`` harmonics of f0 in e (least squares with the mean), %
    of pp."""
    t = dt * np.arange(e.size)
    X = np.column_stack([np.ones(e.size)] + [g(2 * np.pi * h * f0 * t) for h in range(1, count + 1)
                                             for g in (np.sin, np.cos)])
    c = np.linalg.lstsq(X, e, rcond=None)[0]
    return [100 * np.hypot(c[2 * h - 1], c[2 * h]) / np.sqrt(2) / pp for h in range(1, count + 1)]


def frozen_loops(design_plant, problem, sol, f0, gains, points=8):
    """Rows of the frozen-time analysis at ``points`` samples of the last period."""
    traj = ltv.linearize_along(design_plant, sol.u, problem.prepared.state)
    n, dt = sol.u.size, design_plant.dt
    period = int(round(1 / (f0 * dt)))
    grid = D.frequency_grid(dt)
    rows = []
    for k in np.linspace(n - period, n - 1, points).astype(int):
        A, B, C = traj.A[k], traj.B[k], traj.C
        lin = D.DiscreteLinearization(A, B, C @ A, float((C @ B).item()), dt)
        P = lin.frequency_response(np.concatenate([[f0, 1000.0], grid]))
        L = pi_frequency_response(grid, gains, dt) * P[2:]
        m = D.margins(grid, L)
        rows.append((k, abs(P[0]), np.degrees(np.angle(P[0])), abs(P[1]),
                     np.degrees(np.angle(P[1])), m.gain_margin, m.phase_margin_deg,
                     m.phase_crossover_Hz, m.max_sensitivity))
    return rows


def frozen_table(design_plant, problem, sol, f0, gains):
    print(f"\n### {f0:g} Hz: frozen-time loop along the optimal trajectory (design model)\n")
    print("| sample | \\|P\\| at f0 (um/V) | phase (deg) | \\|P\\| at 1 kHz (um/V) | phase (deg) "
          "| PI loop: gain margin | phase margin (deg) | phase crossover (Hz) | Ms |")
    print("|---|---|---|---|---|---|---|---|---|")
    for k, p0, a0, p1, a1, gm, pm, fpc, ms in frozen_loops(design_plant, problem, sol, f0, gains):
        print(f"| {k} | {1e6 * p0:.3g} | {a0:.1f} | {1e6 * p1:.3g} | {a1:.1f} | {gm:.3g} "
              f"| {pm:.1f} | {fpc:.4g} | {ms:.3g} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--freqs", type=float, nargs="+", default=[100, 300, 1000])
    ap.add_argument("--ltv", nargs="*", default=[], metavar="KEY=VALUE",
                    help="control.hybrid_ltv settings, e.g. harmonics=40 harmonics_up_to_Hz=4000")
    ap.add_argument("--no-frozen", action="store_true", help="skip the frozen-time tables")
    args = ap.parse_args(argv)
    design = override_config(load_config("oty77-rod.yaml"), ["ocp.output=measurement"]
                             + [f"control.hybrid_ltv.{kv}" for kv in args.ltv])
    rig = load_config("oty77-rig.yaml")
    dp, loop = build_plant(design), ClosedLoop(build_plant(rig))
    L = design.geometry.length_m
    for f0 in args.freqs:
        periods = 10 if f0 >= 1000 else 4.25
        problem = tracking_problem(design, f0, 30e-6, periods, actuator=dp)
        sol, _ = solve_tracking(problem)
        y_nom = problem.predicted_measurement(sol)
        lead = problem.lead_in
        ref = np.concatenate([np.zeros(lead), problem.reference])
        pp = np.ptp(problem.reference)
        gains = PIGains.from_ppm(K_P_HYBRID, 30.0, L)
        if not args.no_frozen:
            frozen_table(dp, problem, sol, f0, gains)
        noise = sensor_noise(rig.rig.noise, sol.u.size, np.random.default_rng([rig.rig.noise.seed, int(f0)]))
        runs = [("open loop", "open_loop", None)]
        runs += [(f"hybrid, K_P {K_P_HYBRID * c:.3g} V/ppm", "hybrid", gains.scaled(c)) for c in FACTORS]
        runs += [("hybrid_ltv", "hybrid_ltv", None)]
        print(f"\n### {f0:g} Hz on the rig: error (35) on the measurement and its bands, %\n")
        print("| controller | error | " + " | ".join(f"{lo}-{hi} Hz" for lo, hi in BANDS)
              + " | last half | harmonics 1-6 | max \\|u - u*\\| (V) |")
        print("|---|---|" + "---|" * (len(BANDS) + 3))
        for label, ctl, g in runs:
            try:
                res = loop.run(ref, sol.u, gains=g, controller=ctl, y_nominal=y_nom, noise=noise,
                               design=dp if ctl == "hybrid_ltv" else None)
            except Exception as exc:      # an unstable loop leaves the field window
                print(f"| {label} | failed: {type(exc).__name__} |" + " |" * (len(BANDS) + 1))
                continue
            e = (res["y_meas"] - ref)[lead:]
            parts = " | ".join(f"{b:.3f}" for b in bands(e, loop.dt, pp))
            half = 100 * np.sqrt(np.mean(e[e.size // 2:] ** 2)) / pp
            harm = ", ".join(f"{h:.3f}" for h in harmonics(e, f0, loop.dt, pp))
            print(f"| {label} | {res.percent_rms_error(start=lead):.3f} | {parts} | {half:.3f} | "
                  f"{harm} | {np.nanmax(np.abs(res['u'] - res['u_ff'])):.3g} |", flush=True)


if __name__ == "__main__":
    main()
