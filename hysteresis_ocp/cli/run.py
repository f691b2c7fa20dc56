"""``hocp run EXPERIMENT.yaml``: a sweep of controllers on the virtual rig (Table 3)."""
from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from tqdm import tqdm

from ..errors import InputError
from .. import io
from ..experiment import tables
from ..experiment.sweep import MAX_CASES, Experiment, run_units

HELP = """Run an experiment file: every case (frequency, periods, amplitude) and every
combination of its swept config keys, with each listed controller (PI, open-loop optimal,
hybrid) on the plant config, the optimal input solved on the design config. Runs in
parallel over the machine's cores (cases that differ only in PI gains or plant keys
share one solve; with a `calibration:` the design is first calibrated on the plant's
response to its optimal input, and solved again) with a progress bar and writes
results/<name>/: runs/
(one folder per case: a CSV per controller, ocp.csv, unit.json), <name>.csv and
<name>.md (percent RMS error by eq. 35 with the square root, beside the paper's values)
and the figures. Started again, it skips the cases already finished; a case that fails
is recorded with its reason, the others go on, and the exit code is 1."""


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run an experiment sweep (e.g. experiments/table3.yaml)",
                       description=HELP)
    p.add_argument("experiment", metavar="EXPERIMENT.yaml", help="experiment file")
    p.add_argument("--plant", metavar="PATH", default=None,
                   help="plant config to run on, instead of the file's plant")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="results folder (default: results/<experiment name>)")
    p.add_argument("--jobs", type=int, default=None,
                   help="parallel processes (default: the machine's cores)")
    p.add_argument("--force", action="store_true",
                   help="discard the folder's results of an earlier or different experiment "
                        "and start over")
    p.add_argument("--max-cases", type=int, default=MAX_CASES, metavar="N",
                   help=f"run up to N cases (cases x swept combinations; default {MAX_CASES})")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(run=run)


def run(args) -> int:
    t0 = time.perf_counter()
    path = Path(args.experiment)
    if not path.exists():
        raise InputError(f"{path}: no such experiment file")
    exp = Experiment.load(path, args.max_cases)
    if args.plant is not None:
        plant = Path(args.plant)
        spec = exp.spec.model_copy(update={"plant": str(plant.resolve()) if plant.exists() else args.plant})
        exp = Experiment.from_spec(spec, path, args.max_cases)
    jobs = (os.cpu_count() or 1) if args.jobs is None else args.jobs
    if jobs < 1:
        raise InputError(f"--jobs {jobs}: must be >= 1")
    folder = Path(args.out or f"results/{exp.spec.name}")
    _claim(folder, exp, args.force)
    runs = folder / "runs"
    todo = [u for u in exp.units
            if (tables.read_record(runs / u["id"], u) or {}).get("status") != "done"]
    skipped = len(exp.units) - len(todo)
    if not args.quiet and skipped:
        print(f"{skipped} of {len(exp.units)} cases already finished in {folder}; running the rest")
    # one job per group of cases sharing a solve; longest first (samples ~ periods /
    # frequency), so that the pool ends together
    for u in todo:          # a calibration's recording noise: the group's, not the runner's
        u["leader"] = exp.group_leader(u["id"])
    groups = exp.groups(todo)
    groups.sort(key=lambda g: -g[0]["periods"] / g[0]["frequency_Hz"])
    spec_data = exp.spec.model_dump()
    interrupted = False
    returned: dict[str, dict] = {}
    if todo:
        workers = min(jobs, len(groups))
        limit_blas_threads()
        ctx = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
        bar = tqdm(total=len(todo), desc=exp.spec.name, unit="case", disable=args.quiet)
        try:
            futures = [pool.submit(run_units, spec_data, str(path), g,
                                   [str(runs / u["id"]) for u in g])
                       for g in groups]
            for f in as_completed(futures):
                for rec in f.result():
                    returned[rec["id"]] = rec
                    if rec["status"] != "done":
                        bar.write(f"  {rec['id']}: FAILED ({rec['reason']})")
                    bar.update()
        except (KeyboardInterrupt, BrokenProcessPool) as exc:
            # keep what finished (each case's unit.json); the next start resumes
            interrupted = "interrupted" if isinstance(exc, KeyboardInterrupt) else "a worker died"
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
        finally:
            bar.close()
            pool.shutdown(wait=True, cancel_futures=True)
    records = tables.load_records(runs, exp.units, returned)
    table = tables.rows(records, exp.spec)
    tables.write_tables(folder, exp.spec.name, table, exp.spec, records)
    figs = tables.figures(folder, runs, records, exp.spec)
    io.mark(folder, [f"{exp.spec.name}.csv", f"{exp.spec.name}.md", "summary.json", *figs])
    failed = [r for r in records if r["status"] != "done"]
    io.write_json(folder / "summary.json", {
        "experiment": exp.spec.name, "cases": len(records), "finished": len(records) - len(failed),
        "failed": [{"id": r["id"], "reason": r.get("reason", "")} for r in failed],
        "skipped_as_finished": skipped, "wall_s_this_start": time.perf_counter() - t0,
        "figures": figs})
    if not args.quiet:
        print((folder / f"{exp.spec.name}.md").read_text())
        print(f"wrote {folder}/ ({time.perf_counter() - t0:.1f} s)")
    if interrupted:
        print(f"hocp run: {interrupted}; {len(records) - len(failed)} of {len(records)} cases "
              f"finished, tables written; run the same command again to resume", file=sys.stderr)
        return 130
    if failed:
        print(f"hocp run: {len(failed)} of {len(records)} cases failed: "
              + "; ".join(f"{r['id']}: {r.get('reason', '')}" for r in failed), file=sys.stderr)
        return 1
    return 0


def limit_blas_threads() -> None:
    """One OpenBLAS thread per worker process (unless the user set OPENBLAS_NUM_THREADS):
    the pool already fills the cores, and BLAS threads of parallel IPOPT solves spinning
    against each other nearly doubled the wall time (Table 3: 359 s against 203 s,
    docs/experiments.md). Also with one worker, so that --jobs does not change the
    floating-point order and the numbers. Likewise one thread for the optimizer's
    mapped stage functions (HOCP_THREADS, codegen.eval_threads). Spawned workers
    inherit the environment."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("HOCP_THREADS", "1")


def _claim(folder: Path, exp: Experiment, force: bool) -> None:
    """Make ``folder`` this experiment's: new, or resumed if it holds the same experiment;
    with ``force``, an earlier hocp results folder is discarded; a folder of anything
    else is never touched."""
    here = Path.cwd().resolve()
    if folder.resolve() in (here, *here.parents):
        raise InputError(f"--out {folder}: is the working folder or one above it")
    manifest = folder / "experiment.json"
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--out {folder}: exists and is not a folder")
    if folder.exists() and any(folder.iterdir()):
        if not (folder / io.MARKER).exists():
            raise InputError(f"--out {folder}: holds files hocp did not write; choose another --out")
        try:
            same = json.loads(manifest.read_text()).get("digest") == exp.digest
        except (OSError, ValueError, AttributeError):
            same = False
        if not same and not force:
            raise InputError(f"{folder}: holds results of a different experiment (or of an "
                             "earlier version of this file); pass --force to discard them or "
                             "choose another --out")
        if force:
            io.refuse_foreign(folder)
            shutil.rmtree(folder)
    folder.mkdir(parents=True, exist_ok=True)
    io.mark(folder, ["experiment.json", "runs"])
    io.write_json(manifest, {"digest": exp.digest, "source": str(exp.source),
                             "spec": exp.spec.model_dump()})
