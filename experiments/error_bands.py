"""Split the tracking errors of an `hocp run` results folder into frequency bands.

Each band's part is the error's Fourier components in it (the tracked samples, t >= 0,
no window), given in the unit of eq. (35): RMS in percent of the measured displacement's
peak-to-peak; the bands' squares add up to the total's (Parseval).

Run:  python experiments/error_bands.py results/controllers [--controllers hybrid hybrid_mpc]
      [--edges 150 350 1000 3000]      (Hz; the last band ends at Nyquist)
"""
from __future__ import annotations

import argparse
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


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("folder")
    a.add_argument("--controllers", nargs="+", default=["open_loop", "hybrid", "hybrid_mpc", "mpc"])
    a.add_argument("--edges", nargs="+", type=float, default=[150, 350, 1000, 3000])
    args = a.parse_args()
    edges = sorted(args.edges)
    names = [f"<= {edges[0]:g} Hz"] + [f"{lo:g}-{hi:g} Hz" for lo, hi in zip(edges, edges[1:])] \
        + [f"> {edges[-1]:g} Hz"]
    print("| case | controller | total |" + "".join(f" {b} |" for b in names))
    print("|---|---|---|" + "---|" * len(names))
    for run in sorted(p for p in Path(args.folder, "runs").iterdir() if p.is_dir()):
        for ctl in args.controllers:
            path = run / f"{ctl}.csv"
            if not path.exists():
                continue
            d = np.genfromtxt(path, delimiter=",", names=True)
            m = d["t_s"] >= -1e-12
            total, parts = bands(d["t_s"][m], d["r_m"][m], d["y_meas_m"][m], edges)
            print(f"| {run.name} | {ctl} | {total:.3g} |" + "".join(f" {p:.3g} |" for p in parts))


if __name__ == "__main__":
    main()
