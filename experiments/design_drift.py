"""Why finer design grids drift from the rig in open loop: the kernel smoothing against
the coercive quadrature, without any calibration offset.

The optimal 1 kHz input of Table 3 (design model configs/oty77-rod.yaml, 8 x 32 grid,
1 kA/m smoothing, tracking the measured displacement; 10 periods, 30 um) is solved once,
then driven open loop, after the magnetization half cycle, into the same rod with other
kernel smoothings and grids: nothing else differs, no noise. For each it prints the
magnetization after the half cycle and the mean and RMS of the error of (35) in % of the
peak-to-peak (the mean is the drift of the operating point), and the spacing of its
interaction-field grid: a smoothed kernel differs from the sharp one only within about a
smoothing width of its switching field, and how many kernels lie there is the grid's
business.

Run:  python experiments/design_drift.py [--quick]      (about a minute)
"""
from __future__ import annotations

import argparse

import numpy as np

from hysteresis_ocp.config import validate_config
from hysteresis_ocp.config.loader import deep_merge, read_config_data, resolve_config_path
from hysteresis_ocp.metrics import percent_rms_error
from hysteresis_ocp.ocp import MultipleShooting, tracking_problem
from hysteresis_ocp.plant import Actuator
from hysteresis_ocp.plant.material import build_hem
from hysteresis_ocp.plant.protocol import prepare, run_drive

CASES = [(1000, 8, 32), (None, 8, 32), (400, 8, 32), (2000, 8, 32),
         (1000, 12, 48), (None, 12, 48), (1000, 16, 64), (None, 16, 64),
         (1000, 24, 96), (None, 24, 96), (400, 24, 96), (2000, 24, 96)]
QUICK = [(1000, 8, 32), (None, 8, 32), (1000, 24, 96), (None, 24, 96)]


def interaction_spacing(cfg) -> float:
    """Spacing of the interaction-field quadrature points, A/m (the middle one)."""
    HI = np.unique(np.array(build_hem(cfg.material).HI, float))
    return float(np.median(np.diff(HI)))


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--quick", action="store_true", help="four models instead of twelve")
    args = a.parse_args()
    base = deep_merge(read_config_data(resolve_config_path("oty77-rod.yaml")),
                      {"ocp": {"output": "measurement"}})
    design = validate_config(base)
    problem = tracking_problem(design, 1000, amplitude=30e-6, periods=10)
    r = MultipleShooting(problem).solve()
    if not r.success:
        raise SystemExit(f"design_drift: the 1 kHz solve failed ({r.status})")
    u = r.u
    tracked = problem.tracked
    ref = np.nan_to_num(problem.reference_full)
    print(f"1 kHz input solved on the design model ({r.iterations} iterations)")
    print(f"{'smoothing A/m':>13s} {'grid':>7s} {'HI spacing A/m':>14s} "
          f"{'M after half cycle A/m':>22s} {'mean error %':>12s} {'rms error %':>11s}")
    for width, nc, ni in (QUICK if args.quick else CASES):
        cfg = validate_config(deep_merge(base, {"material": {
            "smoothing_width_A_per_m": width, "grid": {"n_coercive": nc, "n_interaction": ni}}}))
        act = Actuator(cfg)
        prepared = prepare(act)
        y = run_drive(act, u, prepared)["y_meas"]
        e = (y - ref)[tracked]
        label = "sharp" if width is None else f"{width:g}"
        print(f"{label:>13s} {f'{nc}x{ni}':>7s} {interaction_spacing(cfg):14.0f} "
              f"{float(prepared.state[act.layout.M]):22.0f} "
              f"{100 * np.mean(e) / np.ptp(y[tracked]):12.2f} "
              f"{percent_rms_error(y[tracked], ref[tracked]):11.2f}", flush=True)


if __name__ == "__main__":
    main()
