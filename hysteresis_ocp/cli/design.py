"""``hocp pi-design`` (Figures 6-8 on the virtual rig) and ``hocp track`` (a controller
running on the rig for a sine reference)."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from ..config import load_config
from ..config.loader import packaged_config_dir, resolve_config_path
from ..control import CONTROLLERS, ClosedLoop, Controller, PIGains
from ..control import controller as find_controller
from ..control import design as D
from ..control.pi import gain_settings, pi_frequency_response
from ..errors import InputError, check_amplitude, check_frequency, sample_count
from .. import io
from ..control import plots
from ..ocp.problem import sine_reference
from ..plant import build_plant
from .common import add_output_options, check_positive, read_dac_csv, rig_limits, warn_limits


def _config_options(p) -> None:
    p.add_argument("--config", metavar="PATH", default=None,
                   help="design config (YAML): its control.pi gains are 'the paper's'; "
                        "default: the packaged oty77.yaml")
    p.add_argument("--plant", metavar="PATH", default=None,
                   help="config of the rig the controller runs on; default: a packaged "
                        "config's packaged mismatched rig (oty77-rig.yaml for the "
                        "magnetostrictive configs, pzt-stack-rig.yaml for the stack's), and "
                        "the --config actuator itself for your own")


def _design_and_plant(args):
    """The design config and the rig: a user's own actuator (--config) is its own rig
    unless --plant names another; a packaged config's rig is its packaged mismatched rig
    (``packaged_rig``)."""
    design = load_config(args.config)
    path = resolve_config_path(args.config)
    packaged = path.resolve().parent == packaged_config_dir().resolve()
    plant = args.plant or (packaged_rig(path) if packaged else args.config)
    return design, load_config(plant)


def packaged_rig(path) -> str:
    """The packaged rig of the packaged config at ``path``: NAME-rig.yaml for the longest
    leading part NAME of its stem ("-"-separated) that has one (oty77-rod.yaml ->
    oty77-rig.yaml, pzt-stack-identified.yaml -> pzt-stack-rig.yaml); the config itself
    if none has (a rig is its own)."""
    parts = Path(path).stem.split("-")
    for k in range(len(parts), 0, -1):
        rig = packaged_config_dir() / ("-".join(parts[:k]) + "-rig.yaml")
        if rig.exists():
            return str(rig)
    return str(path)


def _gain_options(p) -> None:
    p.add_argument("--kp", type=float, metavar="V_PER_PPM", default=None,
                   help="proportional gain K_P in DAC volts per ppm of the rod length "
                        "(default: the design config's control.pi, the paper's 2e-2; "
                        "for hybrid its control.hybrid if set)")
    p.add_argument("--integral-time", type=float, metavar="S", default=None,
                   help="K_P/K_I in s (default: the design config's, the paper's 30)")


def _gains(args, design, perturbation: bool = False) -> PIGains:
    """The design config's gains (its perturbation loop's with ``perturbation``,
    ``control.hybrid`` if set), --kp and --integral-time replacing them."""
    pi = gain_settings(design, perturbation)
    kp = pi.K_P_V_per_ppm if args.kp is None else args.kp
    ti = pi.integral_time_s if args.integral_time is None else args.integral_time
    if not (kp > 0 and math.isfinite(kp)):
        track = getattr(args, "command", None) == "track"
        hint = " (without feedback: --controller open-loop)" if track else ""
        raise InputError(f"--kp {kp:g}: must be > 0 and finite{hint}")
    check_positive(ti, "--integral-time")
    return PIGains.from_ppm(kp, ti, design.geometry.length_m)


# --- pi-design ---------------------------------------------------------------------------
DESIGN_HELP = """PI design by the paper's rules (Section 4.1) on the rig: the plant's frequency
response from its linearization at the operating point after the protocol and from a
swept-sine (multisine) simulation (Figure 6); the PI controller and the loop (Figure 7);
the closed loop (Figure 8). Gains: the design config's (the paper's), gains designed on
the rig with K_P/K_I kept and K_P set for --gain-margin, and with --max-sensitivity MS
the largest K_P (K_P/K_I kept) whose loop keeps max |1/(1 + L)| <= MS on the frequency
grid. Writes design.json (gains, gain and phase margins, maximum sensitivity,
closed-loop bandwidth), frequency_response.csv, swept_sine.csv and fig6_plant.png,
fig7_loop.png, fig8_closed_loop.png."""


def add_design_parser(sub) -> None:
    p = sub.add_parser("pi-design", help="PI design on the rig (Figures 6-8)",
                       description=DESIGN_HELP)
    _config_options(p)
    _gain_options(p)
    p.add_argument("--gain-margin", type=float, default=2.0,
                   help="gain margin the designed K_P leaves (default 2, the paper's)")
    p.add_argument("--max-sensitivity", type=float, default=None, metavar="MS",
                   help="also design K_P by the maximum-sensitivity rule: the largest "
                        "K_P whose loop keeps max |1/(1 + L)| <= MS (> 1; Astrom and "
                        "Hagglund: 1.4 conservative to 2)")
    p.add_argument("--excitation", type=float, default=0.05, metavar="V_RMS",
                   help="open-loop swept sine, DAC volts rms (default 0.05: near linear)")
    p.add_argument("--reference-rms", type=float, default=1.0, metavar="UM",
                   help="closed-loop swept sine, reference um rms (default 1)")
    add_output_options(p)
    p.set_defaults(run=run_design)


def run_design(args) -> int:
    design, plant = _design_and_plant(args)
    gains = {"paper": _gains(args, design)}
    if not (args.gain_margin > 1 and math.isfinite(args.gain_margin)):
        raise InputError(f"--gain-margin {args.gain_margin:g}: must be > 1 and finite")
    ms = args.max_sensitivity
    if ms is not None and not (ms > 1 and math.isfinite(ms)):
        raise InputError(f"--max-sensitivity {ms:g}: must be > 1 and finite")
    check_positive(args.excitation, "--excitation")
    if args.excitation > plant.rig.dac.range_V / 3:
        raise InputError(f"--excitation {args.excitation:g}: at most a third of the DAC "
                         f"range {plant.rig.dac.range_V:g} V")
    check_positive(args.reference_rms, "--reference-rms")
    folder = io.ResultFolder(args.out or "results/pi-design", args.force)

    from tqdm import tqdm
    # the stages: operating point and linearizations, the open-loop swept sine, one
    # closed-loop swept sine per gain set (each a simulation of the rig)
    bar = tqdm(total=2 + len(gains) + 1, desc="pi-design", unit="stage", leave=False,
               disable=True if args.quiet else None)
    act = build_plant(plant)
    dt, L_rod = act.dt, design.geometry.length_m
    f = D.frequency_grid(dt)
    bar.set_postfix_str("linearization at the operating point")
    lin = D.linearize(plant, D.operating_point(act))
    P = lin.frequency_response(f)
    P_design = D.linearize(design).frequency_response(f)
    ti = gains["paper"].integral_time_s
    gains["designed"] = D.design_pi(f, P, dt, args.gain_margin, ti)
    if ms is not None:
        gains["max_sensitivity"] = D.design_pi(f, P, dt, integral_time_s=ti, max_sensitivity=ms)
    bar.update()

    loop = ClosedLoop(act)
    bar.set_postfix_str("open-loop swept sine")
    fs, Ps = D.swept_sine_open_loop(loop, D.Multisine(rms=args.excitation))
    bar.update()
    f_res = _resonance(f, P)
    report = {"design_config": design.name, "plant": plant.name,
              "gain_rule": f"K_P/K_I = {ti:g} s, K_P for gain margin {args.gain_margin:g}",
              **({} if ms is None else {"max_sensitivity_rule": f"K_P/K_I = {ti:g} s, the "
                                        f"largest K_P with max |S| <= {ms:g}"}),
              "resonance_Hz": f_res if np.isfinite(f_res) else None,
              "paper": {"phase_margin_deg": 45.0, "gain_margin": 2.0, "bandwidth_Hz": 1140.0}}
    swept = {"f_Hz": fs, "P_abs_m_per_V": np.abs(Ps), "P_phase_deg": np.degrees(np.angle(Ps))}
    curves = {"f_Hz": f, "P_abs_m_per_V": np.abs(P), "P_phase_deg": _deg(P),
              "P_design_abs_m_per_V": np.abs(P_design), "P_design_phase_deg": _deg(P_design)}
    loops = {}
    for name, g in gains.items():
        Lf = pi_frequency_response(f, g, dt) * P
        Ls = pi_frequency_response(fs, g, dt) * Ps
        bar.set_postfix_str(f"closed-loop swept sine, {name} gains")
        fT, Ts = D.swept_sine_closed_loop(loop, g, D.Multisine(rms=args.reference_rms * 1e-6))
        bar.update()
        peak = np.argmin(np.abs(f - f_res)) if np.isfinite(f_res) else None
        report[name] = {
            "gains": g.as_dict(L_rod),
            "linearization": D.margins(f, Lf, D.closed_loop_stable(lin, g)).as_dict(),
            "swept_sine": D.margins(fs, Ls).as_dict(),
            "swept_sine_closed_loop_bandwidth_Hz": D.bandwidth(fT, Ts),
            "loop_at_resonance_dB": (None if peak is None
                                     else float(20 * np.log10(np.abs(Lf[peak]))))}
        curves.update({f"L_{name}_abs": np.abs(Lf), f"L_{name}_phase_deg": _deg(Lf),
                       f"T_{name}_abs": np.abs(Lf / (1 + Lf)),
                       f"T_{name}_phase_deg": _deg(Lf / (1 + Lf)),
                       f"D_{name}_abs_V_per_m": np.abs(pi_frequency_response(f, g, dt))})
        swept.update({f"T_{name}_abs": np.abs(Ts), f"T_{name}_phase_deg": np.degrees(np.angle(Ts))})
        loops[name] = (Lf, Ls, Ts)
    bar.close()
    with folder as out:
        io.write_json(out / "design.json", report)
        io.write_table(out, "frequency_response", curves, {"Ts_s": dt})
        io.write_table(out, "swept_sine", swept, {"Ts_s": dt})
        title = f"{plant.name} (design model {design.name})"
        plots.plant_response(out / "fig6_plant.png", f, P, P_design, fs, Ps, title)
        plots.loop_response(out / "fig7_loop.png", f, fs, dt, gains, loops, L_rod, title)
        plots.closed_loop_response(out / "fig8_closed_loop.png", f, fs, loops, title)
    if not args.quiet:
        for name in gains:
            m = report[name]["linearization"]
            print(f"{name}: K_P {gains[name].K_P_V_per_ppm(L_rod):.4g} V/ppm, phase margin "
                  f"{m['phase_margin_deg']:.1f} deg, gain margin {m['gain_margin']:.2f}, "
                  f"Ms {m['max_sensitivity']:.2f} at {m['max_sensitivity_Hz']:.0f} Hz, "
                  f"bandwidth {m['bandwidth_Hz']:.0f} Hz (paper: 45 deg, 2, 1140 Hz)")
        print(f"wrote {folder.path}/: design.json, frequency_response.csv/.mat, swept_sine.csv/.mat, "
              "fig6_plant.png, fig7_loop.png, fig8_closed_loop.png")
    return 0


def _resonance(f, P) -> float:
    """Frequency of the highest local maximum of |P| above 1 kHz (nan if none), Hz."""
    m = np.abs(P)
    k = np.nonzero((m[1:-1] > m[:-2]) & (m[1:-1] > m[2:]) & (f[1:-1] > 1000))[0] + 1
    return float(f[k[np.argmax(m[k])]]) if k.size else float("nan")


def _deg(H):
    return np.degrees(np.unwrap(np.angle(H)))


# --- track -------------------------------------------------------------------------------
TRACK_HELP = """Run a controller on the rig for a sine reference of --freq Hz and --amplitude um
(after the magnetization protocol, relative to the remnant): PI (26), open loop (the
--feedforward voltage alone) or hybrid (33)-(34) (--feedforward plus PI perturbation
feedback, with the design config's control.hybrid gains if set, else its control.pi's,
about the nominal measured output: the feedforward file's
y_meas_nominal_m column, hocp solve's predicted measurement; a file without it, about the
reference). --feedforward is a CSV with a V_dac_V column at the rig rate (hocp solve's
control.csv); its length sets the horizon. Writes track.csv,
summary.json (percent RMS error (35) on the measured and the true displacement) and
track.png."""


def add_track_parser(sub) -> None:
    p = sub.add_parser("track", help="run PI, open-loop or hybrid control on the rig",
                       description=TRACK_HELP)
    _config_options(p)
    p.add_argument("--freq", type=float, required=True, metavar="HZ", help="reference frequency, Hz")
    p.add_argument("--amplitude-um", "--amplitude", dest="amplitude", type=float, default=None,
                   metavar="UM", help="reference amplitude, um (default: the design config's "
                   "ocp.reference, 30 in the packaged one; --amplitude: the same)")
    p.add_argument("--periods", type=float, default=None,
                   help="horizon in reference periods (default: the design config's "
                        "ocp.reference, 4.25; with --feedforward its length)")
    names = ", ".join(n.replace("_", "-") for n in CONTROLLERS)
    p.add_argument("--controller", default="pi", metavar="NAME",
                   help=f"one of {names}. pi: feedback (26) alone; open-loop: the "
                        "--feedforward voltage alone; hybrid: feedforward plus PI "
                        "perturbation feedback (33)-(34) (open_loop, as experiment files "
                        "spell it, works too; a plant type's module or HOCP_PLUGINS may "
                        "register more)")
    p.add_argument("--feedforward", metavar="CSV", default=None,
                   help="optimal open-loop DAC voltage (V_dac_V column) for open-loop/hybrid")
    _gain_options(p)
    add_output_options(p)
    p.set_defaults(run=run_track)


def _refuse_failed_solve(path) -> None:
    """A control.csv whose hocp solve did not succeed (its summary.json beside it says
    so) is not a feedforward: refused, naming the solve's status."""
    summary = Path(path).with_name("summary.json")
    try:
        info = json.loads(summary.read_text())
    except (OSError, ValueError):
        return
    if isinstance(info, dict) and info.get("success") is False:
        raise InputError(f"--feedforward {path}: its solve did not succeed ({summary}: status "
                         f"{info.get('status')}); a failed solve's input is not used")


def _nominal_of(table: dict, ff, r: np.ndarray, n: int, n_lead: int):
    """The hybrid's nominal measured output from a feedforward file: its y_meas_nominal_m
    column (hocp solve's predicted measurement), n + 1 values (the last, after the last
    input, only enters the error column). A file without it (a user's own): None, the
    feedback is about the reference, and about y_pred_m over a lead-in, which ``r`` then
    takes; said once on stderr."""
    col = table.get("y_meas_nominal_m")
    if col is None:
        pred = table.get("y_pred_m")
        if pred is not None and n_lead:
            _check_finite(pred[:n_lead], ff, "y_pred_m", "in the lead-in (t < 0), ")
            r[:n_lead] = pred[:n_lead]
        print(f"hocp track: {ff} has no y_meas_nominal_m column (hocp solve's predicted "
              "measurement); the hybrid feeds back about the reference instead", file=sys.stderr)
        return None
    nominal = np.full(n + 1, np.nan)
    nominal[:min(col.size, n + 1)] = col[:n + 1]
    _check_finite(nominal[:n], ff, "y_meas_nominal_m", "")
    return nominal


def _check_finite(values, ff, column: str, where: str) -> None:
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise InputError(f"--feedforward {ff}: column '{column}' is not a number at row "
                         f"{bad[0] + 2}, {where}where the hybrid feeds back about it")


def run_track(args) -> int:
    design, plant = _design_and_plant(args)
    ref = design.ocp.reference
    amp_um = ref.amplitude_m * 1e6 if args.amplitude is None else args.amplitude
    dt = 1.0 / plant.rig.sample_rate_Hz
    check_frequency(args.freq, plant.rig.sample_rate_Hz)
    check_amplitude(amp_um, 1e-6, plant.geometry.length_m, "--amplitude-um", "um")
    law = find_controller(args.controller, "--controller")
    controller = law.name
    if not law.feedforward and args.feedforward is not None:
        raise InputError(f"--feedforward: not used by --controller {args.controller} "
                         "(use hybrid or open-loop)")
    if law.feedforward and args.feedforward is None:
        raise InputError(f"--controller {args.controller}: needs --feedforward CSV")
    own_gains = law.needs_model or type(law).config_gains is not Controller.config_gains
    if own_gains:               # gains of its own kind (inverse_pi: control.inverse_pi)
        if args.kp is not None or args.integral_time is not None:
            raise InputError(f"--kp/--integral-time: not used by --controller {args.controller} "
                             "(its gains are in the design config)")
        gains = law.config_gains(design)
    else:
        gains = _gains(args, design, law.perturbation)
    u_ff = y_nominal = None
    if args.feedforward is not None:
        ff = args.feedforward
        _refuse_failed_solve(ff)
        u_ff, table = read_dac_csv(ff, plant)
        n = u_ff.size
        # hocp solve's files start with a lead-in (rows at t < 0): the reference starts
        # at t = 0; before it the rod rests (PI) or follows the predicted path (hybrid)
        t = (table["t_s"][0] if "t_s" in table else 0.0) + dt * np.arange(n + 1)
        n_lead = int(np.sum(t < -1e-12))
        asked = None if args.periods is None else sample_count(args.periods, args.freq, dt)
        if asked is not None and asked != n - n_lead:
            raise InputError(f"--periods {args.periods:g}: {asked} samples, but --feedforward "
                             f"has {n - n_lead} after its lead-in")
        r = np.where(t >= -1e-12, amp_um * 1e-6 * np.sin(2 * np.pi * args.freq * t), 0.0)
        solved_for = table.get("r_m")
        if solved_for is not None:         # hocp solve's file: it says what it was solved for
            m = min(solved_for.size, n + 1)
            both = np.isfinite(solved_for[:m]) & (t[:m] >= -1e-12)
            gap = np.max(np.abs(solved_for[:m][both] - r[:m][both]), initial=0.0)
            if gap > 1e-3 * amp_um * 1e-6:
                raise InputError(f"--feedforward {ff}: solved for another reference "
                                 f"(its r_m differs from the --freq {args.freq:g} Hz, --amplitude "
                                 f"{amp_um:g} um sine by up to {gap * 1e6:.3g} um)")
        if law.feedforward and law.feedback:
            y_nominal = _nominal_of(table, ff, r, n, n_lead)
    else:
        periods = ref.periods if args.periods is None else args.periods
        check_positive(periods, "--periods")
        r = sine_reference(args.freq, amp_um * 1e-6, periods, dt)
        if r.size < 2:
            raise InputError(f"--periods {periods:g}: shorter than one sample at {args.freq:g} Hz")
    folder = io.ResultFolder(args.out or f"results/track-{controller}-{args.freq:g}Hz", args.force)

    loop = ClosedLoop(build_plant(plant))
    inside = build_plant(design) if law.needs_model else None
    res = loop.run(r, u_ff, gains, controller, y_nominal=y_nominal, design=inside)
    model = loop.model_for(law, inside)[0] if law.needs_model else None
    s = res.signals
    lead = int(np.sum(t < -1e-12)) if args.feedforward is not None else 0
    summary = {"plant": plant.name, "design_config": design.name, "controller": controller,
               "frequency_Hz": args.freq, "amplitude_m": amp_um * 1e-6,
               "samples": int(r.size - 1), "lead_in_samples": lead,
               "feedback_about": law.feedback_about(y_nominal is not None),
               "gains": law.describe_gains(res.gains, design.geometry.length_m, model),
               "controller_flagged_samples": res.flagged_samples,
               "percent_rms_error_measured": res.percent_rms_error(True, start=lead),
               "percent_rms_error_true": res.percent_rms_error(False, start=lead),
               "max_abs_V_dac_V": float(np.nanmax(np.abs(s["V_dac"]))),
               **rig_limits(s, loop.act, loop.prepared().y_meas_remnant)}
    with folder as out:
        io.write_table(out, "track", res.columns(lead), {"Ts_s": loop.dt, "n_lead_in": lead})
        io.write_json(out / "summary.json", summary)
        plots.tracking(out / "track.png", res, f"{plant.name}: {controller}, {args.freq:g} Hz",
                       start=lead)
    warn_limits("track", summary, loop.act)
    if res.flagged_samples:
        print(f"hocp track: warning: the controller could not do what it computed in "
              f"{res.flagged_samples} samples (inverse_pi: an inversion at its field bound; "
              "mpc and hybrid_mpc: the command at the DAC range or a QP step short of its "
              "optimum)", file=sys.stderr)
    if not args.quiet:
        print(f"wrote {folder.path}/: track.csv/.mat, summary.json, track.png ({controller} on "
              f"{plant.name}: error {summary['percent_rms_error_measured']:.3g} % measured, "
              f"{summary['percent_rms_error_true']:.3g} % true)")
    return 0
