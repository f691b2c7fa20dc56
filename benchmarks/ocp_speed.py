"""Speed of the direct solver (issue 3): build and solve time, iterations and NLP size at
the paper's frequencies, growth with the horizon, warm starts through a sweep, and the
whole `hocp solve --freq 1000 --periods 10` from process start to files written.

Run:  python benchmarks/ocp_speed.py [--config oty77.yaml]
          [--parts paper,horizon,windows,warm,cli,rms] [--periods 10,20]
          [--freqs 1000,300] [--set ocp.output=measurement --set ocp.ipopt.mu_strategy=monotone]

``--set KEY=VALUE`` (repeatable; the value is read as YAML) changes the config of the
paper, horizon, warm and rms parts, so the comparisons in docs/ocp.md are one command
each; ``--freqs`` picks paper frequencies. ``rms`` (not in the default parts) solves the
paper cases with the rms-current bound in the NLP from the start and as it enters by
default, only if a solution exceeds it (docs/ocp.md, "The problem").

Targets (issue 3): the 1 kHz, 10-period case under 2 s from process start; solve time
at most linear in the horizon; warm starts cutting iterations. The script prints what it
measures; it asserts nothing.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import override_config
from hysteresis_ocp.ocp import MultipleShooting, tracking_problem
from hysteresis_ocp.ocp.windows import solve_in_windows, solve_tracking

PAPER = [(100, 4.25), (200, 4.25), (300, 4.25), (500, 4.25), (700, 4.25), (1000, 10)]


def row(label, N, r, ms=None):
    """One result; ``ms`` (the transcription) gives the NLP size, absent for windows."""
    size = f"{ms.lbw.size:7d}" if ms is not None else f"{'windows':>7s}"
    print(f"{label:>22s} {N:6d} {size} {r.build_s:7.1f} {r.solve_s:8.1f} "
          f"{r.iterations:5d} {1e3 * r.solve_s / max(r.iterations, 1):8.0f} "
          f"{r.percent_rms_error:9.2e}  {r.status}", flush=True)


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--config", default="oty77.yaml")
    a.add_argument("--parts", default="paper,horizon,windows,warm,cli",
                   help="comma-separated subset of paper,horizon,windows,warm,cli,rms")
    a.add_argument("--freqs", help="comma-separated paper frequencies (Hz) for --parts paper")
    a.add_argument("--periods", help="comma-separated horizons in periods at 1 kHz for "
                   "--parts horizon (default 2,5,10,20) and windows (default 10,20,40)")
    a.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override, e.g. ocp.ipopt.mu_strategy=monotone (repeatable)")
    args = a.parse_args()
    parts = set(args.parts.split(","))
    cfg = load_config(args.config)
    cfg = override_config(cfg, args.set)
    cases = PAPER if args.freqs is None else [
        c for c in PAPER if c[0] in {float(f) for f in args.freqs.split(",")}]
    head = (f"{'case':>22s} {'N':>6s} {'vars':>7s} {'build s':>7s} {'solve s':>8s} {'iter':>5s} "
            f"{'ms/iter':>8s} {'error %':>9s}  status")
    print(f"config {cfg.name}, {cfg.numerics.substeps} substeps")
    if "paper" in parts:
        paper(cfg, head, cases)
    periods = None if args.periods is None else [float(x) for x in args.periods.split(",")]
    if "horizon" in parts:
        horizon(cfg, head, periods or (2, 5, 10, 20))
    if "windows" in parts:
        windows(cfg, periods or (10, 20, 40))
    if "warm" in parts:
        warm(cfg, head)
    if "cli" in parts:
        cli(args.config)
    if "rms" in parts:
        rms(cfg, head, cases)


def paper(cfg, head, cases):
    """As hocp solve does it: one NLP, or windows if the config sets ocp.window_samples."""
    print("\nPaper frequencies (30 um):")
    print(head)
    for f, per in cases:
        p = tracking_problem(cfg, f, periods=per)
        r, ms = solve_tracking(p)
        row(f"{f} Hz, {per:g} periods", p.N, r, ms)



def horizon(cfg, head, periods):
    print("\nHorizon at 1 kHz (solve time per sample should stay flat):")
    print(head)
    for per in periods:
        ms = MultipleShooting(tracking_problem(cfg, 1000, periods=per))
        row(f"1 kHz, {per:g} periods", ms.problem.N, ms.solve(), ms)



def windows(cfg, periods):
    """Long horizons in windows (ocp.window_samples, default 100 kept + 50 overlap): time
    per sample against the horizon, and the cost against one NLP up to 20 periods."""
    samples = cfg.ocp.window_samples or 100
    overlap = cfg.ocp.window_overlap_samples
    print(f"\nWindows of {samples} kept + {overlap} overlap samples at 1 kHz:")
    print(f"{'case':>22s} {'N':>6s} {'windows':>7s} {'solve s':>8s} {'iter':>5s} "
          f"{'ms/sample':>9s} {'cost/full':>9s} {'error %':>9s}  status")

    def line(label, p, r, n_windows, ratio=""):
        print(f"{label:>22s} {p.N:6d} {n_windows:>7} {r.solve_s:8.1f} {r.iterations:5d} "
              f"{1e3 * r.solve_s / p.N:9.0f} {ratio:>9s} {r.percent_rms_error:9.2e}  {r.status}",
              flush=True)

    for per in periods:
        p = tracking_problem(cfg, 1000, periods=per)
        r = solve_in_windows(p, samples, overlap)
        full = MultipleShooting(p).solve() if per <= 20 else None
        ratio = f"{r.cost / full.cost:.3f}" if full is not None and full.success else ""
        line(f"1 kHz, {per:g} periods", p, r, len(r.stats["windows"]), ratio)
        if full is not None:
            line("  one NLP", p, full, "-")



def warm(cfg, head):
    print("\nWarm start through an amplitude sweep at 1 kHz (same shape, 2 periods):")
    print(head)
    prev = prev_ms = None
    for amp in (26e-6, 28e-6, 30e-6, 32e-6):
        ms = MultipleShooting(tracking_problem(cfg, 1000, amplitude=amp, periods=2),
                              scale_like=prev_ms)
        cold = ms.solve()
        row(f"{amp * 1e6:g} um cold", ms.problem.N, cold, ms)
        if prev is not None:
            row(f"{amp * 1e6:g} um warm", ms.problem.N, ms.solve(warm=prev), ms)
        prev, prev_ms = cold, ms



def rms(cfg, head, cases):
    print("\nThe rms-current bound in the NLP from the start, and only when exceeded:")
    print(head)
    for f, per in cases:
        p = tracking_problem(cfg, f, periods=per)
        for label, in_nlp in (("in the NLP", True), ("when exceeded", False)):
            ms = MultipleShooting(p, rms_in_nlp=in_nlp)
            row(f"{f} Hz, {label}", p.N, ms.solve(), ms)


def cli(config):
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "hysteresis_ocp.cli.main", "solve",
                               "--config", config, "--freq", "1000", "--periods", "10",
                               "--out", f"{tmp}/s", "--quiet"], capture_output=True, text=True)
        wall = time.perf_counter() - t0
    print(f"\nhocp solve --freq 1000 --periods 10, process start to files written: "
          f"{wall:.1f} s (exit {proc.returncode}; target 2 s)")


if __name__ == "__main__":
    main()
