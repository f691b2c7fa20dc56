"""Direct multiple shooting (IPOPT) against the indirect reference (adjoint sweeps,
L-BFGS-B) on the same field-route problem at every paper frequency: cost, iterations,
time, their agreement, and how far the paper's adjoint is from the gradient.

    python benchmarks/indirect_vs_direct.py            # small grid, writes docs/indirect.md's table
    python benchmarks/indirect_vs_direct.py --full     # the packaged design grid (slow)
    python benchmarks/indirect_vs_direct.py --paper-adjoint   # the paper's adjoint as the
                                                              # gradient (about a minute)

The problem: the packaged config with R = 1e-3 1/(V^2 s) (a unique optimum; the default
1e-6 leaves the lead-in inputs nearly free), no rms current bound (the indirect method
has no place for it), the paper's horizons (4.25 periods, 10 at 1 kHz) and 30 um. Without
``--full`` the HEM grid is 2 x 8 kernels with one substep, no magnetization protocol.

``--paper-adjoint`` (docs/indirect.md, "Two adjoints"): on the packaged design model at
1 kHz, one period, the same setting: the direct optimum; the norms of both adjoints'
gradients there, relative to the gradient's norm at the first-harmonic guess; and
L-BFGS-B with the paper's adjoint as its gradient (status, iterations, cost above the
optimum, DAC voltage off it). Prints only.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from conftest import variant  # noqa: E402
from hysteresis_ocp.metrics import rms_difference_of_range  # noqa: E402
from hysteresis_ocp.ocp import Indirect, MultipleShooting, tracking_problem  # noqa: E402
from hysteresis_ocp.plant import Actuator  # noqa: E402

FREQS = (100, 200, 300, 500, 700, 1000)
SETTING = {"ocp": {"weights": {"R_per_V2_s": 1e-3}, "rms_current_bound": False,
                   "ipopt": {"tol": 1e-10}}}
SMALL = {"material": {"grid": {"n_coercive": 2, "n_interaction": 8}},
         "protocol": {"magnetization": None}, "numerics": {"substeps": 1}}
DOC = ROOT / "docs" / "indirect.md"
BEGIN, END = "<!-- table: benchmarks/indirect_vs_direct.py -->", "<!-- end table -->"


def compare(cfg, freq: float) -> dict:
    periods = 10 if freq == 1000 else 4.25
    problem = tracking_problem(cfg, freq, periods=periods, actuator=Actuator(cfg, quantize=False),
                               route="field")
    ms = MultipleShooting(problem)
    d = ms.solve()
    ind = Indirect(problem)
    r = ind.solve()
    H0 = ind.initial_guess()
    _, g = ind.gradient(H0)
    _, gp = ind.gradient(H0, adjoint="paper")
    return {"freq": freq, "N": problem.N, "direct": d, "indirect": r,
            "cost_diff": abs(r.cost - d.cost) / d.cost,
            "u_diff": rms_difference_of_range(r.u, d.u),
            "paper_gradient": np.linalg.norm(gp - g) / np.linalg.norm(g)}


def table(rows) -> str:
    head = ("| f (Hz) | N | direct cost | direct iter | direct s | indirect cost | indirect iter "
            "| indirect s | cost diff | u diff (RMS / range) | paper's adjoint off |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for c in rows:
        d, r = c["direct"], c["indirect"]
        mark = "" if r.success else " (not converged)"
        lines.append(
            f"| {c['freq']:g} | {c['N']} | {d.cost:.6g} | {d.iterations} | "
            f"{d.build_s + d.solve_s:.1f} | {r.cost:.6g}{mark} | {r.iterations} | "
            f"{r.build_s + r.solve_s:.1f} | {c['cost_diff']:.1e} | {c['u_diff']:.1e} | "
            f"{c['paper_gradient']:.2f} |")
    return head + "\n".join(lines) + "\n"


def paper_adjoint() -> None:
    """How far the paper's adjoint is from the gradient, at the optimum and as a solver's
    gradient (the packaged design model, 1 kHz, one period)."""
    cfg = variant(**SETTING)
    problem = tracking_problem(cfg, 1000, periods=1, actuator=Actuator(cfg, quantize=False),
                               route="field")
    direct = MultipleShooting(problem).solve()
    print(f"direct: {direct.status}, {direct.iterations} iterations, cost {direct.cost:.6g}")
    if not direct.success:
        sys.exit("the direct solve failed: no optimum to compare with")
    ind = Indirect(problem)
    H_opt = direct.H[1:]                     # end-of-sample fields, the indirect control
    n0 = np.linalg.norm(ind.gradient(ind.initial_guess())[1])
    g, g_paper = ind.gradient(H_opt)[1], ind.gradient(H_opt, adjoint="paper")[1]
    print(f"at the direct optimum: |gradient| {np.linalg.norm(g) / n0:.2g}, |paper's| "
          f"{np.linalg.norm(g_paper) / n0:.2g} of the gradient's norm at the guess")
    r = Indirect(problem, adjoint="paper").solve()
    print(f"L-BFGS-B on the paper's adjoint: {r.status}; {r.iterations} iterations; cost "
          f"{100 * (r.cost / direct.cost - 1):.3g} % above the optimum; DAC voltage "
          f"{100 * rms_difference_of_range(r.u, direct.u):.3g} % RMS of its range off it")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="the packaged design grid")
    ap.add_argument("--freqs", type=float, nargs="*", default=FREQS)
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--paper-adjoint", action="store_true",
                    help="only the paper-adjoint comparison at 1 kHz (prints, writes nothing)")
    args = ap.parse_args()
    if args.paper_adjoint:
        return paper_adjoint()
    cfg = variant(**SETTING) if args.full else variant(**SETTING, **SMALL)
    rows = []
    for f in args.freqs:
        rows.append(compare(cfg, f))
        c = rows[-1]
        print(f"{f:g} Hz: direct {c['direct'].status}, indirect {c['indirect'].status}",
              flush=True)
    grid = "packaged design grid" if args.full else "2 x 8 grid, 1 substep"
    out = f"Setting: {grid} (see the script's docstring), 30 um.\n\n" + table(rows)
    print(out)
    if not args.no_write:
        text = DOC.read_text()
        block = f"{BEGIN}\n{out}{END}"
        DOC.write_text(re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _: block,
                              text, flags=re.S))


if __name__ == "__main__":
    main()
