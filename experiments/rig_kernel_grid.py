"""What kernel smoothing and grid the mismatched rig (configs/oty77-rig.yaml) can afford.

For the rod actuator, a 100 Hz sine of 0.605 DAC volts (the 60 um loop) after the
magnetization half cycle, on kernel/grid combinations: the roughness of the loop (RMS of
the displacement and of the current left after removing their first 25 harmonics, in %
of the peak-to-peak; a staircase of kernel flips is broadband), the largest current step
between samples beyond the smooth signal's, and the cost per sample.

Run:  python experiments/rig_kernel_grid.py [--quick]     (a few minutes)
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from hysteresis_ocp.config import validate_config
from hysteresis_ocp.config.loader import deep_merge, read_config_data, resolve_config_path
from hysteresis_ocp.plant import Actuator
from hysteresis_ocp.plant.protocol import prepare, run_drive

F, AMP, PERIODS, HARMONICS = 100.0, 0.605, 2, 25


def rough(v, dt):
    """RMS of v beyond its first HARMONICS harmonics over the last period, % of ptp; and
    the largest sample-to-sample jump of that remainder."""
    n = int(round(1 / F / dt))
    v = v[-n:]
    c = np.fft.rfft(v)
    c[HARMONICS + 1:] = 0
    rest = v - np.fft.irfft(c, n)
    return 100 * np.sqrt(np.mean(rest**2)) / np.ptp(v), np.max(np.abs(np.diff(rest)))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer combinations")
    args = p.parse_args()
    base = read_config_data(resolve_config_path("oty77-rod.yaml"))
    cases = [(1000, 8, 32), (300, 8, 32), (300, 16, 64), (100, 16, 64), (None, 8, 32),
             (None, 16, 64), (None, 24, 96)]
    if args.quick:
        cases = [(1000, 8, 32), (None, 8, 32), (None, 16, 64)]
    print(f"{'smoothing A/m':>13s} {'grid':>7s} {'states':>6s} {'us/sample':>9s} "
          f"{'y rough %':>9s} {'i rough %':>9s} {'max i jump A':>12s} {'y p-p um':>8s}")
    for width, nc, ni in cases:
        cfg = validate_config(deep_merge(base, {"material": {
            "smoothing_width_A_per_m": width, "grid": {"n_coercive": nc, "n_interaction": ni}}}))
        act = Actuator(cfg)
        act.step_function
        prep = prepare(act)
        u = AMP * np.sin(2 * np.pi * F * act.dt * np.arange(int(round(PERIODS / F / act.dt))))
        act.simulate(u[:10], s0=prep.state)               # warm the runner
        t0 = time.perf_counter()
        res = run_drive(act, u, prep)
        wall = time.perf_counter() - t0
        ry, _ = rough(res["y"], act.dt)
        ri, jump = rough(res["i"], act.dt)
        print(f"{str(width):>13s} {nc:>3d}x{ni:<3d} {act.hem.n:6d} {1e6 * wall / u.size:9.0f} "
              f"{ry:9.3f} {ri:9.3f} {jump:12.4f} {1e6 * np.ptp(res['y']):8.1f}", flush=True)


if __name__ == "__main__":
    main()
