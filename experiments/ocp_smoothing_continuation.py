"""Continuation in the design kernel's smoothing width for the direct solver (issue 3).

Run:  python experiments/ocp_smoothing_continuation.py [--freq 1000] [--periods 2]
          [--widths 10000,5000,3000,2000] [--substeps 1]

Solves the default tracking problem through hysteresis_ocp.ocp.continuation: the design
kernel's switching width goes through the given widths, then the config's own (1 kA/m),
each stage warm-started (primal and dual) from the previous one. Prints per stage the
status, iterations, solve time, predicted percent RMS error (35) on the design model and
the time per call of the Hessian of the Lagrangian and of the constraint Jacobian.
"""
from __future__ import annotations

import argparse

from hysteresis_ocp.config import validate_config
from hysteresis_ocp.config.loader import deep_merge, read_config_data, resolve_config_path
from hysteresis_ocp.ocp.continuation import solve_with_continuation


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--freq", type=float, default=1000)
    a.add_argument("--periods", type=float, default=2)
    a.add_argument("--widths", default="10000,5000,3000,2000")
    a.add_argument("--substeps", type=int, default=1)
    args = a.parse_args()
    cfg = validate_config(deep_merge(read_config_data(resolve_config_path("oty77.yaml")), {
        "numerics": {"substeps": args.substeps},
        "ocp": {"continuation_widths_A_per_m": [float(w) for w in args.widths.split(",")]}}))
    print(f"{'width A/m':>10s} {'status':>28s} {'iter':>5s} {'solve s':>8s} {'error %':>8s} "
          f"{'hess ms/call':>12s} {'jac ms/call':>11s}")

    def report(width, r):
        per = {k: 1e3 * r.stats[f"t_wall_nlp_{k}"] / max(1, r.stats[f"n_call_nlp_{k}"])
               for k in ("hess_l", "jac_g")}
        print(f"{width:10.0f} {r.status:>28s} {r.iterations:5d} {r.solve_s:8.1f} "
              f"{r.percent_rms_error:8.4f} {per['hess_l']:12.1f} {per['jac_g']:11.1f}", flush=True)

    out = solve_with_continuation(cfg, args.freq, periods=args.periods, progress=report)
    print(f"states per sample: {out.transcription.ns}; final: {out.result.status}")


if __name__ == "__main__":
    main()
