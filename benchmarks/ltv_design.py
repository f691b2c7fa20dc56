"""The offline design of controller hybrid_ltv (control.hybrid_ltv): CPU time of the
linearization along the optimal trajectory (central differences of the compiled step)
and of the whole schedule (with the LQR and Kalman recursions on the augmented model),
median of several runs, for one Table 3 case.

    python benchmarks/ltv_design.py [--freq 100] [--repeat 3]
"""
import argparse
import time

import numpy as np

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import override_config
from hysteresis_ocp.control import ltv
from hysteresis_ocp.control.hybrid_ltv import HYBRID_LTV
from hysteresis_ocp.ocp import tracking_problem
from hysteresis_ocp.ocp.windows import solve_tracking
from hysteresis_ocp.plant import build_plant


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--freq", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    design = override_config(load_config("oty77-rod.yaml"), ["ocp.output=measurement"])
    act = build_plant(design)
    problem = tracking_problem(design, args.freq, actuator=act)
    sol, _ = solve_tracking(problem)
    y_nom = problem.predicted_measurement(sol)
    ref = np.concatenate([np.zeros(problem.lead_in), problem.reference])
    model = HYBRID_LTV.model_of(act)
    lin, whole = [], []
    for _ in range(args.repeat):
        t = time.process_time()
        ltv.linearize_along(act, sol.u, model.state0, model.step)
        lin.append(time.process_time() - t)
        t = time.process_time()
        sched = HYBRID_LTV.schedule(model, sol.u, y_nom, ref)
        whole.append(time.process_time() - t)
    print(f"{args.freq:g} Hz, {sol.u.size} samples, {model.nx} states + {model.nd} disturbance "
          f"states, schedule {sched.shape[0]} values a sample")
    print(f"linearization: {np.median(lin):.2f} s CPU (median of {args.repeat}); whole design: "
          f"{np.median(whole):.2f} s")


if __name__ == "__main__":
    main()
