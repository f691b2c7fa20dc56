"""What a fit writes: the fitted config (YAML), a report (text and JSON), per-recording
CSVs of measured and fitted signals, and loop plots (analogues of the paper's Figures 4
and 5)."""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import yaml

from .. import io
from ..figures import subplots
from .estimate import FitResult, Problem

MAGNETIZATION_SCALE = ("material.chi_m", "material.M_R_A_per_m")
LUMPED = ("structure.lumped.stiffness_N_per_m", "structure.lumped.mass_kg",
          "structure.lumped.damping_N_s_per_m")


def identifiability_notes(problem: Problem) -> list[str]:
    """What these recordings cannot separate, from the model's structure (the Jacobian's
    weak directions are listed separately, measured)."""
    names, cfg, notes = set(problem.params.names), problem.cfg, []
    if cfg.type != "magnetostrictive":
        return notes
    if not problem.use_voltage:
        fitted = sorted(names & {*MAGNETIZATION_SCALE, "force.a1_N_per_A_m", "force.a2_N_m2_per_A2"})
        notes.append(
            "Displacement only (no voltage, no induction): the magnetization reaches the "
            "displacement only through the force A [a1 (M - M^r) + a2 (M - M^r)^2], so the "
            "scale of M is not measured; the paper notes the same ('these parameters are not "
            "unique since magnetic induction was not measured'). Scaling chi_m and M_R_A_per_m "
            "by s, a1 by 1/s (a2 by 1/s^2) and tau_s by 1/sqrt(s) changes no displacement."
            + (f" Fitted here: {', '.join(fitted)}." if fitted else "")
            + " A voltage column (V_dac_V or V_amp_V) adds the current-voltage loop, which "
            "sees M through the flux linkage N A mu0 (H + M).")
    if "force.a1_N_per_A_m" in names and set(LUMPED) <= names and cfg.structure.model == "lumped":
        notes.append("a1, stiffness, mass and damping scaled together leave the displacement "
                     "unchanged (y = A a1 dM / (m s^2 + c s + k)): at most three of the four "
                     "can be fitted.")
    if {"material.tau_s", "material.gamma_m_s2_per_kg"} <= names and \
            cfg.material.smoothing_width_A_per_m is not None:
        notes.append("With smoothing_width_A_per_m set, tau_s and gamma_m_s2_per_kg enter only "
                     "through the rate prefactor sqrt(2 gamma eta / pi) / tau: fit one of them.")
    if "force.M_ref_A_per_m" in names and cfg.force.a2_N_m2_per_A2 == 0 and \
            "force.a2_N_m2_per_A2" not in names:
        notes.append("With a2 = 0, M_ref_A_per_m only shifts the displacement by a constant, "
                     "which the per-recording offsets absorb: it cannot be fitted.")
    return notes


def _fmt(v: float) -> str:
    return "inf" if math.isinf(v) else f"{v:.6g}"


def report_text(problem: Problem, r: FitResult, title: str) -> str:
    P = problem.params
    lines = [title, ""]
    lines.append(f"solver: {r.status} ({'converged' if r.success else 'NOT CONVERGED'}); "
                 f"{r.evaluations} model evaluations, {r.seconds:.1f} s; {r.n_residuals} "
                 f"residuals; residual variance {r.residual_variance:.3f} (noise levels "
                 "estimated from the residuals, so about 1)")
    lines += ["", "parameters (95 % intervals from J^T J and the residual variance):",
              f"  {'key':40s} {'start':>12s} {'fitted':>12s} {'sd':>9s}  95 % interval"]
    for j, name in enumerate(r.names):
        sd = r.sd[j]
        if P.specs[j].kind == "log":
            sd_s = "inf" if not math.isfinite(sd) else f"{100 * sd:.2g} %"
        else:
            sd_s = "inf" if not math.isfinite(sd) else f"{sd * P.scales[j]:.3g}"
        lo, hi = r.ci95[j]
        lines.append(f"  {name:40s} {r.start[j]:12.6g} {r.values[j]:12.6g} {sd_s:>9s}  "
                     f"[{_fmt(lo)}, {_fmt(hi)}]")
    lines += ["", "recordings:"]
    for rec in r.recordings:
        s = (f"  {rec['file']}: {rec['samples']} samples, displacement {rec['displacement_pp_m'] * 1e6:.2f} um "
             f"p-p, rms error {rec['displacement_rms_error_m'] * 1e9:.2f} nm "
             f"({rec['displacement_rms_error_percent_pp']:.3f} % of p-p), offset "
             f"{rec['offset_m'] * 1e9:.1f} nm")
        if "voltage_rms_error_V" in rec:
            s += f"; voltage rms error {rec['voltage_rms_error_V'] * 1e3:.2f} mV"
        if "current_rms_error_A" in rec:
            s += f"; current rms error {rec['current_rms_error_A'] * 1e3:.2f} mA"
        lines.append(s)
    lines += ["", "correlations of the fitted coordinates:"]
    w = max(len(n) for n in r.names)
    for j, name in enumerate(r.names):
        lines.append(f"  {name:{w}s} " + " ".join(f"{c:+6.3f}" for c in r.correlation[j]))
    lines += ["", "identifiability (measured from the Jacobian):"]
    if not r.weak_directions and not r.strong_pairs:
        lines.append(f"  every direction determined: smallest relative singular value "
                     f"{r.singular_values.min():.2g} (threshold 1e-3), no |correlation| > 0.95")
    for a, b, c in r.strong_pairs:
        lines.append(f"  {a} and {b} are correlated {c:+.4f}: the data determine mainly a "
                     "combination of the two")
    for d in r.weak_directions:
        comp = ", ".join(f"{n} {v:+.2f}" for n, v in d["direction"])
        lines.append(f"  not determined (relative singular value {d['relative_singular_value']:.1e}): "
                     f"moving along [{comp}] (in fit coordinates) hardly changes the residuals")
    notes = identifiability_notes(problem)
    if notes:
        lines += ["", "identifiability (from the model's structure):"]
        lines += [f"  * {n}" for n in notes]
    return "\n".join(lines) + "\n"


def report_json(problem: Problem, r: FitResult, fitted_path: Path) -> dict:
    P = problem.params
    return {
        "fitted_config": str(fitted_path), "success": r.success, "status": r.status,
        "evaluations": r.evaluations, "seconds": r.seconds, "residuals": r.n_residuals,
        "residual_variance": r.residual_variance,
        "parameters": [{"key": n, "scaling": P.specs[j].kind, "start": r.start[j],
                        "fitted": r.values[j], "sd_coordinate": float(r.sd[j]),
                        "ci95": list(r.ci95[j])} for j, n in enumerate(r.names)],
        "correlation": np.where(np.isfinite(r.correlation), r.correlation, None).tolist(),
        "relative_singular_values": r.singular_values.tolist(),
        "weak_directions": r.weak_directions,
        "strong_correlations": [list(t) for t in r.strong_pairs],
        "identifiability_notes": identifiability_notes(problem),
        "recordings": r.recordings,
    }


def write_config(path: Path, r: FitResult, header: str) -> None:
    """The fitted config as YAML (every key written out), replacing path atomically; its
    header says whether the fit converged, since other commands load the file as it is."""
    verdict = (f"solver: {r.status} (converged)" if r.success else
               f"solver: {r.status}: NOT CONVERGED, these values are not a calibration")
    write_config_data(path, r.config, header, verdict)


def write_config_data(path: Path, cfg, header: str, verdict: str) -> None:
    """``cfg`` as YAML under a comment header (its first line names the command, so that
    hocp fit --force replaces only its own files), replacing path atomically."""
    text = "".join(f"# {line}\n" for line in [*header.splitlines(), verdict])
    data = cfg.model_dump()
    # the start config's description would claim its own provenance for these values
    data["description"] = " ".join(header.split()) + f" ({verdict})"
    text += yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_outputs(folder: Path, problem: Problem, r: FitResult, title: str, fitted_path: Path):
    """report.txt, report.json, and per recording fit-<name>.csv and loops-<name>.png."""
    (folder / "report.txt").write_text(report_text(problem, r, title))
    io.write_json(folder / "report.json", report_json(problem, r, fitted_path))
    outputs = problem.evaluate(r.q, jacobian=False)
    for k, (rec, (y, rV)) in enumerate(zip(problem.recs, outputs)):
        d = rec.rec
        stem = Path(d.name).stem if len(problem.recs) == len({x.rec.name for x in problem.recs}) \
            else f"{k}-{Path(d.name).stem}"
        cols = {"t_s": d.t, "i_A": d.i, "y_measured_m": d.y, "y_fitted_m": y}
        V_applied = None
        if rec.mask_V is not None and problem.second_channel[0] == "current":
            cols["i_fitted_A"] = d.i + rV          # the plant's current monitor
        elif rec.mask_V is not None:
            V_applied = problem.recs[k].data[-problem.model.m:].mean(axis=0)
            cols["V_applied_mean_V"] = np.append(V_applied, np.nan)
            cols["V_fitted_mean_V"] = np.append(V_applied + rV, np.nan)
        io.write_table(folder, f"fit-{stem}", cols)
        if problem.second_channel[0] == "current":
            _traces(folder / f"loops-{stem}.png", d, y, rV if rec.mask_V is not None else None,
                    rec.mask_y, f"{d.name}: measured and fitted")
        else:
            _loops(folder / f"loops-{stem}.png", d, y, V_applied, rV, rec.mask_y,
                   f"{d.name}: measured and fitted")


def _traces(path, d, y, ri, mask, title):
    """A plant-driven fit's channels against time: displacement and, if fitted, the
    monitored current (``ri``: the model's minus the recorded)."""
    n = 2 if ri is not None else 1
    fig, ax = subplots(1, n, figsize=(5.2 * n, 4.2), squeeze=False)
    t = d.t[mask] * 1e3
    channels = [(d.y * 1e6, y * 1e6, "displacement (µm)")]
    if ri is not None:
        channels.append((d.i, d.i + ri, "current (A)"))
    for a, (measured, fitted, label) in zip(ax.ravel(), channels):
        a.plot(t, measured[mask], ".", ms=2, color="0.5", label="measured")
        a.plot(t, fitted[mask], lw=1, color="C3", label="fitted")
        a.set(xlabel="time (ms)", ylabel=label)
        a.legend()
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _loops(path, d, y, V_applied, rV, mask, title):
    n = 2 if V_applied is not None else 1
    fig, ax = subplots(1, n, figsize=(5.2 * n, 4.2), squeeze=False)
    a = ax[0, 0]
    a.plot(d.i[mask], d.y[mask] * 1e6, ".", ms=2, color="0.5", label="measured")
    a.plot(d.i[mask], y[mask] * 1e6, lw=1, color="C3", label="fitted")
    a.set(xlabel="current (A)", ylabel="displacement (µm)", title="displacement-current (Fig. 4)")
    a.legend()
    if V_applied is not None:
        a = ax[0, 1]
        i_mid = 0.5 * (d.i[:-1] + d.i[1:])
        a.plot(V_applied, i_mid, ".", ms=2, color="0.5", label="applied")
        a.plot(V_applied + rV, i_mid, lw=1, color="C3", label="fitted model needs")
        a.set(xlabel="mean amplifier voltage over a sample (V)", ylabel="current (A)",
              title="current-voltage (Fig. 5)")
        a.legend()
    for a in ax.ravel():
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
