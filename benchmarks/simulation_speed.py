"""Simulation speed, this code beside a previous commit's, in one run (CPU time).

Run:  python benchmarks/simulation_speed.py [--seconds 1.0] [--rounds 3] [--baseline REV]
      [--hem-steps 73000] [--hem-baseline-steps 2000] [--no-baseline] [--runner-build]
      [--outputs]

Cases, each timed by CPU time (time.process_time) in a fresh process per round, this
code and the baseline alternating (``git archive REV`` of the package into a temporary
folder; default REV: the fork point of HEAD from main):

* plant simulation through the public API (``Actuator.simulate``) of ``--seconds`` of a
  300 Hz, 1 V DAC sine after the magnetization half cycle (read from the cache), for
  the default grid (configs/oty77.yaml), a fine grid (16 x 64) and the experiments' rig
  (configs/oty77-rig.yaml); printed as real-time factor, signal seconds per CPU second.
  The first drive (which builds the runners) is not timed; the build (compiled step,
  from the cache when warm) is printed apart.
* ``HEM.simulate`` of the docs/hem.md kernel on a 40 x 40 grid, a 100 Hz sine of
  40 +- 14 kA/m at dt = 1e-4 s, ``--hem-steps`` steps. The baseline ran it in CasADi's
  virtual machine, about 12 minutes for 73 000 steps: it is timed over
  ``--hem-baseline-steps`` and scaled to the same count (marked "scaled").

Medians and ranges over the rounds are printed. ``--outputs`` prints instead, for the
default, rod and rig configs, how far this code's outputs are from the baseline's (largest
difference over the peak-to-peak of each output, for a drive of 300 Hz and 1100 Hz sines
after the magnetization protocol). ``--active-counts`` prints instead, for
each plant, how many kernels are away from their limits (so evaluated in full) at the
fields of the drive's samples, on average. ``--runner-build`` prints instead how long
building ``mapaccum(n)`` of the default plant step takes for several n (why the runner
uses runs of power-of-two lengths, ``codegen.Accumulator``).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PLANTS = {"default 8x32": ("oty77.yaml", None), "fine 16x64": ("oty77.yaml", (16, 64)),
          "rig 24x96": ("oty77-rig.yaml", None)}


# --- worker: runs against whatever hysteresis_ocp is on the path ----------------------
def _plant(case: str, seconds: float) -> dict:
    from hysteresis_ocp.config import load_config, validate_config
    from hysteresis_ocp.config.loader import deep_merge, read_config_data, resolve_config_path
    from hysteresis_ocp.plant import Actuator
    from hysteresis_ocp.plant.protocol import prepare

    name, grid = PLANTS[case]
    cfg = load_config(name) if grid is None else validate_config(deep_merge(
        read_config_data(resolve_config_path(name)),
        {"material": {"grid": {"n_coercive": grid[0], "n_interaction": grid[1]}}}))
    t0 = time.process_time()
    act = Actuator(cfg)
    act.step_function
    build = time.process_time() - t0
    prepared = prepare(act)
    n = int(round(seconds / act.dt))
    u = np.sin(2 * np.pi * 300 * act.dt * np.arange(n))
    act.simulate(u, s0=prepared.state)                 # builds the runners
    t0 = time.process_time()
    act.simulate(u, s0=prepared.state)
    cpu = time.process_time() - t0
    return {"build_s": build, "cpu_s": cpu, "signal_s": n * act.dt, "kernels": act.hem.n}


def _hem(steps: int) -> dict:
    from hysteresis_ocp.hem import HEM, KernelParameters, LogNormal, Normal

    kernel = KernelParameters(eta=1 / 3.3, M_R=190e3, gamma=6.06e-7, tau=7.2e-9)
    hem = HEM(kernel, LogNormal(median=4e3, sigma=0.6), Normal(mean=0, std=30e3), 40, 40)
    dt = 1e-4
    H = 40e3 + 14e3 * np.sin(2 * np.pi * 100 * dt * np.arange(steps + 1))
    t0 = time.process_time()
    hem.simulate(H[:600], dt)                          # compiles (or loads) and builds
    build = time.process_time() - t0
    t0 = time.process_time()
    hem.simulate(H, dt)
    return {"build_s": build, "cpu_s": time.process_time() - t0, "steps": steps}


def _outputs(config: str, seconds: float, path: str) -> dict:
    """The outputs of a drive after the protocol, saved to ``path`` (npz)."""
    from hysteresis_ocp.config import load_config
    from hysteresis_ocp.plant import Actuator
    from hysteresis_ocp.plant.protocol import prepare

    act = Actuator(load_config(config))
    prepared = prepare(act)
    t = act.dt * np.arange(int(round(seconds / act.dt)))
    u = 0.8 * np.sin(2 * np.pi * 300 * t) + 0.3 * np.sin(2 * np.pi * 1100 * t)
    res = act.simulate(u, s0=prepared.state)
    np.savez(path, **{k: res[k] for k in act.outputs})
    return {}


OUTPUT_CONFIGS = ("oty77.yaml", "oty77-rod.yaml", "oty77-rig.yaml")


def compare_outputs(codes: dict, seconds: float, tmp: str) -> None:
    (label, path), (base_label, base_path) = codes.items()
    print(f"largest |{label} - {base_label}| over the peak-to-peak, {seconds:g} s of drive")
    for config in OUTPUT_CONFIGS:
        runs = []
        for j, tree in enumerate((path, base_path)):
            target = str(Path(tmp) / f"out{j}.npz")
            _run(tree, f"outputs:{config}:{target}", seconds, 0)
            runs.append(dict(np.load(target)))
        parts = []
        for key, new in runs[0].items():
            old = runs[1][key]
            span = np.ptp(old[np.isfinite(old)]) or 1.0
            ok = np.isfinite(old) & np.isfinite(new)
            if not np.array_equal(np.isfinite(old), np.isfinite(new)):
                parts.append(f"{key} NaN pattern differs")
            elif not np.array_equal(old, new, equal_nan=True):
                parts.append(f"{key} {np.max(np.abs(new[ok] - old[ok])) / span:.1e}")
        print(f"{config:16s} " + (", ".join(parts) if parts else "bitwise identical"))


def worker(args) -> None:
    if args.case.startswith("outputs:"):
        _, config, path = args.case.split(":", 2)
        out = _outputs(config, args.seconds, path)
    else:
        out = _hem(args.steps) if args.case == "hem" else _plant(args.case, args.seconds)
    print(json.dumps(out))


# --- driver -----------------------------------------------------------------------------
def _baseline_tree(rev: str, tmp: str) -> Path:
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "hysteresis_ocp", "configs"],
                             capture_output=True, check=True).stdout
    with tarfile.open(fileobj=__import__("io").BytesIO(archive)) as tar:
        tar.extractall(tmp, filter="data")
    return Path(tmp)


def _run(path: Path, case: str, seconds: float, steps: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(path), OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, __file__, "--worker", case, "--seconds",
                           str(seconds), "--steps", str(steps)],
                          capture_output=True, text=True, env=env, cwd=ROOT)
    if proc.returncode != 0:
        raise RuntimeError(f"{case} under {path}: {proc.stderr.strip().splitlines()[-1]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _summary(values) -> str:
    v = np.asarray(values)
    return f"{np.median(v):8.3f} ({v.min():.3f}-{v.max():.3f})"


def active_counts(seconds: float) -> None:
    """Mean number of kernels away from their limits at the drive's sample fields."""
    from hysteresis_ocp.config import load_config, validate_config
    from hysteresis_ocp.config.loader import deep_merge, read_config_data, resolve_config_path
    from hysteresis_ocp.hem.active import limit_thresholds
    from hysteresis_ocp.plant import Actuator
    from hysteresis_ocp.plant.protocol import prepare

    for case, (name, grid) in PLANTS.items():
        cfg = load_config(name) if grid is None else validate_config(deep_merge(
            read_config_data(resolve_config_path(name)),
            {"material": {"grid": {"n_coercive": grid[0], "n_interaction": grid[1]}}}))
        act = Actuator(cfg)
        n = int(round(seconds / act.dt))
        res = act.simulate(np.sin(2 * np.pi * 300 * act.dt * np.arange(n)),
                           s0=prepare(act).state)
        hem, p = act.hem, act.hem.kernel
        Zf, Zs = limit_thresholds(p, act.h)
        HI, Hc = np.array(hem.HI).ravel(), np.array(hem.Hc).ravel()
        He = res["H"][:, None] + HI
        z1, z2 = -p.a * (He + Hc), p.a * (He - Hc)
        at_limit = (z1 >= Zs) | (z2 >= Zs) | ((z1 <= -Zf) & (z2 <= -Zf))
        print(f"plant {case:13s}: {hem.n} kernels, {(~at_limit).sum(1).mean():.1f} away from "
              f"their limits on average (Zf {Zf:.2f}, Zs {Zs:.2f}: {Zf / p.a:.4g} and "
              f"{Zs / p.a:.4g} A/m)")


def runner_build_times(lengths=(511, 512, 1000, 2048, 5000, 10000, 20000)) -> None:
    """Time to build ``step_function.mapaccum(n)`` (not to run it), s, for each n."""
    from hysteresis_ocp.config import load_config
    from hysteresis_ocp.plant import Actuator

    f = Actuator(load_config("oty77.yaml")).step_function
    for n in lengths:
        t0 = time.perf_counter()
        f.mapaccum(n)
        print(f"mapaccum({n}) of the plant step: built in {time.perf_counter() - t0:.3f} s")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--rounds", type=int, default=3, help="processes per case and code")
    p.add_argument("--baseline", default=None, help="git revision to compare with "
                   "(default: the fork point of HEAD from main)")
    p.add_argument("--no-baseline", action="store_true")
    p.add_argument("--hem-steps", type=int, default=73000)
    p.add_argument("--hem-baseline-steps", type=int, default=2000)
    p.add_argument("--cases", default="default 8x32,fine 16x64,rig 24x96,hem")
    p.add_argument("--runner-build", action="store_true")
    p.add_argument("--active-counts", action="store_true")
    p.add_argument("--outputs", action="store_true", help="compare outputs with the baseline")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--steps", type=int, default=0, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        args.case = args.worker
        return worker(args)
    if args.runner_build:
        return runner_build_times()
    if args.active_counts:
        return active_counts(args.seconds)
    if args.rounds < 1 or args.seconds <= 0 or args.hem_steps < 1:
        p.error("--rounds, --seconds and --hem-steps must be positive")
    cases = [c.strip() for c in args.cases.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        codes = {"this code": ROOT}
        if not args.no_baseline:
            rev = args.baseline or subprocess.run(
                ["git", "-C", str(ROOT), "merge-base", "HEAD", "main"],
                capture_output=True, text=True, check=True).stdout.strip()
            codes[f"baseline {rev[:8]}"] = _baseline_tree(rev, tmp)
        if args.outputs:
            if args.no_baseline:
                p.error("--outputs compares with a baseline")
            return compare_outputs(codes, args.seconds, tmp)
        print(f"CPU time, median (range) of {args.rounds} processes each; "
              f"{args.seconds:g} s of drive; real-time factor = signal s / CPU s")
        for case in cases:
            results = {label: [] for label in codes}
            for _ in range(args.rounds):               # alternate the codes
                for label, path in codes.items():
                    steps = args.hem_steps if label == "this code" else args.hem_baseline_steps
                    results[label].append(_run(path, case, args.seconds, steps))
            for label, rs in results.items():
                if case == "hem":
                    scale = args.hem_steps / rs[0]["steps"]
                    note = "" if scale == 1 else f"  (timed over {rs[0]['steps']} steps, scaled)"
                    print(f"HEM.simulate 40x40, {args.hem_steps} steps, {label:18s} CPU s "
                          f"{_summary([r['cpu_s'] * scale for r in rs])}{note}")
                else:
                    print(f"plant {case:13s} ({rs[0]['kernels']:4d} kernels) {label:18s} "
                          f"real-time factor {_summary([r['signal_s'] / r['cpu_s'] for r in rs])}"
                          f"  build s {_summary([r['build_s'] for r in rs])}")


if __name__ == "__main__":
    main()
