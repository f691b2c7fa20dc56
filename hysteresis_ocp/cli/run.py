"""``hocp run EXPERIMENT.yaml``: a sweep of controllers on the virtual rig (Table 3)."""
from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from tqdm import tqdm

from ..errors import InputError
from .. import cache, io
from ..experiment import draws_report, executors, tables
from ..experiment.sweep import MAX_CASES, Experiment, run_cases

HELP = """Run an experiment file: every case (frequency, periods, amplitude) and every
combination of its swept config keys, with each listed controller (PI, open-loop optimal,
hybrid) on the plant config, the optimal input solved on the design config; with a
`draws:`, on every plant drawn from the listed uncertainties. Runs in parallel over the
machine's cores, or on a Dask cluster with --executor dask (cases that differ only in PI
gains or plant keys share one solve; with a `calibration:` the design is first
calibrated on the plant's response to its optimal input, and solved again) with a
progress bar and writes
results/<name>/: runs/
(one folder per case: a CSV per controller, ocp.csv, unit.json), <name>.csv and
<name>.md (percent RMS error by eq. 35 with the square root, beside the paper's values)
and the figures. Started again, it skips the cases already finished; a case that fails
is recorded with its reason, the others go on, and the exit code is 1. Stopped (Ctrl-C,
SIGTERM), it stops its workers, writes the tables of the cases finished and exits with
130 (143); started again, it ends with the tables of an uninterrupted run."""


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run an experiment sweep (e.g. experiments/table3.yaml)",
                       description=HELP)
    p.add_argument("experiment", metavar="EXPERIMENT.yaml", help="experiment file")
    p.add_argument("--plant", metavar="PATH", default=None,
                   help="plant config to run on, instead of the file's plant")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="results folder (default: results/<experiment name>)")
    p.add_argument("--jobs", type=int, default=None,
                   help="parallel processes (default: the machine's cores; with --executor "
                        "dask and no --scheduler, the LocalCluster's workers)")
    p.add_argument("--executor", default="local", choices=sorted(executors.EXECUTORS),
                   help="where the cases run: local (a process pool, the default) or dask "
                        "(a Dask distributed cluster; needs the dask extra)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="with --executor dask: the cluster's scheduler (e.g. "
                        "tcp://host:8786; default: a LocalCluster of --jobs workers)")
    p.add_argument("--force", action="store_true",
                   help="discard the folder's results of an earlier or different experiment "
                        "and start over")
    p.add_argument("--max-cases", type=int, default=MAX_CASES, metavar="N",
                   help=f"run up to N cases (cases x swept combinations; default {MAX_CASES})")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(run=run)


def run(args) -> int:
    with _Stop() as stop:
        return _run(args, stop)


def _run(args, stop: "_Stop") -> int:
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
    executors.check(args.executor, args.scheduler)
    folder = Path(args.out or f"results/{exp.spec.name}")
    _claim(folder, exp, args.force)
    runs = folder / "runs"
    todo = [u for u in exp.units
            if (tables.read_record(runs / u["id"], u) or {}).get("status") != "done"]
    skipped = len(exp.units) - len(todo)
    if not args.quiet and skipped:
        print(f"{skipped} of {len(exp.units)} cases already finished in {folder}; running the rest")
    interrupted = False
    returned: dict[str, dict] = {}
    if todo and not stop.signum:
        limit_blas_threads()
        cache.root()      # an unwritable cache: its stand-in chosen (and said) once, for all
        pool = executors.executor(args.executor, min(jobs, len(exp.groups(todo))),
                                  args.scheduler)
        bar = tqdm(total=len(todo), desc=exp.spec.name, unit="case", disable=args.quiet)

        def done(rec: dict) -> None:
            returned[rec["id"]] = rec
            if rec["status"] != "done":
                bar.write(f"  {rec['id']}: FAILED ({rec['reason']})")
            bar.update()

        try:
            try:
                run_cases(exp, todo, runs, pool, on_record=done, waiting=stop.armed)
            except pool.lost:
                interrupted = "a worker died"   # what finished is kept; the next start resumes
        except KeyboardInterrupt:
            interrupted = "interrupted"
        finally:
            bar.close()
    # from here a signal only ends the run once the tables are written (atomically)
    records = tables.load_records(runs, exp.units, returned)
    written = tables.reports(folder, runs, records, exp.units, exp.spec)
    tabled = [f for f in written if not f.endswith(".png")]
    figs = [f for f in written if f.endswith(".png")]
    if exp.spec.draws is not None:   # Figures 9-11 of the first plant; the draws' distributions
        figs = tables.figures(folder, runs, [r for r in records if r["values"]["draw"] == 0],
                              exp.spec) + draws_report.write(folder, records, exp.spec)
    io.mark(folder, [*tabled, "summary.json", *figs])
    failed = [r for r in records if r["status"] != "done"]
    tables.write_atomically(folder / "summary.json", lambda p: io.write_json(p, {
        "experiment": exp.spec.name, "cases": len(records), "finished": len(records) - len(failed),
        "failed": [{"id": r["id"], "reason": r.get("reason", "")} for r in failed],
        "skipped_as_finished": skipped, "wall_s_this_start": time.perf_counter() - t0,
        "figures": figs}))
    if stop.signum and not interrupted:
        interrupted = "interrupted"
    if not args.quiet:
        print((folder / f"{exp.spec.name}.md").read_text())
        print(f"wrote {folder}/ ({time.perf_counter() - t0:.1f} s)")
    if interrupted:
        print(f"hocp run: {interrupted}; {len(records) - len(failed)} of {len(records)} cases "
              f"finished, tables written; run the same command again to resume", file=sys.stderr)
        return 128 + stop.signum if stop.signum else 130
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
    tables.write_atomically(manifest, lambda p: io.write_json(p, {
        "digest": exp.digest, "source": str(exp.source), "spec": exp.spec.model_dump()}))


class _Stop:
    """SIGINT and SIGTERM during ``hocp run``. While :meth:`armed` (the main process
    waits for its workers) the first one raises KeyboardInterrupt; at any other moment it
    is only remembered (``signum``) and the run ends after writing the tables, so that a
    Ctrl-C never leaves a half-written manifest or table behind."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum: int | None = None
        self._armed = False
        self._old: dict = {}

    def __enter__(self) -> "_Stop":
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._old.items():
            signal.signal(s, handler)

    def _handle(self, signum, frame) -> None:
        self.signum = self.signum or signum
        if self._armed:
            self._armed = False           # once: the cleanup after it is not cut short
            raise KeyboardInterrupt

    @contextmanager
    def armed(self):
        self._armed = True
        try:
            if self.signum:
                self._armed = False
                raise KeyboardInterrupt
            yield
        finally:
            self._armed = False
