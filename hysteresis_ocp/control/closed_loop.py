"""Controllers running on the virtual rig: PI (26), open loop, hybrid (33)-(34).

One law covers all three: at sample k the rig measures y_meas,k (ADC, relative to the
remnant), and the controller commands

    u_k = u*_k + K_P e_k + I_k,    I_k+1 = I_k + K_I dt e_k,    e_k = y*_k - y_meas,k,

to the DAC (which quantizes and saturates it inside the plant step). PI control is
u* = 0 and y* = r, the reference; open loop is K_P = K_I = 0; the hybrid law is both,
with (33)'s delta u = -K_P (y - y*) - K_I int (y - y*) being exactly the feedback part
above. Perturbation feedback acts on the deviation from the nominal trajectory, so y* is
the nominal measured output: what the design model's sensor chain reports along u*
(``TrackingProblem.predicted_measurement``). It is the reference when the optimal input
was designed to make the measurement track it, and lags it when the design tracks the
true displacement (the sensor chain lags the rod); feeding back r - y_meas then would
fight a correct feedforward.

The closed loop is one CasADi Function per sample (the controller around the plant's own
compiled ``Plant.step_function``), run over the horizon with mapaccum runners
(``codegen.Accumulator``): no Python loop per sample. Gains, feedforward and reference
are inputs, so the same runners serve every controller of one law (``Controller.law``)
and every reference.

Timing: the ADC samples y at t_k, u_k is applied at once and held over (t_k, t_k+1]
(the dSPACE board computes within microseconds of the sample; that latency is ignored).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..codegen import Accumulator
from ..errors import InputError
from ..metrics import percent_rms_error
from ..plant.base import Plant
from ..plant.protocol import PreparedRig, prepare
from .controllers import Controller
from .controllers import controller as find_controller
from .pi import PIGains



@dataclass
class ClosedLoopResult:
    """A closed-loop run (SI units), one row per sample instant t[k] = k dt, k = 0..n.

    ``signals`` holds the plant's OUTPUTS (y and y_meas relative to the remnant) and
    u (controller command before the DAC, V), u_ff (feedforward, V), r (reference, m),
    y_meas_nominal (the measured output fed back about, m: the reference unless a
    nominal was given) and e (the error fed back, y_meas_nominal - y_meas, m); u, u_ff
    and V_dac at row k act over (t_k, t_k+1], NaN in the last row. ``state`` is the
    plant state after the last sample."""

    controller: str
    gains: PIGains
    t: np.ndarray
    signals: dict
    state: np.ndarray = field(repr=False)
    # the plant's column names with units (``Plant.units``) and its drive's output
    units: dict = field(default_factory=dict, repr=False)
    drive_output: str = "drive"
    # the disturbance inputs the run was given (``ClosedLoop.run(disturbance=)``), by
    # name in ``signals``; empty: none given
    disturbances: tuple = ()
    # a time-varying law's schedule the run fed it (``Controller.schedule``), or None
    schedule: np.ndarray | None = field(default=None, repr=False)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @property
    def flagged_samples(self) -> int:
        """Samples where the controller could not do what it computed (an inverse
        compensator's field at a bound; ``Controller.command``): 0 for PI and hybrid."""
        return int(np.nansum(self.signals["controller_flag"]))

    def columns(self, lead_in: int = 0) -> dict:
        """The run as the table ``hocp track`` and the sweep write (``io.write_table``),
        in the time of ``hocp solve``'s control.csv: t_s from minus the lead-in (the
        first ``lead_in`` samples, before the reference starts; r_m is NaN there), the
        measured and true displacement, the output fed back about and the error, the
        command, its feedforward part and the DAC voltage (held over each sample, NaN in
        the last row), the drive and the field; the disturbance inputs if the run was
        given them (held over each sample)."""
        s, name = self.signals, self.units.get
        t = self.t - lead_in * (self.t[1] - self.t[0])
        return {"t_s": t, "r_m": np.where(t >= -1e-12, s["r"], np.nan),
                "y_meas_m": s["y_meas"], "y_m": s["y"], "y_meas_nominal_m": s["y_meas_nominal"],
                "e_m": s["e"], "u_V": s["u"], "u_ff_V": s["u_ff"], "V_dac_V": s["V_dac"],
                name(self.drive_output, self.drive_output): s[self.drive_output],
                name("H", "H"): s["H"], **{k: s[k] for k in self.disturbances}}

    def percent_rms_error(self, measured: bool = True, start: int = 0) -> float:
        """Eq. (35) with the square root over t_start..t_n, on the measured (default) or
        the true displacement; ``start`` leaves out a lead-in (an optimal solve's
        ``TrackingProblem.lead_in`` samples), which the reference does not define."""
        y = self["y_meas"] if measured else self["y"]
        return percent_rms_error(y[start:], self["r"][start:])


class ClosedLoop:
    """The feedback loop around one rig (a :class:`~hysteresis_ocp.plant.base.Plant`,
    built from the plant config by ``plant.build_plant``)."""

    def __init__(self, act: Plant):
        self.act = act
        self.dt = act.dt
        self._prepared: PreparedRig | None = None
        self._runners: dict[str, Accumulator] = {}
        # (controller, design) -> (design, model, key): the design kept, so that its id
        # names no other object while it is a key
        self._models: dict[tuple, tuple] = {}

    def step_function(self, law: Controller | None = None, model=None) -> ca.Function:
        """loop_step(w, r, r_next, u_ff, gains, y_off, noise, d) -> (w_next, out), with the
        controller ``law`` (a :class:`Controller`; default PI) and what it needs of the
        design model (``law.model_of(design)``).

        w = [plant state; the controller's state (the PI's integral I_k, V); y_meas,k
        relative to the remnant]; r, r_next: the output fed back about, y*_k and
        y*_k+1..y*_k+P (the reference, or the nominal measured output; P =
        ``law.preview(model)``); gains = [K_P, K_I] in SI; y_off:
        the remnant the rig subtracts from its raw measurement (m); d: the plant's
        disturbance inputs over the sample (``Plant.disturbances``; the controller never
        sees them); out = [u_k, e_k, flag_k (``Controller.command``), plant outputs at
        t_k+1 (raw, as ``Plant.outputs``)]; with a controller's schedule
        (``law.schedule_size``) a last input ``schedule``, its column of the sample."""
        ns = self.act.layout.size
        law = law or find_controller("pi")
        nc = law.state_size(model)
        w, r = ca.MX.sym("w", ns + nc + 1), ca.MX.sym("r")
        r_next = ca.MX.sym("r_next", law.preview(model))
        u_ff, gains = ca.MX.sym("u_ff"), ca.MX.sym("gains", 2)
        y_off, noise = ca.MX.sym("y_off"), ca.MX.sym("noise", 2)
        d = ca.MX.sym("d", len(self.act.disturbances))
        s, state, y_meas = w[:ns], w[ns:ns + nc], w[ns + nc]
        inputs = [w, r, r_next, u_ff, gains, y_off, noise, d]
        names = ["w", "r", "r_next", "u_ff", "gains", "y_off", "noise", "d"]
        extra = {}
        if law.schedule_size(model):
            extra["schedule"] = ca.MX.sym("schedule", law.schedule_size(model))
            inputs.append(extra["schedule"])
            names.append("schedule")
        u, e, state_next, flag = law.command(r, r_next, y_meas, u_ff, state,
                                             PIGains(gains[0], gains[1]), self.dt, model,
                                             **extra)
        s_next, out = self.act.step_function(s, u, noise, d)
        y_meas_next = out[self.act.outputs.index("y_meas")] - y_off
        return ca.Function("loop_step", inputs,
                           [ca.vertcat(s_next, state_next, y_meas_next),
                            ca.vertcat(u, e, flag, out)], names, ["w_next", "out"])

    def runner(self, law: Controller | None = None, model=None, model_key: str = "") -> Accumulator:
        """The loop step with ``law`` (and its design ``model``, keyed by ``model_key``)
        run over a horizon (see ``codegen.Accumulator``), one per distinct law."""
        law = law or find_controller("pi")
        key = law.law_key + model_key
        if key not in self._runners:
            self._runners[key] = Accumulator(self.step_function(law, model))
        return self._runners[key]

    def prepared(self) -> PreparedRig:
        """The rig after the magnetization protocol (computed once, reused by every run:
        the protocol is the same for all of them; ``prepare`` keeps it in the cache, so
        a sweep's other processes and later commands read it)."""
        if self._prepared is None:
            self._prepared = prepare(self.act)
        return self._prepared

    def run(self, reference, u_ff=None, gains: PIGains | None = None, controller: str | None = None,
            prepared: PreparedRig | None = None, noise=None,
            y_nominal=None, design: Plant | None = None,
            online: bool = False, disturbance=None) -> ClosedLoopResult:
        """Run a controller on the rig after the protocol.

        reference: r at t_0..t_n (m, n + 1 values, relative to the remnant, r_0 should
        be 0). u_ff: feedforward DAC voltage u*_0..u*_n-1 (V), e.g. the optimal open-loop
        input; None is zero. gains: default the plant config's (``Controller.config_gains``:
        ``control.pi``, the hybrid's ``control.hybrid`` if set).
        controller: "pi" (u_ff must be None), "open_loop" (gains ignored) or "hybrid";
        default: "pi" without u_ff, "hybrid" with it. noise: (2, n) ADC noise (V), default
        the actuator's seeded stream. y_nominal: the nominal measured output y*_0..y*_n
        (m, relative to the remnant; ``TrackingProblem.predicted_measurement`` of the
        optimal solution) about which the hybrid feeds back; None is the reference (PI
        takes none). design: the design model, for a controller that runs one inside
        (``Controller.needs_model``: inverse_pi); it never sees the rig's state.
        online: the reference is revealed one sample ahead only: a controller that
        previews P > 1 samples (``Controller.preview``) sees y*_k+1 held over the rest
        of its window; otherwise it sees y*_k+1..y*_k+P (held at the last value past
        the end). disturbance: the plant's disturbance inputs d_0..d_n-1, each held over
        its sample (``Plant.disturbances``: for the package's plants the tip load
        ``F_load_N``, N; a 1-D array for one input), which no controller sees; None is
        zero; the result's signals then hold it by input name."""
        r = np.asarray(reference, float).ravel()
        n = r.size - 1
        if n < 1:
            raise InputError(f"reference: needs at least 2 samples, got {r.size}")
        law = find_controller(controller or ("pi" if u_ff is None else "hybrid"))
        controller = law.name
        if not law.feedforward and u_ff is not None:
            raise InputError(f"controller {controller!r}: takes no feedforward (use 'hybrid')")
        if law.feedforward and u_ff is None:
            raise InputError(f"controller {controller!r}: needs a feedforward u_ff")
        if not law.feedforward and y_nominal is not None:
            raise InputError(f"controller {controller!r}: feeds back about the reference, "
                             "takes no y_nominal")
        uff = np.zeros(n) if u_ff is None else np.asarray(u_ff, float).ravel()
        if uff.size != n:
            raise InputError(f"u_ff: {uff.size} samples for a reference of {r.size} "
                             f"(needs one fewer: {n})")
        target = r if y_nominal is None else np.asarray(y_nominal, float).ravel()
        if target.size != r.size:
            raise InputError(f"y_nominal: {target.size} samples for a reference of {r.size}")
        # (y_nominal's last value, after the last input, enters only the error signal)
        for name, a in (("reference", r), ("u_ff", uff), ("y_nominal", target[:-1])):
            if not np.all(np.isfinite(a)):
                raise InputError(f"{name}: not finite at sample {int(np.argmin(np.isfinite(a)))} "
                                 "(OCPResult.reference is NaN over the lead-in: pass the "
                                 "reference from t = 0 with the lead-in's own samples before it)")
        dist = self.act.disturbance_samples(disturbance, n)
        gains = law.config_gains(self.act.cfg) if gains is None else law.gains(gains)
        prep = self.prepared() if prepared is None else prepared
        noise = self.act.noise(n) if noise is None else np.asarray(noise, float)
        y_meas0 = self._measured_at_start(prep)
        model, model_key = self.model_for(law, design) if law.needs_model else (None, "")
        w0 = np.concatenate([prep.state, law.initial_state(model),
                             [y_meas0 - prep.y_meas_remnant]])
        tile = lambda v: np.tile(np.reshape(v, (-1, 1)), (1, n))  # noqa: E731
        schedule = ([law.schedule(model, uff, target, r)] if law.schedule_size(model) else [])
        W, Y = self.runner(law, model, model_key).run(
            w0, target[:-1].reshape(1, -1), preview_window(target, law.preview(model), online),
            uff.reshape(1, -1),
            tile([gains.K_P_V_per_m, gains.K_I_V_per_m_s]), tile(prep.y_meas_remnant), noise,
            dist, *schedule)
        first = self.act.outputs_at(prep.state)
        first["y_meas"] = y_meas0
        sig = {k: np.concatenate([[first[k]], Y[3 + j]]) for j, k in enumerate(self.act.outputs)}
        self.act.check_signals(sig)
        sig["y"] = sig["y"] - prep.y_remnant
        sig["y_meas"] = sig["y_meas"] - prep.y_meas_remnant
        held = lambda v: np.append(v, np.nan)  # noqa: E731   one value per interval
        sig["V_dac"] = held(sig["V_dac"][1:])
        sig.update(u=held(Y[0]), u_ff=held(uff), controller_flag=held(Y[2]),
                   e=target - sig["y_meas"], r=r,
                   y_meas_nominal=target)
        if disturbance is not None:
            sig.update({k: held(v) for k, v in zip(self.act.disturbances, dist)})
        return ClosedLoopResult(controller, gains, self.dt * np.arange(n + 1), sig,
                                np.array(W[:self.act.layout.size, -1]).ravel(),
                                self.act.units, self.act.drive_output,
                                self.act.disturbances if disturbance is not None else (),
                                schedule[0] if schedule else None)

    def model_for(self, law: Controller, design: Plant | None):
        """(what ``law`` runs of the design model, ``law.model_of(design)``; the key its
        compiled loop is kept under), built once per controller and design."""
        if design is None:
            raise InputError(f"controller {law.name!r}: runs the design model inside; "
                             "give it (design=)")
        if not np.isclose(design.dt, self.dt, rtol=1e-12):
            raise InputError(f"design: its rig.sample_rate_Hz {1 / design.dt:g} Hz is not "
                             f"the rig's {1 / self.dt:g} Hz")
        key = (law.law_key, id(design))
        if key not in self._models:
            model = law.model_of(design)
            self._models[key] = (design, model, design.model_digest + law.model_key(model))
        return self._models[key][1:]

    def _measured_at_start(self, prep: PreparedRig) -> float:
        """What the ADC read at drive start (raw, m): the protocol's last measurement."""
        if prep.magnetization is not None:
            return float(prep.magnetization["y_meas"][-1])
        return self.act.outputs_at(prep.state)["y_meas"]


def preview_window(target: np.ndarray, width: int, online: bool = False) -> np.ndarray:
    """(width, n) columns y*_k+1..y*_k+width for k = 0..n-1 of ``target`` (n + 1
    values), held at the last value past the end; ``online``: y*_k+1 in every row."""
    n = target.size - 1
    if online:
        return np.tile(target[1:], (width, 1))
    index = np.minimum(np.arange(1, n + 1)[None, :] + np.arange(width)[:, None], n)
    return target[index]
