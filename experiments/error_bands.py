"""Split the tracking errors of an `hocp run` results folder into frequency bands.

Each band's part is the error's Fourier components in it (the tracked samples, t >= 0,
no window), given in the unit of eq. (35): RMS in percent of the measured displacement's
peak-to-peak; the bands' squares add up to the total's (Parseval).

With ``--by-period`` it gives instead the error over each whole period of the reference
(the case's ``frequency_Hz`` in its unit.json; a case without one is left out) and the first period's share of the total:
eq. (35) over the run with every later sample's error taken as zero.

Run:  python experiments/error_bands.py results/controllers [--controllers hybrid hybrid_mpc]
      [--edges 150 350 1000 3000]      (Hz; the last band ends at Nyquist)  [--by-period]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def bands(t, r, y, edges):
    """(total, [part per band]): percent of ptp(y), eq. (35); bands split at ``edges``."""
    e = y - r
    n, dt = e.size, t[1] - t[0]
    f = np.fft.rfftfreq(n, dt)
    power = np.abs(np.fft.rfft(e)) ** 2
    power[1:] *= 2                                   # the one-sided spectrum
    if n % 2 == 0:
        power[-1] /= 2                               # (Nyquist appears once)
    scale = 100 / np.ptp(y)
    cuts = np.concatenate([[-1.0], edges, [np.inf]])
    parts = [scale * np.sqrt(power[(f > a) & (f <= b)].sum()) / n for a, b in zip(cuts, cuts[1:])]
    return scale * np.sqrt(np.mean(e ** 2)), parts


def by_period(t, r, y, f):
    """([eq. (35) over each whole period], the first period's share of the total)."""
    e, scale, P = y - r, 100 / np.ptp(y), 1.0 / f
    periods = [scale * np.sqrt(np.mean(e[(t >= k * P - 1e-12) & (t < (k + 1) * P - 1e-12)] ** 2))
               for k in range(int(np.floor(t[-1] / P + 1e-9)))]
    return periods, scale * np.sqrt(np.sum(e[t < P - 1e-12] ** 2) / e.size)


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("folder")
    a.add_argument("--controllers", nargs="+", default=["open_loop", "hybrid", "hybrid_mpc", "mpc"])
    a.add_argument("--edges", nargs="+", type=float, default=[150, 350, 1000, 3000])
    a.add_argument("--by-period", action="store_true")
    args = a.parse_args()
    if args.by_period:
        print("| case | controller | each period | first period's share |")
        print("|---|---|---|---|")
    else:
        print_bands_header(sorted(args.edges))
    for run in sorted(p for p in Path(args.folder, "runs").iterdir() if p.is_dir()):
        for ctl in args.controllers:
            path = run / f"{ctl}.csv"
            f = json.loads((run / "unit.json").read_text()).get("frequency_Hz")
            if not path.exists() or (args.by_period and not f):
                continue
            d = np.genfromtxt(path, delimiter=",", names=True)
            m = d["t_s"] >= -1e-12
            t, r, y = d["t_s"][m], d["r_m"][m], d["y_meas_m"][m]
            if args.by_period:
                periods, first = by_period(t, r, y, f)
                print(f"| {run.name} | {ctl} | {', '.join(f'{p:.3g}' for p in periods)} | {first:.3g} |")
            else:
                total, parts = bands(t, r, y, sorted(args.edges))
                print(f"| {run.name} | {ctl} | {total:.3g} |" + "".join(f" {p:.3g} |" for p in parts))


def print_bands_header(edges):
    names = [f"<= {edges[0]:g} Hz"] + [f"{lo:g}-{hi:g} Hz" for lo, hi in zip(edges, edges[1:])] \
        + [f"> {edges[-1]:g} Hz"]
    print("| case | controller | total |" + "".join(f" {b} |" for b in names))
    print("|---|---|---|" + "---|" * len(names))


if __name__ == "__main__":
    main()
