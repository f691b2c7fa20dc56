"""What limits controller mpc on the rig: it runs on the design model itself, on the
design model with one group of the rig's differences at a time, and on the rig.

The plant is configs/oty77-rod.yaml (the MPC's design model) with the rig's
(configs/oty77-rig.yaml) values of one group of keys; the MPC's settings are the design
config's ``control.mpc`` (with ``--set`` overrides). References as the sweep's: a 30 um
sine after the 0.5 ms lead-in, 4.25 periods (10 at 1 kHz), percent RMS error (35) on
the measurement from the end of the lead-in.

Run:  python experiments/mpc_mismatch.py [--freq 100 300 1000] [--set control.mpc.KEY=V ...]
                                         [--rig-only]
      (prints a Markdown table; about a minute per frequency)
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import deep_merge, override_config, validate_config
from hysteresis_ocp.control import ClosedLoop
from hysteresis_ocp.ocp.problem import sine_reference
from hysteresis_ocp.plant import build_plant

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
GROUPS = {
    "the design model itself": {},
    "output scale (a1 +3 %)": {"force": {"a1_N_per_A_m": None}},
    "kernel: sharp, 24 x 96 grid": {"material": {"smoothing_width_A_per_m": None, "grid": None}},
    "densities (coercive, interaction)": {"material": {"coercive": None, "interaction": None}},
    "electrical (chi_m, tau, coil, bias, amplifier)": {
        "material": {"chi_m": None, "tau_s": None},
        "coil": {"resistance_ohm": None, "bias_field_A_per_m": None},
        "rig": {"amplifier": None}},
    "rod (E, damping, 40 states)": {"structure": {"rod": {"youngs_modulus_Pa": None,
                                                          "damping_Pa_s": None, "modes": None}}},
    "the rig (all of them, and its noise)": "rig",
}


def pick(rig: dict, keys: dict) -> dict:
    """The rig's values at the key paths of ``keys`` (leaves None)."""
    return {k: pick(rig[k], v) if isinstance(v, dict) else rig[k] for k, v in keys.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--freq", type=float, nargs="+", default=[100, 300, 1000])
    ap.add_argument("--set", nargs="*", default=[])
    ap.add_argument("--rig-only", action="store_true", help="the last row only")
    args = ap.parse_args()
    design_cfg = load_config(CONFIGS / "oty77-rod.yaml")
    design_cfg = override_config(design_cfg, args.set) if args.set else design_cfg
    design = build_plant(design_cfg)
    rig_data = load_config(CONFIGS / "oty77-rig.yaml").model_dump()
    base = design_cfg.model_dump()
    lead = int(round(design_cfg.ocp.reference.lead_in_s / design.dt))
    print("| plant |" + "".join(f" {f:g} Hz |" for f in args.freq))
    print("|---|" + "---|" * len(args.freq))
    for name, keys in GROUPS.items():
        if args.rig_only and keys != "rig":
            continue
        data = rig_data if keys == "rig" else deep_merge(base, pick(rig_data, keys))
        loop = ClosedLoop(build_plant(validate_config(data, name)))
        errors = []
        for f in args.freq:
            r = np.concatenate([np.zeros(lead), sine_reference(
                f, 30e-6, 10 if f >= 1000 else 4.25, loop.dt)])
            errors.append(loop.run(r, controller="mpc", design=design).percent_rms_error(
                start=lead))
        print(f"| {name} |" + "".join(f" {e:.3g} |" for e in errors), flush=True)


if __name__ == "__main__":
    main()
