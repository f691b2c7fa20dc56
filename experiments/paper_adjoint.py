"""How far the paper's adjoint (the moment fractions' co-states dropped) is from the
gradient, at the optimum and as a solver's gradient (docs/indirect.md, "Two adjoints").

The packaged design model (full grid, two substeps, magnetization protocol), the field
route, 1 kHz, one period, R = 1e-3 1/(V^2 s) (a unique optimum), no rms current bound:

* the direct solver's optimum (IPOPT, tol 1e-10);
* the norm of both adjoints' gradients there, relative to the norm of the consistent
  gradient at the first-harmonic guess;
* L-BFGS-B with the paper's adjoint as its gradient from that guess: its status,
  iterations, cost above the direct optimum and DAC voltage off it (RMS / range).

Run:  python experiments/paper_adjoint.py      (about a minute; prints, writes nothing)
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from conftest import variant  # noqa: E402
from hysteresis_ocp.ocp import Indirect, MultipleShooting, tracking_problem  # noqa: E402
from hysteresis_ocp.plant import Actuator  # noqa: E402

SETTING = {"ocp": {"weights": {"R_per_V2_s": 1e-3}, "rms_current_bound": False,
                   "ipopt": {"tol": 1e-10}}}


def main():
    cfg = variant(**SETTING)
    problem = tracking_problem(cfg, 1000, periods=1, actuator=Actuator(cfg, quantize=False),
                               route="field")
    direct = MultipleShooting(problem).solve()
    print(f"direct: {direct.status}, {direct.iterations} iterations, cost {direct.cost:.6g}")
    if not direct.success:
        sys.exit("the direct solve failed: no optimum to compare with")
    ind = Indirect(problem)
    H_opt = direct.H[1:]                     # end-of-sample fields, the indirect control
    _, g0 = ind.gradient(ind.initial_guess())
    _, g = ind.gradient(H_opt)
    _, g_paper = ind.gradient(H_opt, adjoint="paper")
    n0 = np.linalg.norm(g0)
    print(f"at the direct optimum: |gradient| {np.linalg.norm(g) / n0:.2g}, |paper's| "
          f"{np.linalg.norm(g_paper) / n0:.2g} of the gradient's norm at the guess")
    paper = Indirect(problem, adjoint="paper").solve()
    du = np.sqrt(np.mean((paper.u - direct.u) ** 2)) / np.ptp(direct.u)
    print(f"L-BFGS-B on the paper's adjoint: {paper.status}; {paper.iterations} "
          f"iterations; cost {100 * (paper.cost / direct.cost - 1):.3g} % above the optimum; "
          f"DAC voltage {100 * du:.3g} % RMS of its range off it")


if __name__ == "__main__":
    main()
