"""Identify the design model on the virtual rig, as the paper identified its model on the
actuator (Section 3.4), with nothing but hocp commands.

Run:  python experiments/identify_rig.py [--out results/identify-rig] [--force]
           [--params KEY,KEY,...] [--no-voltage]

1. `hocp simulate --plant configs/oty77-rig.yaml` records the rig, with its own sensor
   noise and ADC quantization, at the paper's characterization drives (60 um minor loops
   at 100, 200, 300 and 500 Hz) and at 1 kHz, the top of the band the controllers are
   run in.
2. `hocp fit` starts from the unidentified design model configs/oty77-rod.yaml (smoothed
   kernel, 8 x 32 grid) and fits every parameter of it that the rig's calibration offsets
   touch and that the recordings can determine (docs/control.md lists the offsets,
   docs/fit.md what the data can separate). The rig's amplifier gain and corner are not
   fittable keys: what they leave is part of the honest mismatch.
3. The fitted config and its report are OUT/oty77-rod-identified.yaml and
   OUT/oty77-rod-identified-report/. The commands are printed as they run. About 25 min
   on one core (the fit 22 min). The outcome, a negative result (the fitted model is
   not a better description of the rig), is in docs/fit.md.

`--params force.a1_N_per_A_m --no-voltage` is the narrower calibration a user would try
first, the displacement scale alone (36 s); also a negative result, in docs/fit.md.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "configs" / "oty77-rig.yaml"
START = ROOT / "configs" / "oty77-rod.yaml"
# frequency (Hz), DAC amplitude (V), periods: 60 um loops (docs/model.md calibration
# facts) and a 1 kHz drive of the same stroke
DRIVES = [(100, 0.605, 2), (200, 0.833, 3), (300, 1.113, 4), (500, 1.767, 5), (1000, 3.0, 10)]
PARAMS = ["material.coercive.median_A_per_m", "material.coercive.sigma",
          "material.interaction.std_A_per_m", "material.chi_m", "material.tau_s",
          "force.a1_N_per_A_m", "structure.rod.youngs_modulus_Pa",
          "structure.rod.damping_Pa_s", "coil.resistance_ohm", "coil.bias_field_A_per_m"]


def hocp(*args):
    cmd = [sys.executable, "-m", "hysteresis_ocp.cli.main", *map(str, args)]
    print("$ hocp " + " ".join(map(str, args)), flush=True)
    done = subprocess.run(cmd)
    if done.returncode not in (0, 1):        # 1: the fit stopped early; the report says so
        sys.exit(done.returncode)
    return done.returncode


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--out", type=Path, default=ROOT / "results" / "identify-rig")
    a.add_argument("--params", default=",".join(PARAMS),
                   help="comma-separated keys to fit (default: the ten the offsets touch)")
    a.add_argument("--no-voltage", action="store_true",
                   help="fit the displacement only (hocp fit --no-voltage)")
    a.add_argument("--force", action="store_true", help="replace an earlier run's files")
    args = a.parse_args()
    force = ["--force"] if args.force else []
    t0 = time.perf_counter()
    recordings = []
    for f, amp, periods in DRIVES:
        folder = args.out / f"rec-{f}Hz"
        hocp("simulate", "--config", START, "--plant", RIG, "--freq", f, "--amplitude", amp,
             "--periods", periods, "--out", folder, *force)
        recordings.append(folder / "simulate.csv")
    t1 = time.perf_counter()
    fitted = args.out / "oty77-rod-identified.yaml"
    rc = hocp("fit", *recordings, "--config", START, "--params", args.params,
              "--out", fitted, "--max-evaluations", 80, *force,
              *(["--no-voltage"] if args.no_voltage else []))
    print(f"recorded {len(DRIVES)} drives in {t1 - t0:.0f} s; fit in "
          f"{time.perf_counter() - t1:.0f} s{'' if rc == 0 else ' (stopped early)'}")


if __name__ == "__main__":
    main()
