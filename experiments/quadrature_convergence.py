"""Quadrature convergence of the default HEM (configs/oty77.yaml's kernel and densities).

Run:  python experiments/quadrature_convergence.py [--reference 48x192]

Field histories sampled at 10 kHz: the magnetization half cycle (bias 40 kA/m plus
28.5 kA/m, the 1 V half cycle's field), then 4 periods of a 300 Hz minor loop of
+-14 kA/m about the bias. Prints, for each grid, the RMS error of M against the
reference grid relative to the range of M in each part, and writes nothing else.
"""
from __future__ import annotations

import argparse

import numpy as np

from hysteresis_ocp.config import load_config
from hysteresis_ocp.plant.material import build_hem


def histories(cfg, dt=1e-4):
    Hb, n = cfg.coil.bias_field_A_per_m, cfg.coil.turns_per_m
    t1 = np.arange(int(0.5 / dt)) * dt
    major = Hb + n * 4.6 * np.sin(2 * np.pi * t1)
    t2 = np.arange(int(4 / 300 / dt)) * dt
    minor = Hb + 14e3 * np.sin(2 * np.pi * 300 * t2)
    H = np.concatenate([major, minor])
    return H, slice(0, major.size), slice(major.size, None), dt


def run(cfg, nc, ni, H, dt):
    m = cfg.material.model_copy(update={"grid": cfg.material.grid.model_copy(
        update={"n_coercive": nc, "n_interaction": ni})})
    return build_hem(m).simulate(H, dt).M


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="oty77.yaml")
    p.add_argument("--reference", default="48x192")
    args = p.parse_args()
    cfg = load_config(args.config)
    H, major, minor, dt = histories(cfg)
    rc, ri = map(int, args.reference.split("x"))
    ref = run(cfg, rc, ri, H, dt)
    print(f"reference grid {rc}x{ri}; RMS error of M / range of M")
    print(f"{'grid':>8s}  {'half cycle':>10s}  {'300 Hz minor loop':>17s}")
    for nc, ni in ((4, 16), (8, 16), (8, 32), (16, 32), (8, 64), (16, 64), (24, 96)):
        M = run(cfg, nc, ni, H, dt)
        e = [np.sqrt(np.mean((M[s] - ref[s]) ** 2)) / np.ptp(ref[s]) for s in (major, minor)]
        mark = "  <- default" if (nc, ni) == (cfg.material.grid.n_coercive,
                                            cfg.material.grid.n_interaction) else ""
        print(f"{nc:>3d}x{ni:<4d}  {e[0]:10.2e}  {e[1]:17.2e}{mark}")


if __name__ == "__main__":
    main()
