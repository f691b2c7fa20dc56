"""Controller mpc's compute against its real-time budget: CPU time of its Functions alone
(CasADi's VM around the compiled design-model step and the QP solver's C code), each
call timed through a FunctionBuffer (no DM conversion; the least of 5 evaluations at
the same arguments, ``timed``), at the states of a design-model run under a 2 V, 500 Hz
DAC sine. The machine's load average is printed beside.

Per sample: the observer (correction and the model's step) and the feedback (the QP
about the prepared base); per update: the preparation (2M + N model steps). An update
period of M samples must hold the preparation and M samples' observer and feedback:

    per update = preparation + sum over its M samples of (observer + feedback)

printed as median, 99th percentile and maximum over the updates, against M dt.

    python benchmarks/mpc.py [--config oty77-rod.yaml] [--horizon N] [--interval M]
        [--solver daqp] [--samples 400]
"""
import argparse
import os
import time

import numpy as np

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import override_config
from hysteresis_ocp.control import mpc
from hysteresis_ocp.plant import build_plant


def timed(f, *args, repeat: int = 5) -> float:
    """CPU seconds of one evaluation of ``f`` at ``args`` (numpy), in place: the least
    of ``repeat`` evaluations at the same arguments. The evaluation is deterministic, so
    that is its cost without what other processes on a shared machine add (their cache
    evictions and preemptions); the variation from state to state, which a real-time
    bound must cover, stays: one figure per state."""
    buf, run = f.buffer()
    ins = [np.ascontiguousarray(np.atleast_1d(np.asarray(a, float))) for a in args]
    outs = [np.zeros(f.numel_out(j)) for j in range(f.n_out())]
    for j, a in enumerate(ins):
        buf.set_arg(j, memoryview(a))
    for j, o in enumerate(outs):
        buf.set_res(j, memoryview(o))
    run()                                             # warm the memory
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        run()
        times.append(time.process_time() - t0)
    return float(np.min(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="oty77-rod.yaml")
    ap.add_argument("--horizon", type=int)
    ap.add_argument("--interval", type=int)
    ap.add_argument("--solver")
    ap.add_argument("--samples", type=int, default=400)
    args = ap.parse_args()
    sets = [f"control.mpc.{k}={v}" for k, v in (("horizon_samples", args.horizon),
                                                ("update_interval_samples", args.interval),
                                                ("solver", args.solver)) if v is not None]
    cfg = load_config(args.config)
    cfg = override_config(cfg, sets) if sets else cfg
    model = mpc.build_model(build_plant(cfg), cfg.control.mpc)
    N, M, n, dt = model.N, model.M, model.n, model.plant.dt
    k = np.arange(args.samples)
    u = 2.0 * np.sin(2 * np.pi * 500 * dt * k)
    X = model.plant.simulate(u, s0=model.x0, noise=np.zeros((2, k.size)), keep_states=True).states
    observer, feedback = mpc.observer_function(model), mpc.feedback_function(model)
    prepare = mpc.preparation_function(model)
    window = mpc.window_function(model)
    plan = np.array([u[min(j, k.size - 1)] for j in range(N)])
    per_sample, updates = [], []
    for start in range(0, k.size - N - 2 * M, M):
        t_prep = timed(prepare, X[:, start], u[start:start + N])
        base = np.array(prepare(X[:, start], u[start:start + N])).ravel()
        t_samples = 0.0
        for j in range(M):
            s = start + M + j
            x_b = np.array(window(j, base)[0]).ravel()
            t = timed(observer, X[:, s], 0.0, 0.0, u[s])
            t += timed(feedback, X[:, s], 0.0, u[s:s + N], x_b, u[s:s + N],
                       np.zeros(N), np.zeros(N), u[s - 1], 1.0)
            per_sample.append(t)
            t_samples += t
        updates.append(t_prep + t_samples)
    us = lambda v: 1e6 * np.asarray(v)   # noqa: E731
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"{args.config}: {n} states, horizon N = {N}, update every M = {M} samples "
          f"({1 / (M * dt):g} Hz), solver {model.settings.solver}, "
          f"{model.settings.substeps} substep(s) per sample")
    print("| CPU, us | median | 99th percentile | max | period |")
    print("|---|---|---|---|---|")
    for name, v, period in (("per sample (observer + feedback)", per_sample, dt),
                            ("per update (preparation + M samples)", updates, M * dt)):
        v = us(v)
        print(f"| {name} | {np.median(v):.0f} | {np.percentile(v, 99):.0f} | {v.max():.0f} "
              f"| {period * 1e6:.0f} |")
    worst = np.percentile(us(updates), 99) / (M * dt * 1e6)
    print(f"99th percentile per update is {100 * worst:.0f} % of its period: "
          f"{'fits' if worst < 1 else 'does NOT fit'} in real time")


if __name__ == "__main__":
    main()
