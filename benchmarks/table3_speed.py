"""Time of the paper's experiment sweep (issue 5): `hocp run experiments/table3.yaml` from
a cold start, i.e. into a new results folder so that no run is skipped, from process
start to the last file written.

Run:  python benchmarks/table3_speed.py [--empty-cache] [--jobs N]

``--empty-cache`` also points the compiled-model cache (HOCP_CACHE) at an empty folder,
so the rig's and the design model's step functions are compiled as on a machine's first
run. Target of issue 5: under 60 s on this 2-core machine. The script prints what it
measures; it asserts nothing.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--empty-cache", action="store_true",
                   help="compile the models again (an empty HOCP_CACHE)")
    p.add_argument("--jobs", type=int, help="passed to hocp run (default: its own)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ)
        if args.empty_cache:
            env["HOCP_CACHE"] = str(Path(tmp) / "cache")
        cmd = [sys.executable, "-m", "hysteresis_ocp.cli.main", "run",
               str(ROOT / "experiments" / "table3.yaml"), "--out", str(Path(tmp) / "table3")]
        if args.jobs:
            cmd += ["--jobs", str(args.jobs)]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
    cache = "empty compiled-model cache" if args.empty_cache else "compiled-model cache as it is"
    print(f"hocp run experiments/table3.yaml, {cache}: {wall:.1f} s from process start "
          f"(exit {proc.returncode}; target 60 s)")
    if proc.returncode != 0:
        print(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "(no message)")


if __name__ == "__main__":
    main()
