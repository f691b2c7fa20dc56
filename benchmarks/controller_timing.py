"""The real-time column outside a sweep: each feedback controller run on the rig on a
Table 3 sine, its command timed on the run's inputs by ``control.timing.time_command``
(the function the sweep's ``real_time:`` calls), beside the compensator's Python call
for inverse_pi (``InverseCompensator.run``, what benchmarks/compensator.py times).

    python benchmarks/controller_timing.py [--freq 500] [--repeats 5] [--controllers pi inverse_pi]
"""
import argparse
import time

import numpy as np

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import override_config
from hysteresis_ocp.control import ClosedLoop
from hysteresis_ocp.control.controllers import controller
from hysteresis_ocp.control.timing import PERCENTILE, time_command
from hysteresis_ocp.ocp.problem import sine_reference
from hysteresis_ocp.plant import build_plant


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", default="configs/oty77-rod.yaml")
    ap.add_argument("--plant", default="configs/oty77-rig.yaml")
    ap.add_argument("--freq", type=float, default=500.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--controllers", nargs="+", default=["pi", "inverse_pi"],
                    help="feedback controllers without a feedforward")
    args = ap.parse_args()
    design_cfg = override_config(load_config(args.design),
                                 ["control.pi.K_P_V_per_ppm=0.0108", "control.pi.integral_time_s=30"])
    loop, design = ClosedLoop(build_plant(load_config(args.plant))), build_plant(design_cfg)
    r = sine_reference(args.freq, 30e-6, 4.25, loop.dt)
    print(f"{args.plant} at {args.freq:g} Hz, {r.size - 1} samples, {args.repeats} timed passes")
    print(f"| controller | compute_us (median) | p{PERCENTILE:g} us | period_us | real_time |")
    print("|---|---|---|---|---|")
    for name in args.controllers:
        law = controller(name)
        extra = {"design": design} if law.needs_model else {}
        res = loop.run(r, gains=law.config_gains(design_cfg), controller=name, **extra)
        model = loop.model_for(law, design)[0] if law.needs_model else None
        t = time_command(law, model, res, loop.dt, repeats=args.repeats).as_record()
        print(f"| {name} | {t['compute_us']:.3g} | {t[f'compute_p{PERCENTILE:g}_us']:.3g} | "
              f"{t['period_us']:.4g} | {'yes' if t['real_time'] else 'no'} |")
        if name == "inverse_pi":        # the same compensator through its Python call
            comp = model.compensator
            y = res["y_meas_nominal"][1:] + model.y_remnant
            times = []
            for _ in range(args.repeats):
                t0 = time.process_time()
                comp.run(y, model.state0)
                times.append((time.process_time() - t0) / y.size)
            print(f"| (its compensator's Python call) | {np.median(times) * 1e6:.3g} | | | |")


if __name__ == "__main__":
    main()
