"""Plant simulation speed as a real-time factor (signal seconds per wall-clock second).

Run:  python benchmarks/simulation_speed.py [--seconds 1.0] [--repeat 1] [--runner-build]

For the default grid (configs/oty77.yaml, 8 x 32 kernels), a fine grid (16 x 64) and the
virtual rig of the experiments (configs/oty77-rig.yaml: distributed rod, sharp kernel on
24 x 96), one second of a 300 Hz, 1 V DAC sine at the 10 kHz rig rate after the
magnetization half cycle. Prints the build time (CasADi graph and C compilation, or
loading the cached library) and the half cycle's time separately from the simulation
time, and first the time of one kernel evaluation, the unit of all of it. The drive's
first run (which also builds the mapaccum runners, see ``codegen.Accumulator``) is
printed apart; the simulation time is of the runs after it. With ``--repeat N`` those
are N and the best and the median are printed (the machine's timings vary by tens of
percent from run to run). ``--runner-build`` prints instead how long building
``mapaccum(n)`` of the default plant step takes for several n (why ``Actuator.simulate``
uses the power-of-two runs of ``codegen.Accumulator``). Target of issue 2: real-time
factor >= 100 on the default grid.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import deep_merge, read_config_data, resolve_config_path
from hysteresis_ocp.config import validate_config
from hysteresis_ocp.plant import Actuator
from hysteresis_ocp.plant.protocol import prepare


def measure(cfg, seconds: float, repeat: int = 1) -> dict:
    t0 = time.perf_counter()
    act = Actuator(cfg)
    act.step_function
    build = time.perf_counter() - t0
    t0 = time.perf_counter()
    prepared = prepare(act, cache=False)      # the simulation, not the cache read
    protocol = time.perf_counter() - t0
    n = int(round(seconds / act.dt))
    u = np.sin(2 * np.pi * 300 * act.dt * np.arange(n))
    t0 = time.perf_counter()
    act.simulate(u, s0=prepared.state)       # builds the mapaccum runners it needs, once
    first = time.perf_counter() - t0
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        act.simulate(u, s0=prepared.state)
        walls.append(time.perf_counter() - t0)
    best, median = min(walls), float(np.median(walls))
    return {"kernels": act.hem.n, "substeps": act.substeps, "build_s": build,
            "protocol_s": protocol, "first_s": first, "us_per_sample": 1e6 * best / n,
            "us_per_sample_median": 1e6 * median / n, "real_time_factor": seconds / best}


def kernel_ns(cfg, n: int = 25600, repeats: int = 30) -> float:
    """Time of one HEM kernel evaluation (fraction, magnetization and dM/dH, compiled as
    the simulator's are), ns: the best of ``repeats`` calls over n kernels of the
    config's grid at fields spread over 20-60 kA/m."""
    import casadi as ca

    from hysteresis_ocp.codegen import compile_function

    hem = Actuator(cfg).hem
    f = hem.kernel_function.map(n)
    args = f.mx_in()
    run = compile_function(ca.Function("kernel_speed", args, f.call(args)))
    rng = np.random.default_rng(0)
    reps = -(-n // hem.n)
    values = [rng.uniform(0, 1, n), rng.uniform(20e3, 60e3, n),
              np.tile(np.array(hem.HI).ravel(), reps)[:n],
              np.tile(np.array(hem.Hc).ravel(), reps)[:n],
              np.full(n, 1 / (cfg.rig.sample_rate_Hz * cfg.numerics.substeps))]
    dm = [ca.DM(v[None, :]) for v in values]
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(*dm)
        best = min(best, time.perf_counter() - t0)
    return 1e9 * best / n


def runner_build_times(cfg, lengths=(511, 512, 1000, 2048, 5000, 10000, 20000)) -> None:
    """Time to build ``step_function.mapaccum(n)`` (not to run it), s, for each n."""
    f = Actuator(cfg).step_function
    for n in lengths:
        t0 = time.perf_counter()
        f.mapaccum(n)
        print(f"mapaccum({n}) of the plant step: built in {time.perf_counter() - t0:.3f} s")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--repeat", type=int, default=1,
                   help="runs of each simulation; the best and the median are printed")
    p.add_argument("--runner-build", action="store_true",
                   help="only the build times of mapaccum(n) of the plant step")
    args = p.parse_args()
    if args.repeat < 1:
        p.error(f"--repeat {args.repeat}: must be at least 1")
    cfg = load_config("oty77.yaml")
    if args.runner_build:
        return runner_build_times(cfg)
    print(f"one HEM kernel evaluation (value and dM/dH, compiled), default config: "
          f"{kernel_ns(cfg):.0f} ns ({Actuator(cfg).hem.kernel_function.n_instructions()} "
          "CasADi instructions)")
    base = read_config_data(resolve_config_path("oty77.yaml"))
    grids = {"default 8x32": load_config("oty77.yaml"),
             "fine 16x64": validate_config(deep_merge(
                 base, {"material": {"grid": {"n_coercive": 16, "n_interaction": 64}}})),
             "rig 24x96": load_config("oty77-rig.yaml")}
    print(f"{'grid':14s} {'kernels':>7s} {'substeps':>8s} {'build s':>8s} {'half cycle s':>12s} "
          f"{'first run s':>11s} {'us/sample':>10s} {'median':>8s} {'real-time factor':>17s}")
    for name, cfg in grids.items():
        r = measure(cfg, args.seconds, args.repeat)
        print(f"{name:14s} {r['kernels']:7d} {r['substeps']:8d} {r['build_s']:8.2f} "
              f"{r['protocol_s']:12.2f} {r['first_s']:11.2f} {r['us_per_sample']:10.1f} "
              f"{r['us_per_sample_median']:8.1f} {r['real_time_factor']:17.3f}")


if __name__ == "__main__":
    main()
