"""What a finished sweep reports: the error table (CSV and Markdown, beside the paper's
values) and the figures (analogues of the paper's Figures 9, 10 and 11)."""
from __future__ import annotations

import csv
import io as textio
import json
import os
from pathlib import Path

import numpy as np

from .. import io
from ..control.controllers import CONTROLLERS
from . import plots



def _number(v) -> float:
    """A number from a record: null (written for NaN, see io.write_json) is NaN."""
    return float("nan") if v is None else float(v)


def describe_load(d: dict | None) -> str:
    """A setting's load in words (``DisturbanceSpec``), "" for none."""
    if not d:
        return ""
    what = (f"{d['amplitude_N']:g} N step" if d["kind"] == "step" else
            f"{d['amplitude_N']:g} N sine at {d['frequency_Hz']:g} Hz")
    return f"{what} on {d['input'] or 'the tip'} from {d['start_s'] * 1e3:g} ms"


def _timing_cells(run: dict) -> dict:
    """A run's real-time columns (``control.timing``), if it was timed."""
    tm = run.get("timing")
    if not tm:
        return {}
    high = next(k for k in tm if k.startswith("compute_p"))
    return {"compute_us": tm["compute_us"], high: tm[high], "period_us": tm["period_us"],
            "real_time": "yes" if tm["real_time"] else "no"}


def rows(records: list[dict], spec) -> list[dict]:
    """One row per unit and controller (failed runs included, with their reason); a
    setting's rows also say what each controller knew of the reference and the load, a
    timed run (``real_time``) its compute against its period."""
    out = []
    for rec in records:
        for ctl in spec.controllers:
            run = rec.get("runs", {}).get(ctl, {"status": "failed", "reason": rec.get("reason", "")})
            f = rec["frequency_Hz"]
            paper = None if f is None else spec.paper.get(ctl, {}).get(float(f))
            extra = {}
            if rec.get("setting") is not None or "reference" in rec:
                extra["setting"] = rec.get("setting", "")
                extra["reference_known"] = run.get("reference_known", "")
                extra["load"] = describe_load(rec.get("disturbance"))
            if spec.calibration is not None and CONTROLLERS[ctl].feedforward:
                extra["uncalibrated_percent_rms_error"] = _number(
                    rec.get("calibration", {}).get("uncalibrated", {}).get(ctl))
            out.append({
                "run": rec["id"], "frequency_Hz": rec["frequency_Hz"], "periods": rec["periods"],
                "amplitude_m": rec["amplitude_m"], **{k: v for k, v in rec["values"].items()},
                "controller": ctl, "status": run["status"],
                "percent_rms_error": _number(run.get("percent_rms_error")),
                "percent_rms_error_true": _number(run.get("percent_rms_error_true")),
                "percent_rms_error_measured": _number(run.get("percent_rms_error_measured")),
                "paper_percent": float("nan") if paper is None else paper,
                **extra, **_timing_cells(run), "reason": run.get("reason", "")})
    return out


def write_atomically(path: Path, write) -> None:
    """``write(p)`` to a name of this process's beside ``path`` (same suffix), then moved
    to ``path``: a reader, or an interrupted run, never leaves a partial file there."""
    path = Path(path)
    partial = path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")
    try:
        write(partial)
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def write_tables(folder: Path, name: str, table: list[dict], spec, records: list[dict],
                 setting=None) -> None:
    """``<name>.csv`` (``rows``) and ``<name>.md``, each written atomically; ``setting``:
    the ``SettingSpec`` the records ran under (None: the file's own cases)."""
    keys = list(dict.fromkeys(k for r in table for k in r))
    text = textio.StringIO(newline="")
    w = csv.DictWriter(text, fieldnames=keys)
    w.writeheader()
    w.writerows(table)
    write_atomically(folder / f"{name}.csv",
                     lambda p: p.write_text(text.getvalue(), newline=""))
    title = spec.name if setting is None else f"{spec.name}, setting {setting.name}"
    lines = [f"# {title}: percent RMS tracking error (eq. 35 with the square root; "
             f"designed for and judged on the {spec.error_on})", "", spec.description.strip(),
             ""] + _setting_lines(setting, spec) + [
             "Each controller's error on the measured displacement (what the rig's sensor "
             "reports) and on the true one (the rod's):", ""]
    ahead = _known_in_advance(setting, spec)
    head = "| run | " + " | ".join(
        f"{CONTROLLERS[c].label}{' (ref. in advance)' if c in ahead else ''}: measured | true"
        + (" | paper" if spec.paper.get(c) else "") for c in spec.controllers) + " |"
    ncol = sum(3 if spec.paper.get(c) else 2 for c in spec.controllers)
    lines += [head, "|---|" + "---|" * ncol]
    for rec in records:
        cells = []
        for c in spec.controllers:
            row = next(r for r in table if r["run"] == rec["id"] and r["controller"] == c)
            if row["status"] == "done":
                cells += [f"{row[k]:.3g}" for k in ("percent_rms_error_measured",
                                                    "percent_rms_error_true")]
            else:
                cells += [f"failed: {row['reason'][:60]}", ""]
            if spec.paper.get(c):
                p = row["paper_percent"]
                cells.append("" if np.isnan(p) else f"{p:g}")
        lines.append(f"| {rec['id']} | " + " | ".join(cells) + " |")
    # a solve shared by a group of runs is listed once, under the run that solved it
    ocp = [(r["id"], r["ocp"]) for r in records
           if "ocp" in r and r["ocp"].get("solved_in", r["id"]) == r["id"]]
    if ocp:
        shared = sum("ocp" in r for r in records) > len(ocp)
        lines += ["", "Optimal open-loop solves on the "
                  + ("calibrated " if spec.calibration is not None else "") + "design model"
                  + (" (runs that differ only in PI gains or plant keys share one):" if shared
                     else ":"), "",
                  "| run | status | iterations | build s | solve s | predicted error % |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {i} | {o['status']} | {o['iterations']} | {o['build_s']:.1f} | "
                  f"{o['solve_s']:.1f} | {_number(o.get('percent_rms_error_predicted')):.2g} |"
                  for i, o in ocp]
    lines += _calibration_lines(records, spec)
    lines += _timing_lines(records, spec)
    write_atomically(folder / f"{name}.md", lambda p: p.write_text("\n".join(lines) + "\n"))


def _known_in_advance(setting, spec) -> list[str]:
    """The controllers of an online setting that replay an input solved in advance."""
    if setting is None or not setting.online:
        return []
    return [c for c in spec.controllers if CONTROLLERS[c].feedforward]


def _setting_lines(setting, spec) -> list[str]:
    """What a setting changes, in words."""
    if setting is None:
        return []
    out = [setting.description.strip(), ""] if setting.description.strip() else []
    if setting.online:
        ahead = _known_in_advance(setting, spec)
        out += ["The reference is revealed online: the loop gives each controller y*_k+1 and "
                "nothing beyond (`ClosedLoop.run(online=True)`)"
                + (f"; {', '.join(CONTROLLERS[c].label for c in ahead)} replay an input solved "
                   "for the whole reference in advance, marked \"ref. in advance\"" if ahead
                   else "") + ".", ""]
    if setting.disturbance is not None:
        out += [f"Load: {describe_load(setting.disturbance.model_dump())} (N, along the "
                "displacement), on the rig only: neither the design model, the optimal "
                "input, the calibration nor any controller knows it.", ""]
    return out


def _timing_lines(records: list[dict], spec) -> list[str]:
    """Each controller's measured compute per update against its period
    (``control.timing``), over the runs timed."""
    timed = {c: [r["runs"][c]["timing"] for r in records
                 if r.get("runs", {}).get(c, {}).get("timing")] for c in spec.controllers}
    timed = {c: v for c, v in timed.items() if v}
    if not timed:
        return []
    high = next(k for k in next(iter(timed.values()))[0] if k.startswith("compute_p"))
    pct = high.removeprefix("compute_p").removesuffix("_us")
    lines = ["", "Real time (`control.timing`): CPU time per update of each controller's "
             "command, built as the loop builds it and called on its runs' recorded inputs; "
             f"the median of the runs' medians, the {pct}th percentile of the worst run, "
             "against the period (sample period x update interval); real time if that "
             "percentile fits. The figures include the clock's own cost "
             f"({np.median([t['clock_us'] for v in timed.values() for t in v]):.2g} us).", "",
             f"| controller | compute_us (median) | p{pct} us | period_us | real_time | updates |",
             "|---|---|---|---|---|---|"]
    for c, v in timed.items():
        worst = max(t[high] for t in v)
        period = min(t["period_us"] for t in v)
        lines.append(f"| {CONTROLLERS[c].label} | {np.median([t['compute_us'] for t in v]):.3g} | "
                     f"{worst:.3g} | {period:.4g} | {'yes' if worst < period else 'no'} | "
                     f"{sum(t['updates'] for t in v)} |")
    return lines


def _calibration_lines(records: list[dict], spec) -> list[str]:
    """The calibration of each solve (experiment.calibration): the fitted values with
    their 95 % intervals, and the errors of the uncalibrated input beside the calibrated."""
    cals = [(r["id"], r["calibration"]) for r in records if "calibration" in r
            and r.get("ocp", {}).get("solved_in", r["id"]) == r["id"]]
    if not cals:
        return []
    # what it calibrates, of the controllers whose uncalibrated input was run (open loop, hybrid)
    ctls = [c for c in spec.controllers if CONTROLLERS[c].feedforward
            and any(c in cal.get("uncalibrated", {}) for _, cal in cals)]
    names = list(dict.fromkeys(n for _, cal in cals for n in cal["params"]))
    how = ("scaled to the plant's open-loop response to the uncalibrated optimal input "
           "(method output_scale)" if cals[0][1].get("method") == "output_scale" else
           "fitted to the plant's open-loop response to the uncalibrated optimal input "
           "(method fit)")
    lines = ["", "The design calibrated in each case's operating regime (`calibration:`): "
             + ", ".join(f"`{n}`" for n in names) + f" {how}, then the input solved again "
             "(docs/experiments.md). Errors in percent, uncalibrated -> calibrated:", "",
             "| run | " + " | ".join(f"{n.split('.')[-1]} (95 % interval)" for n in names)
             + " | " + " | ".join(CONTROLLERS[c].label for c in ctls)
             + " | fit s | uncalibrated solve: iterations, s |",
             "|---|" + "---|" * (len(names) + len(ctls) + 2)]
    for rid, cal in cals:
        run = next(r for r in records if r["id"] == rid)
        fitted = [f"{p['value']:.5g} ({_number(p['ci95'][0]):.5g}-{_number(p['ci95'][1]):.5g})"
                  if p else "" for p in (cal["params"].get(n) for n in names)]
        errs = []
        for c in ctls:
            before = _number(cal["uncalibrated"].get(c))
            after = _number(run.get("runs", {}).get(c, {}).get("percent_rms_error"))
            errs.append(f"{before:.3g} -> {after:.3g}")
        o = cal["uncalibrated_ocp"]
        lines.append(f"| {rid} | " + " | ".join(fitted + errs) + f" | {cal['seconds']:.1f} | "
                     f"{o['iterations']}, {o['build_s'] + o['solve_s']:.1f} |")
    return lines


def read_record(unit_folder: Path, unit: dict) -> dict | None:
    """The record a case left in ``unit_folder/unit.json`` (``run_unit`` writes it last,
    as the mark of a finished case), or None if there is none or it is not a record of
    this case in the form ``run_unit`` writes (edited, truncated, or an older version's):
    such a case counts as not run, and a resumed sweep runs it again."""
    try:
        rec = json.loads((unit_folder / "unit.json").read_text())
    except (OSError, ValueError):
        return None
    fields = ("id", "frequency_Hz", "periods", "amplitude_m", "values")
    if (not isinstance(rec, dict) or rec.get("status") not in ("done", "failed")
            or any(rec.get(k) != io.as_written(unit[k]) for k in fields)
            or not isinstance(rec.get("runs"), dict)):
        return None
    def number(v, optional=True):
        return (v is None and optional) or (isinstance(v, (int, float)) and not isinstance(v, bool))

    for ctl, run in rec["runs"].items():
        if (not isinstance(run, dict) or run.get("status") not in ("done", "failed")
                or (ctl == "hybrid" and run.get("status") == "done"
                    and run.get("feedback_about") != "y_meas_nominal")
                or not isinstance(run.get("reason", ""), str)
                or ("timing" in run and not (isinstance(run["timing"], dict) and all(
                    number(run["timing"].get(k), False) for k in ("compute_us", "period_us"))))
                or not all(number(run.get(k)) for k in ("percent_rms_error",
                                                        "percent_rms_error_true",
                                                        "percent_rms_error_measured"))):
            return None
    if not isinstance(rec.get("reason", ""), str):
        return None
    if "calibration" in rec:           # the calibration's rows of the tables
        cal = rec["calibration"]
        if (not isinstance(cal, dict) or not isinstance(cal.get("params"), dict)
                or not isinstance(cal.get("uncalibrated"), dict)
                or not isinstance(cal.get("uncalibrated_ocp"), dict)
                or not number(cal.get("seconds"), False)
                or not all(number(v) for v in cal["uncalibrated"].values())
                or not all(isinstance(p, dict) and number(p.get("value"), False)
                           and isinstance(p.get("ci95"), list) and len(p["ci95"]) == 2
                           and all(number(x) for x in p["ci95"])
                           for p in cal["params"].values())
                or not all(number(cal["uncalibrated_ocp"].get(k), False)
                           for k in ("iterations", "build_s", "solve_s"))):
            return None
    if "ocp" in rec:                   # the solve's row of the tables
        ocp = rec["ocp"]
        if (not isinstance(ocp, dict) or not isinstance(ocp.get("status"), str)
                or not all(number(ocp.get(k), False) for k in ("iterations", "build_s", "solve_s"))
                or not number(ocp.get("percent_rms_error_predicted"))
                or not isinstance(ocp.get("solved_in", rec["id"]), str)):
            return None
    return rec


def load_records(runs: Path, units: list[dict], returned: dict | None = None) -> list[dict]:
    """Every case's record, in order: the one on disk, else the one its worker returned
    (``returned``, by id: a case whose folder could not be written), else a failed
    "not run"."""
    returned = returned or {}
    return [read_record(runs / u["id"], u) or returned.get(u["id"])
            or {**{k: u[k] for k in ("id", "frequency_Hz", "periods", "amplitude_m", "values")},
                **{k: u[k] for k in ("setting", "online", "disturbance", "reference") if k in u},
                "status": "failed", "reason": "not run", "runs": {}}
            for u in units]


def figures(folder: Path, runs: Path, records: list[dict], spec, prefix: str = "") -> list[str]:
    """Tracking and error per case for all controllers (Figure 9), the zoom on the
    highest frequency (Figure 10; a random reference's last 10 ms), the drives
    (currents) at the two highest (Figure 11); file names start with ``prefix``."""
    done = [r for r in records if r["status"] == "done" and not r["values"]]
    if not done:
        done = [r for r in records if r["status"] == "done"]
    if not done:
        return []
    traces = {r["id"]: {c: io.read_table(runs / r["id"] / f"{c}.csv") for c in spec.controllers
                         if (runs / r["id"] / f"{c}.csv").exists()}
              for r in done}
    y_col = "y_meas_m" if spec.error_on == "measurement" else "y_m"
    labels = {c: CONTROLLERS[c].label for c in spec.controllers}
    top = sorted(done, key=lambda r: r["frequency_Hz"] or 0.0)
    last = top[-1]
    window = 2 / last["frequency_Hz"] if last["frequency_Hz"] else 0.01
    zoomed = "last two periods" if last["frequency_Hz"] else "last 10 ms"
    drawn = {
        "figure9_tracking.png": lambda p: plots.tracking_grid(p, [
            (r["id"], traces[r["id"]], y_col) for r in done], labels,
            f"{spec.name}: tracking and error"),
        "figure10_zoom.png": lambda p: plots.tracking_grid(p, [
            (f"{last['id']}, {zoomed}", traces[last["id"]], y_col)], labels,
            f"{spec.name}: zoom", window=window),
        "figure11_currents.png": lambda p: plots.currents(p, [
            (r["id"], traces[r["id"]]) for r in top[-2:]], labels,
            f"{spec.name}: drive inputs", last.get("drive_column", "i_A"))}
    for name, draw in drawn.items():
        write_atomically(folder / (prefix + name), draw)
    return [prefix + name for name in drawn]


def reports(folder: Path, runs: Path, records: list[dict], units: list[dict], spec) -> list[str]:
    """The tables (``write_tables``) and, without ``draws``, the figures of the file's
    own cases (``<name>.csv``, ``figure9_tracking.png``, ...) and of each setting
    (``<name>_<setting>.csv``, ``<setting>_figure9_tracking.png``, ...); records and
    units in the same order (``load_records``). Returns the files' names, the tables
    first."""
    groups = [(spec.name, None, "")] + [(f"{spec.name}_{s.name}", s, f"{s.name}_")
                                         for s in spec.settings]
    tables, figs = [], []
    for name, setting, prefix in groups:
        mine = [r for r, u in zip(records, units)
                if u.get("setting") == (setting.name if setting else None)]
        if setting is not None and not mine:
            continue
        write_tables(folder, name, rows(mine, spec), spec, mine, setting)
        tables += [f"{name}.csv", f"{name}.md"]
        if spec.draws is None:
            figs += figures(folder, runs, mine, spec, prefix)
    return tables + figs
