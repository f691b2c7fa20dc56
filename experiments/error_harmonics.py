"""Split the tracking errors of an `hocp run` results folder into their mean, the first
three harmonics of the reference frequency and the rest.

Each part is given in the unit of eq. (35): RMS over the tracked samples (t >= 0) in
percent of the displacement's peak-to-peak, on the measured displacement; the parts are
orthogonal up to the horizon's end effects, so their squares add up to about the total's.
A gain or phase mismatch at the reference frequency shows as h1, a distorted loop shape
as h2, h3 and the rest, a drifting operating point as the mean.

Run:  python experiments/error_harmonics.py results/table3 [more folders]
      (a results folder, or a folder of case folders as experiments/mismatch_budget.py
      writes them)
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from hysteresis_ocp.metrics import percent_rms_error


def parts(t, r, y, f):
    """{"total", "mean", "h1", "h2", "h3", "rest"}: percent of ptp(y), as eq. (35)."""
    e = y - r
    scale = 100 / np.ptp(y)
    out = {"total": percent_rms_error(y, r), "mean": scale * np.mean(e)}
    res = e - np.mean(e)
    for h in (1, 2, 3):
        A = np.column_stack([np.sin(2 * np.pi * h * f * t), np.cos(2 * np.pi * h * f * t)])
        comp = A @ np.linalg.lstsq(A, res, rcond=None)[0]
        res = res - comp
        out[f"h{h}"] = scale * np.sqrt(np.mean(comp ** 2))
    out["rest"] = scale * np.sqrt(np.mean(res ** 2))
    return out


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("folders", nargs="+")
    args = a.parse_args()
    print(f"{'folder':24s} {'case':18s} {'controller':10s} "
          + " ".join(f"{k:>6s}" for k in ("total", "mean", "h1", "h2", "h3", "rest")))
    for folder in args.folders:
        runs = Path(folder, "runs") if Path(folder, "runs").is_dir() else Path(folder)
        for run in sorted(p for p in runs.iterdir() if p.is_dir()):
            f = float(run.name.split("Hz")[0])
            for ctl in ("pi", "open_loop", "hybrid"):
                path = run / f"{ctl}.csv"
                if not path.exists():
                    continue
                d = np.genfromtxt(path, delimiter=",", names=True)
                m = d["t_s"] >= -1e-12
                p = parts(d["t_s"][m], d["r_m"][m], d["y_meas_m"][m], f)
                print(f"{Path(folder).name[:24]:24s} {run.name[:18]:18s} {ctl:10s} "
                      + " ".join(f"{v:6.3f}" for v in p.values()))


if __name__ == "__main__":
    main()
