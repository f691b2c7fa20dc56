"""Direct multiple shooting (IPOPT) against the indirect reference (adjoint sweeps,
L-BFGS-B) on the same field-route problem at every paper frequency: cost, iterations,
time, their agreement, and how far the paper's adjoint is from the gradient.

    python benchmarks/indirect_vs_direct.py            # small grid, writes docs/indirect.md's table
    python benchmarks/indirect_vs_direct.py --full     # the packaged design grid (slow)

The problem: the packaged config with R = 1e-3 1/(V^2 s) (a unique optimum; the default
1e-6 leaves the lead-in inputs nearly free), no rms current bound (the indirect method
has no place for it), the paper's horizons (4.25 periods, 10 at 1 kHz) and 30 um. Without
``--full`` the HEM grid is 2 x 8 kernels with one substep, no magnetization protocol.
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
            "u_diff": np.sqrt(np.mean((r.u - d.u) ** 2)) / np.ptp(d.u),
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="the packaged design grid")
    ap.add_argument("--freqs", type=float, nargs="*", default=FREQS)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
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
