"""Speed of the direct methods, side by side in one run: the full transcription (every
moment fraction a shooting state) and the condensed one (the default), on the paper's
frequencies, horizons, Table 3's 100 Hz case, warm starts and the whole `hocp solve`
from process start to files written.

Run:  python benchmarks/ocp_speed.py [--config oty77.yaml] [--methods full,condensed]
          [--parts paper,horizon,table3,warm,cli] [--repeat 3] [--periods 2,5,10,20]
          [--freqs 1000,300] [--set KEY=VALUE ...]

Times are CPU-time medians over ``--repeat`` runs (``time.process_time`` of this
process for the solves; for the command, its child's user + system time from
``resource.getrusage``, and its wall time). ``--set KEY=VALUE`` (repeatable; the value is
read as YAML) changes the config of every part but ``table3``, which is always the rod
design model tracking the measurement (what ``experiments/table3.yaml`` solves).
``rms`` (not in the default parts) solves the paper cases with the rms-current bound in
the NLP from the start and as it enters by default, only if a solution exceeds it. The
script prints what it measures; it asserts nothing.
"""
from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import override_config
from hysteresis_ocp.ocp import tracking_problem, transcribe

PAPER = [(100, 4.25), (200, 4.25), (300, 4.25), (500, 4.25), (700, 4.25), (1000, 10)]
HEAD = (f"{'case':>24s} {'method':>9s} {'N':>5s} {'vars':>6s} {'build s':>7s} {'solve s':>7s} "
        f"{'iter':>4s} {'cost':>12s} {'error %':>9s}  status")


def solve_timed(problem, method, repeat, **options):
    """(transcription, result, build CPU s, solve CPU s): medians over ``repeat`` builds
    and solves (a build includes the initial guess's simulation)."""
    builds, solves = [], []
    for _ in range(repeat):
        t0 = time.process_time()
        ms = transcribe(problem, method=method, **options)
        t1 = time.process_time()
        r = ms.solve()
        solves.append(time.process_time() - t1)
        builds.append(t1 - t0)
    return ms, r, statistics.median(builds), statistics.median(solves)


def row(label, method, problem, ms, r, build, solve):
    print(f"{label:>24s} {method:>9s} {problem.N:5d} {ms.lbw.size:6d} {build:7.2f} {solve:7.2f} "
          f"{r.iterations:4d} {r.cost:12.6e} {r.percent_rms_error:9.2e}  {r.status}", flush=True)


def compare(label, problem, methods, repeat, **options):
    for m in methods:
        row(label, m, problem, *solve_timed(problem, m, repeat, **options))


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--config", default="oty77.yaml")
    a.add_argument("--methods", default="full,condensed")
    a.add_argument("--parts", default="paper,horizon,table3,warm,cli",
                   help="comma-separated subset of paper,horizon,table3,warm,cli,rms")
    a.add_argument("--repeat", type=int, default=3)
    a.add_argument("--freqs", help="comma-separated paper frequencies (Hz) for --parts paper")
    a.add_argument("--periods", help="comma-separated horizons in periods at 1 kHz for "
                   "--parts horizon (default 2,5,10,20)")
    a.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override, e.g. ocp.condensing_block_samples=100 (repeatable)")
    args = a.parse_args()
    parts, methods = set(args.parts.split(",")), args.methods.split(",")
    cfg = override_config(load_config(args.config), args.set)
    cases = PAPER if args.freqs is None else [
        c for c in PAPER if c[0] in {float(f) for f in args.freqs.split(",")}]
    print(f"config {cfg.name}, {cfg.numerics.substeps} substeps, condensing blocks of "
          f"{cfg.ocp.condensing_block_samples} samples; CPU-time medians of {args.repeat}")
    if "paper" in parts:
        print("\nPaper frequencies (30 um):\n" + HEAD)
        for f, per in cases:
            compare(f"{f} Hz, {per:g} periods", tracking_problem(cfg, f, periods=per),
                    methods, args.repeat)
    if "horizon" in parts:
        print("\nHorizon at 1 kHz:\n" + HEAD)
        for per in [float(x) for x in (args.periods or "2,5,10,20").split(",")]:
            compare(f"1 kHz, {per:g} periods", tracking_problem(cfg, 1000, periods=per),
                    methods, args.repeat)
    if "table3" in parts:
        rod = override_config(load_config("oty77-rod.yaml"), ["ocp.output=measurement"])
        print("\nTable 3's 100 Hz case (rod design model, measured output):\n" + HEAD)
        compare("100 Hz, 4.25 periods", tracking_problem(rod, 100), methods, args.repeat)
    if "warm" in parts:
        warm(cfg, methods)
    if "rms" in parts:
        print("\nThe rms-current bound in the NLP from the start, and only when exceeded:\n" + HEAD)
        for f, per in cases:
            p = tracking_problem(cfg, f, periods=per)
            for label, in_nlp in (("in the NLP", True), ("when exceeded", False)):
                compare(f"{f} Hz, {label}", p, methods, args.repeat, rms_in_nlp=in_nlp)
    if "cli" in parts:
        cli(args.config, methods, args.repeat)


def warm(cfg, methods):
    print("\nWarm start through an amplitude sweep at 1 kHz (same shape, 2 periods):\n" + HEAD)
    for m in methods:
        prev = prev_ms = None
        for amp in (26e-6, 28e-6, 30e-6, 32e-6):
            p = tracking_problem(cfg, 1000, amplitude=amp, periods=2)
            t0 = time.process_time()
            ms = transcribe(p, scale_like=prev_ms, method=m)
            t1 = time.process_time()
            cold = ms.solve()
            row(f"{amp * 1e6:g} um cold", m, p, ms, cold, t1 - t0, time.process_time() - t1)
            if prev is not None:
                t1 = time.process_time()
                r = ms.solve(warm=prev)
                row(f"{amp * 1e6:g} um warm", m, p, ms, r, 0.0, time.process_time() - t1)
            prev, prev_ms = cold, ms


def cli(config, methods, repeat):
    """The command from process start to files written: wall and CPU medians (the
    child's CPU, every thread), warm compiled-model cache (one untimed run first)."""
    print("\nhocp solve from process start to files written (warm cache):")
    print(f"{'command':>44s} {'wall s':>7s} {'CPU s':>7s}  exit")
    for extra in ([], ["--periods", "10"]):
        for m in methods:
            cmd = [sys.executable, "-m", "hysteresis_ocp.cli.main", "solve", "--config", config,
                   "--freq", "1000", *extra, "--method", m, "--quiet", "--force"]
            walls, cpus = [], []
            with tempfile.TemporaryDirectory() as tmp:
                for k in range(repeat + 1):
                    before = resource.getrusage(resource.RUSAGE_CHILDREN)
                    t0 = time.perf_counter()
                    proc = subprocess.run([*cmd, "--out", f"{tmp}/s"], capture_output=True)
                    wall = time.perf_counter() - t0
                    after = resource.getrusage(resource.RUSAGE_CHILDREN)
                    if k:                  # the first run may compile: not timed
                        walls.append(wall)
                        cpus.append(after.ru_utime - before.ru_utime
                                    + after.ru_stime - before.ru_stime)
            label = " ".join(["--freq 1000", *extra, "--method", m])
            print(f"{label:>44s} {statistics.median(walls):7.2f} {statistics.median(cpus):7.2f}"
                  f"  {proc.returncode}", flush=True)


if __name__ == "__main__":
    main()
