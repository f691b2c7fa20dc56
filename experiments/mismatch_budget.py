"""What each of the rig's calibration offsets costs the open-loop and hybrid controllers.

Table 3's cases at 500 Hz and up (experiments/table3_uncalibrated.yaml: design model oty77-rod.yaml,
rig oty77-rig.yaml, the same PI gains, noise and error measure) are run again with one
of the rig's parameter offsets set back to the design model's value at a time, then
with all of them set back (what the sharp kernel, its fine grid, the unreduced rod and
the noise leave), then with the noise off as well. The optimal input is solved once per
frequency and shared by every variant, so the rows differ by the rig only; the first row
is uncalibrated Table 3 itself. ``--experiment`` takes another experiment file's design, gains and
noise instead (its cases from 500 Hz up), e.g. experiments/table3_fine_design.yaml. Each
run is one unit of the sweep machinery (``experiment.sweep.run_unit``), whose files are
kept under the output folder (variant<k>/<case>/).

Run:  python experiments/mismatch_budget.py [--experiment experiments/table3_uncalibrated.yaml]
                                            [--out results/mismatch_budget]
      (3.7 minutes on one core for table3_uncalibrated.yaml; prints a Markdown table, writes
      budget.csv and budget.md)
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import ConfigError, at_key_path, deep_merge, read_yaml
from hysteresis_ocp.fit.params import get_value
from hysteresis_ocp.experiment.sweep import Experiment, ExperimentSpec, run_unit

HERE = Path(__file__).resolve().parent
TABLE3 = HERE / "table3_uncalibrated.yaml"
RIG = HERE.parent / "configs" / "oty77-rig.yaml"
FREQS = (500, 700, 1000)
# the rig's keys that are not calibration offsets: the kernel, its grid, the rod's full
# set of finite-element states and the noise
NOT_OFFSETS = ("material.smoothing_width_A_per_m", "material.grid", "structure.rod.modes",
               "rig.noise")


def leaves(data: dict, prefix: str = "") -> dict:
    """key path -> value of every leaf of a config mapping (NOT_OFFSETS kept whole)."""
    out = {}
    for k, v in data.items():
        path = f"{prefix}{k}"
        if isinstance(v, dict) and path not in NOT_OFFSETS:
            out.update(leaves(v, path + "."))
        else:
            out[path] = v
    return out


def offsets() -> dict[str, tuple]:
    """key path -> (rig value, design value), for the rig file's own keys that differ."""
    own = {k: v for k, v in read_yaml(RIG).items() if k not in ("extends", "name", "description")}
    design = load_config(RIG.parent / "oty77-rod.yaml")
    out = {}
    for path, value in leaves(own).items():
        if path in NOT_OFFSETS or isinstance(value, str):     # a density's type: the same
            continue
        design_value = get_value(design, path)
        if design_value != value:
            out[path] = (value, design_value)
    return out


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--experiment", default=str(TABLE3),
                   help="the experiment whose design, gains and noise are used (default "
                        "table3_uncalibrated.yaml; e.g. table3_fine_design.yaml)")
    a.add_argument("--out", default="results/mismatch_budget")
    a.add_argument("--force", action="store_true", help="write into a non-empty --out")
    args = a.parse_args()
    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.force:
        sys.exit(f"mismatch_budget: --out {out}: not empty; choose another or add --force")
    source = Path(args.experiment).resolve()
    base = read_yaml(source)
    if (source.parent / base.get("plant", "")).resolve() != RIG.resolve():
        sys.exit(f"mismatch_budget: {source.name}: its plant must be {RIG.name}, whose "
                 "offsets this script sets back")
    if base.get("calibration") is not None:
        sys.exit(f"mismatch_budget: {source.name}: has a calibration, which would be fitted "
                 "to each variant's rig; the rows share one uncalibrated solve (use "
                 "table3_uncalibrated.yaml)")
    base["cases"] = [c for c in base["cases"] if c["frequency_Hz"] in FREQS]
    base["controllers"] = ["open_loop", "hybrid"]
    offs = offsets()
    all_back = {}
    for path, (_, design_value) in offs.items():
        all_back = deep_merge(all_back, at_key_path(path, design_value))
    variants = [("rig as in the experiment", {})]
    variants += [(f"{p} {rv:g} -> {dv:g}", at_key_path(p, dv)) for p, (rv, dv) in offs.items()]
    variants += [("all offsets back", all_back),
                 ("all offsets back, no noise", deep_merge(all_back, at_key_path(
                     "rig.noise", {"displacement_V_rms": 0.0, "current_V_rms": 0.0})))]
    shared = {}                                    # one solve per frequency for all rows
    rows = []
    for k, (label, override) in enumerate(variants):
        spec = {**base, "name": f"budget{k}", "plant_overrides": override}
        exp = Experiment(ExperimentSpec.model_validate(spec), source)
        row = {"variant": label}
        for unit in exp.units:
            rec = run_unit(spec, str(source), unit, str(out / f"variant{k}" / unit["id"]),
                           shared.setdefault(unit["frequency_Hz"], {}))
            if rec["status"] != "done":
                sys.exit(f"mismatch_budget: {label}, {unit['id']}: {rec.get('reason')}")
            for ctl in ("open_loop", "hybrid"):
                row[f"{ctl} {unit['frequency_Hz']:g} Hz"] = rec["runs"][ctl]["percent_rms_error"]
        rows.append(row)
        print(f"{label:45s} " + " ".join(f"{v:6.3f}" for v in list(row.values())[1:]), flush=True)
    cols = list(rows[0])
    with open(out / "budget.csv", "w", newline="") as fh:       # percent RMS error (35)
        w = csv.writer(fh)
        w.writerow([c.replace(" ", "_") for c in cols])
        w.writerows([r["variant"]] + [f"{r[c]:.6g}" for c in cols[1:]] for r in rows)
    md = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    md += ["| " + " | ".join([r["variant"]] + [f"{r[c]:.3g}" for c in cols[1:]]) + " |"
           for r in rows]
    (out / "budget.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    try:
        main()
    except ConfigError as err:           # a missing or malformed experiment file: one line
        sys.exit(f"mismatch_budget: {err}")
