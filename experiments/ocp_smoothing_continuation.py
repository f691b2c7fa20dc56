"""Continuation in the design kernel's smoothing width for the direct solver (issue 3).

Run:  python experiments/ocp_smoothing_continuation.py [--freq 1000] [--periods 2]
          [--widths 10000,5000,3000,2000,1000] [--substeps 1]

Solves the default tracking problem with the design kernel's switching width w taken
through the given sequence, each solve warm-started (primal and dual) from the previous
one. The kernel set kept as states is fixed by the first (widest) width's margin, so all
stages have the same shape. Prints status, iterations, time and the predicted percent
RMS error (35) on the design model at each width.
"""
from __future__ import annotations

import argparse

import numpy as np

from hysteresis_ocp.config import validate_config
from hysteresis_ocp.config.loader import deep_merge, read_config_data, resolve_config_path
from hysteresis_ocp.ocp import MultipleShooting, tracking_problem


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--freq", type=float, default=1000)
    a.add_argument("--periods", type=float, default=2)
    a.add_argument("--widths", default="10000,5000,3000,2000,1000")
    a.add_argument("--substeps", type=int, default=1)
    args = a.parse_args()
    widths = [float(w) for w in args.widths.split(",")]
    base = read_config_data(resolve_config_path("oty77.yaml"))
    margin = base["material"]["grid"].get("window_margin_widths", 6.0) * widths[0]
    prev, result = None, None
    print(f"{'width A/m':>10s} {'states':>6s} {'status':>28s} {'iter':>5s} {'solve s':>8s} "
          f"{'error %':>8s} {'hess ms/call':>12s} {'jac ms/call':>11s}")
    for w in widths:
        cfg = validate_config(deep_merge(base, {
            "material": {"smoothing_width_A_per_m": w, "grid": {"window_margin_widths": margin / w}},
            "numerics": {"substeps": args.substeps}}))
        ms = MultipleShooting(tracking_problem(cfg, args.freq, periods=args.periods),
                              scale_like=prev)
        result = ms.solve(warm=result)
        st = result.stats
        per = {k: 1e3 * st[f"t_wall_nlp_{k}"] / max(1, st[f"n_call_nlp_{k}"])
               for k in ("hess_l", "jac_g")}
        print(f"{w:10.0f} {ms.ns:6d} {result.status:>28s} {result.iterations:5d} "
              f"{result.solve_s:8.1f} {result.percent_rms_error:8.4f} {per['hess_l']:12.1f} "
              f"{per['jac_g']:11.1f}")
        prev = ms   # an unconverged stage still starts the next one; its status is shown
    print(f"max |u| {np.max(np.abs(result.u)):.2f} V" if result is not None else "")


if __name__ == "__main__":
    main()
