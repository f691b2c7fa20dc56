"""``hocp fit``: estimate chosen parameters of a config from recorded drives."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from ..config import load_config
from ..errors import InputError
from .. import io
from ..fit.data import COLUMNS_HELP, read_recording
from ..fit.estimate import fit
from ..fit.plant_model import make_problem
from ..plant import PLANTS
from ..fit.report import report_text, write_config, write_config_data, write_outputs
from ..fit.scale import fit_scale

HELP = f"""Identification (paper Section 3.4): nonlinear least squares of the simulated
displacement against one or more recordings: for the magnetostrictive actuator driven
by the recorded current (and, with a voltage column, fitting the current-voltage
relation too); for any other plant type its own plant driven by the recorded DAC
command (column V_dac_V), the measured current fitted too. Recordings are CSVs sampled
at the config's rig rate with columns {COLUMNS_HELP}; hocp simulate writes them. Writes
the fitted config (valid for every other command) and a report folder: report.txt and
report.json (fit error per recording, values with 95 % intervals from the Jacobian,
correlations, what the data cannot separate), fit-<name>.csv and loops-<name>.png
(measured and fitted loops). Parameters: the plant type's fittable keys; {'; '.join(
f"{k}: {', '.join(p.fittable)}" for k, p in PLANTS.items() if p.fittable)}. Exits with
1 if the solver stops before converging (the report says so). --scale instead fits the force
scale alone in closed form, the config's plant driven by the recorded DAC command
(docs/fit.md, "The force scale")."""


def add_parser(sub) -> None:
    p = sub.add_parser("fit", help="fit config parameters to recordings", description=HELP)
    p.add_argument("data", nargs="+", metavar="DATA", help="recording CSV files")
    p.add_argument("--config", metavar="PATH", default=None,
                   help="start config (YAML); default: the packaged oty77.yaml")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--params", metavar="LIST",
                      help="comma-separated config keys to fit, e.g. "
                           "force.a1_N_per_A_m,material.coercive.median_A_per_m")
    what.add_argument("--scale", action="store_true",
                      help="fit only the force scale (a1 and a2 times one factor; a piezo "
                           "stack's d33), in closed form, with the config's whole plant "
                           "driven by each recording's V_dac_V (exact on data of the config itself; docs/fit.md)")
    p.add_argument("--out", required=True, metavar="FITTED.yaml", help="fitted config to write")
    p.add_argument("--report", metavar="DIR", default=None,
                   help="report folder (default: FITTED-report next to --out)")
    p.add_argument("--skip-s", type=float, default=0.0, metavar="S",
                   help="leave the first S seconds of each recording out of the residuals "
                        "(default 0)")
    p.add_argument("--no-voltage", action="store_true",
                   help="fit the displacement only, even where a voltage was recorded")
    p.add_argument("--max-evaluations", type=int, default=60, metavar="N",
                   help="model evaluations per solver pass (default 60)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing fitted config and report folder")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(run=run)


def _written_by_fit(path: Path) -> bool:
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.readline().startswith("# Fitted by hocp fit")
    except (OSError, UnicodeDecodeError):
        return False


def run(args) -> int:
    cfg = load_config(args.config)
    names = [n.strip() for n in (args.params or "").split(",") if n.strip()]
    if not (math.isfinite(args.skip_s) and args.skip_s >= 0):
        raise InputError(f"--skip-s {args.skip_s:g}: must be >= 0 and finite")
    if args.max_evaluations < 1:
        raise InputError(f"--max-evaluations {args.max_evaluations}: must be >= 1")
    out = Path(args.out)
    if out.suffix not in (".yaml", ".yml"):
        raise InputError(f"--out {out}: name a .yaml file for the fitted config")
    if out.is_dir():
        raise InputError(f"--out {out}: is a folder; name a .yaml file")
    if out.exists() and not args.force:
        raise InputError(f"--out {out}: exists; choose another name or pass --force to replace it")
    if out.exists() and not _written_by_fit(out):
        raise InputError(f"--out {out}: a config hocp fit did not write (no '# Fitted by hocp "
                         "fit' first line); it is never replaced, even with --force")
    if not out.parent.is_dir():
        raise InputError(f"--out {out}: folder {out.parent} does not exist")
    report_dir = Path(args.report) if args.report else out.with_name(out.stem + "-report")
    folder = io.ResultFolder(report_dir, args.force, "--report" if args.report else "--out")
    recordings = [read_recording(p, cfg.rig.sample_rate_Hz) for p in args.data]
    if args.scale:
        return _run_scale(args, cfg, recordings, out, report_dir, folder)
    problem = make_problem(cfg, names, recordings, skip_s=args.skip_s,
                           displacement_only=args.no_voltage)

    from tqdm import tqdm
    bar = tqdm(total=2 * args.max_evaluations, desc="fit", unit="eval", leave=False,
               disable=True if args.quiet else None)

    def progress(stage, sol):
        if not args.quiet:
            bar.write(f"  {stage}: {sol.nfev} evaluations, cost {sol.cost:.6g} ({sol.message})")

    def evaluated(stage, cost):
        bar.set_postfix_str(f"{stage}, cost {cost:.4g}", refresh=False)
        bar.update()

    try:
        result = fit(problem, args.max_evaluations, progress, evaluated)
    finally:
        bar.close()
    title = (f"hocp fit: {', '.join(names)} of {cfg.name} ({args.config or 'oty77.yaml'}) "
             f"from {', '.join(str(p) for p in args.data)}")
    header = (f"Fitted by hocp fit from {args.config or 'oty77.yaml'} and "
              f"{', '.join(Path(p).name for p in args.data)}\nfitted keys: {', '.join(names)}\n"
              f"report: {report_dir}")
    with folder as d:
        write_outputs(d, problem, result, title, out)
        write_config(out, result, header)
    if not result.success:
        print(f"hocp fit: the solver stopped before converging ({result.status}); "
              f"results in {out} and {report_dir} are marked so", file=sys.stderr)
        return 1
    if not args.quiet:
        print(report_text(problem, result, title), end="")
        print(f"wrote {out} and {report_dir}/")
    return 0


def _run_scale(args, cfg, recordings, out: Path, report_dir: Path, folder) -> int:
    """``hocp fit --scale``: fit.scale.fit_scale on the recordings' DAC commands."""
    for r in recordings:
        if r.V_dac is None:
            raise InputError(f"{r.path}: --scale needs the DAC command (column V_dac_V), "
                             f"which drives the model; has {', '.join(r.columns.values())}")
    for given, name in ((args.no_voltage, "--no-voltage"), (args.skip_s > 0, "--skip-s"),
                        (args.max_evaluations != 60, "--max-evaluations")):
        if given:
            raise InputError(f"{name}: not with --scale (a closed form on every sample of "
                             "the displacement)")
    r = fit_scale(cfg, [(rec.V_dac, rec.y) for rec in recordings], source=str(out))
    names = list(r.start)
    lines = [f"hocp fit --scale: the force scale of {cfg.name} ({args.config or 'oty77.yaml'}) "
             f"from {', '.join(str(p) for p in args.data)}", "",
             f"scale {r.scale:.6g} (95 % interval {r.ci95[0]:.6g}-{r.ci95[1]:.6g}), closed form, "
             f"{r.seconds:.2f} s", ""]
    lines += [f"  {k}: {v:g} -> {v * r.scale:.6g}" for k, v in r.start.items()]
    lines += ["", "recordings (displacement after the fit):"]
    lines += [f"  {rec.path}: {n} samples, rms error {e * 1e9:.2f} nm "
              f"({100 * e / np.ptp(rec.y):.3f} % of p-p), offset {c * 1e9:.1f} nm"
              for rec, n, e, c in zip(recordings, r.samples, r.rms_error_m, r.offsets_m)]
    text = "\n".join(lines) + "\n"
    header = (f"Fitted by hocp fit --scale from {args.config or 'oty77.yaml'} and "
              f"{', '.join(Path(p).name for p in args.data)}\nfitted keys: {', '.join(names)} "
              f"(times {r.scale:.6g})\nreport: {report_dir}")
    with folder as d:
        (d / "report.txt").write_text(text)
        io.write_json(d / "report.json", {
            "method": "scale", "scale": r.scale, "ci95": list(r.ci95),
            "values": r.values, "start": r.start, "seconds": r.seconds,
            "recordings": [{"file": str(rec.path), "samples": n, "rms_error_m": e, "offset_m": c}
                           for rec, n, e, c in zip(recordings, r.samples, r.rms_error_m,
                                                   r.offsets_m)]})
        write_config_data(out, r.config, header, "closed form (converged)")
    if not args.quiet:
        print(text, end="")
        print(f"wrote {out} and {report_dir}/")
    return 0
