"""How far the mismatched rig is from each design model, at the drive level of Table 3.

The same DAC sine (amplitude 30 um / |P_design(f)| from the design model's
linearization) drives a design model and the rig (configs/oty77-rig.yaml), both after
their protocol; printed is the percent RMS error (35) of the rig's true displacement
against the design model's: roughly what an open-loop input that is exact on the design
model would leave on the rig. Also the rig's measured-vs-true difference (sensor lag and
noise), which no controller acting on the measurement can remove.

Run:  python experiments/rig_mismatch.py      (about a minute)
"""
from __future__ import annotations

import numpy as np

from hysteresis_ocp.config import load_config
from hysteresis_ocp.control.design import linearize
from hysteresis_ocp.metrics import percent_rms_error
from hysteresis_ocp.plant import Actuator
from hysteresis_ocp.plant.protocol import prepare, run_drive

FREQS = (100, 200, 300, 500, 700, 1000)


def main():
    rig = Actuator(load_config("oty77-rig.yaml"))
    rig_prep = prepare(rig)
    print(f"{'design model':14s} " + " ".join(f"{f:>7d}" for f in FREQS) + "   (Hz; % RMS)")
    sensor = []
    for name in ("oty77.yaml", "oty77-rod.yaml"):
        cfg = load_config(name)
        model = Actuator(cfg)
        prep = prepare(model)
        P = linearize(cfg).frequency_response(np.array(FREQS, float))
        row = []
        for f, p in zip(FREQS, P):
            n = int(round((10 if f == 1000 else 4.25) / f / model.dt))
            u = 30e-6 / abs(p) * np.sin(2 * np.pi * f * model.dt * np.arange(n))
            y_model = run_drive(model, u, prep)["y"]
            res = run_drive(rig, u, rig_prep)
            row.append(percent_rms_error(res["y"], y_model))
            if name == "oty77.yaml":
                sensor.append(percent_rms_error(res["y_meas"], res["y"]))
        print(f"{cfg.name:14s} " + " ".join(f"{e:7.2f}" for e in row), flush=True)
    print(f"{'rig y_meas-y':14s} " + " ".join(f"{e:7.2f}" for e in sensor))


if __name__ == "__main__":
    main()
