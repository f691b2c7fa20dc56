"""The virtual actuator and rig: one CasADi step function per sample, run with mapaccum.

Signal path per sample (10 kHz):
DAC (quantize, hold) -> amplifier (first order) -> coil + HEM (implicit flux balance)
-> force (11) -> structure + probe + signal amplifier (exact first-order-hold
discretization) -> ADC (noise, quantize). The current monitor feeds the same ADC.
Everything after the DAC advances in ``numerics.substeps`` equal substeps per sample:
the force's straight-line hold is second-order accurate, and within a sample the
current bends as the amplifier follows the DAC step.

State vector, in order: i (A), lambda (Wb-turns), M (A/m), v_amp (V), x (HEM fractions),
z (structure and sensor states). M is the magnetization at the start of the step, the
memory of the first-order hold of the force.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from ..codegen import Accumulator, compile_function
from ..errors import CoilSolveError, ConfigError, ModelRangeError  # noqa: F401  (re-exported)
from ..config.schema import ActuatorConfig
from . import chain
from .coil import CoilModel, CoilParameters
from .material import build_hem
from .structure import (ForceParameters, foh_discretize, foh_step, impulse_l1_bound,
                        magnetostrictive_force, static_state, structure_state_space)

OUTPUTS = ("V_dac", "V_amp", "i", "H", "M", "y", "y_meas", "i_meas", "coil_residual")
# largest flux residual (A/m) the coil solve may leave: 1e-5 of the field's range, a
# current error below 0.2 mA, under the current ADC's resolution (0.46 mA)
COIL_RESIDUAL_LIMIT = 1.0
# a residual above this (A/m) is a coil solve stopped short of its tolerance, counted and
# reported: the Newton iteration's stall at the rounding of H leaves at most about
# slope x 1e-8 A/m (4e-5 on the sharp rig kernel)
COIL_RESIDUAL_REPORTED = 1e-3


def sensor_noise(nz, n: int, rng: np.random.Generator) -> np.ndarray:
    """White noise at the two ADC inputs (V), shape (2, n), at the config's rig.noise
    rms levels (displacement channel, current channel), drawn from ``rng``."""
    if nz.displacement_V_rms == 0 and nz.current_V_rms == 0:
        return np.zeros((2, n))
    return rng.standard_normal((2, n)) * np.array([[nz.displacement_V_rms], [nz.current_V_rms]])


@dataclass
class Layout:
    """Index ranges of the plant state vector."""

    n_hem: int
    n_z: int

    i: int = 0
    lam: int = 1
    M: int = 2
    v_amp: int = 3

    @property
    def x(self) -> slice:
        return slice(4, 4 + self.n_hem)

    @property
    def z(self) -> slice:
        return slice(4 + self.n_hem, 4 + self.n_hem + self.n_z)

    @property
    def size(self) -> int:
        return 4 + self.n_hem + self.n_z

    @property
    def without_fractions(self) -> np.ndarray:
        """Indices of the state without the HEM fractions (the condensed methods' state)."""
        return np.r_[0:self.x.start, self.z]

    def with_fractions(self, s, x):
        """The full state (CasADi) from a state without fractions ``s`` and fractions ``x``."""
        return ca.vertcat(s[:self.x.start], x, s[self.x.start:])


@dataclass
class SimulationResult:
    """Sampled signals of a run (SI units), one row per sample instant t[k] = k dt.

    Sample 0 is the initial state; V_dac[k] is the voltage held over (t[k], t[k+1]]; the
    other signals are values at t[k]. ``state`` is the plant state after the last sample."""

    t: np.ndarray
    signals: dict
    state: np.ndarray = field(repr=False)
    states: np.ndarray | None = field(default=None, repr=False)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


_HEMS: dict[str, tuple] = {}     # see Actuator._hem_and_initial_fractions


class Actuator:
    """Plant built from an :class:`ActuatorConfig` (design model or virtual rig)."""

    def __init__(self, cfg: ActuatorConfig, quantize: bool = True, compiled: bool = True,
                 active_set: bool = True):
        """``quantize``: DAC and ADC rounding; ``compiled``: the step as generated C;
        ``active_set``: the coil solve evaluates the HEM on its active set (``hem.active``;
        frozen and saturated kernels by their exact limits), else every kernel in full."""
        self.cfg = cfg
        self.dt = 1.0 / cfg.rig.sample_rate_Hz
        self.substeps = cfg.numerics.substeps
        self.h = self.dt / self.substeps          # plant integration step, s
        self.hem, self.x0 = self._hem_and_initial_fractions(cfg)
        self.coil = CoilModel(CoilParameters.from_config(cfg), self.hem.kernel.eta)
        self.force = ForceParameters.from_config(cfg)
        self.structure = structure_state_space(cfg)
        self.sensor = chain.sensor_state_space(cfg.rig)
        self.mech = self.structure.series(self.sensor)
        self.newton_iterations = cfg.numerics.coil_newton_iterations
        self.quantize = quantize
        self.compiled = compiled
        self.active_set = active_set
        self.layout = Layout(self.hem.n, self.mech.n)
        self.Phi, self.G0, self.G1 = foh_discretize(self.mech, self.h)
        self.C_y = np.hstack([self.structure.C, np.zeros((1, self.sensor.n))])
        self.C_v = self.mech.C
        # what the rig reports as displacement (noise-free, unquantized): the sensor lags
        self.C_meas = chain.displacement_from_adc(self.C_v, cfg.rig)

    # --- state ---------------------------------------------------------------------------
    @staticmethod
    def _hem_and_initial_fractions(cfg: ActuatorConfig):
        """The HEM (restricted to the field window, if the config has one) and the
        fractions of its kernels at rest in the bias field per ``initial_state``; built
        once per process for the keys it depends on (configs differing elsewhere, such
        as a calibrated force coefficient, share it: its symbolic build costs 0.2-0.4 s)."""
        key = json.dumps([cfg.material.model_dump(), cfg.coil.bias_field_A_per_m,
                          cfg.initial_state], sort_keys=True, default=str)
        if key not in _HEMS:
            if len(_HEMS) >= 8:
                _HEMS.pop(next(iter(_HEMS)))
            _HEMS[key] = Actuator._build_hem_and_fractions(cfg)
        hem, x = _HEMS[key]
        return hem, x.copy()

    @staticmethod
    def _build_hem_and_fractions(cfg: ActuatorConfig):
        hem = build_hem(cfg.material)
        start = {"virgin": 0.5, "positive": 1.0, "negative": 0.0}[cfg.initial_state]
        x = hem.relaxed_state(cfg.coil.bias_field_A_per_m, start * np.ones(hem.n))
        grid = cfg.material.grid
        if grid.field_window_A_per_m is None:
            return hem, x
        margin = grid.window_margin_widths / hem.kernel.a
        small = hem.restrict(x, *grid.field_window_A_per_m, margin)
        if small.n == 0:
            lo, hi = grid.field_window_A_per_m
            raise ConfigError(f"material.grid.field_window_A_per_m [{lo:g}, {hi:g}]: no kernel "
                              "of the grid switches in it (the coercive and interaction "
                              "densities lie beyond it)")
        return small, x[small.kept]

    def initial_state(self) -> np.ndarray:
        """Rod at rest in the bias field, zero current, fractions per ``initial_state``."""
        H = self.coil.H_bias
        x = self.x0
        M = float(self.hem.magnetization_function(x, H))
        F = float(magnetostrictive_force(M, self.force))
        z = static_state(self.mech) * F
        s = np.zeros(self.layout.size)
        L = self.layout
        s[L.lam], s[L.M], s[L.x], s[L.z] = self.coil.flux(H, M), M, x, z
        return s

    # --- one sample -----------------------------------------------------------------------
    def step_expr(self, s, u, noise):
        """State after one sample and the sample's outputs (CasADi expressions)."""
        rig = self.cfg.rig
        u_held = chain.quantize(u, rig.dac) if self.quantize else u
        residual = 0
        for _ in range(self.substeps):
            s, r = self._substep(s, u_held)
            residual = ca.fmax(residual, ca.fabs(r))
        L = self.layout
        i, M = s[L.i], s[L.M]
        out = ca.vertcat(u_held, s[L.v_amp], i, self.coil.field(i), M, self.displacement(s),
                         *self._measured(s, noise), residual)
        return s, out

    def _measured(self, s, noise):
        """(y_meas, i_meas): what the rig reports of state s, with noise (V) at the two
        ADC inputs: sensor chain, ADC quantization, back to metres and amperes."""
        rig, L = self.cfg.rig, self.layout
        v_y = ca.mtimes(ca.DM(self.C_v), s[L.z]) + noise[0]
        v_i = chain.adc_from_current(s[L.i], rig) + noise[1]
        if self.quantize:
            v_y, v_i = chain.quantize(v_y, rig.adc), chain.quantize(v_i, rig.adc)
        return chain.displacement_from_adc(v_y, rig), chain.current_from_adc(v_i, rig)

    def _substep(self, s, u_held):
        """One integration step of length h with the DAC output u_held (simulator: the
        end-of-step field comes from the coil's Newton solve); also the flux residual
        (A/m) that solve left."""
        L, h = self.layout, self.h
        v_end, v_mean = chain.amplifier_step(s[L.v_amp], u_held, self.cfg.rig.amplifier, h)
        H_new, x_new, M_new, r = self.coil.solve_field(s[L.lam], s[L.i], s[L.M], v_mean, h,
                                                       s[L.x], self._hem_update,
                                                       self.newton_iterations)
        return self._advance(s, v_end, v_mean, H_new, x_new, M_new), r

    def _hem_update(self, x, H, dt):
        """The HEM step of the simulator's coil solve: on the active set unless the
        actuator was built without it."""
        return self.hem.update(x, H, dt, active=self.active_set)

    def substep_given_field(self, s, u_held, H_new, M_new=None):
        """(state after one substep, residuals) for a trial end-of-substep field.

        The optimizer imposes residuals = 0 as constraints instead of solving for H_new:
        the same equations as the simulator's step, without its inner iteration. The
        residual is the flux balance; with a trial magnetization M_new as well, it is
        (flux balance, M_new minus the HEM's magnetization), and the rest of the step
        sees M only through M_new, which keeps the optimizer's Jacobian sparse (the
        structure then couples to one variable, not to every moment fraction)."""
        L, h = self.layout, self.h
        v_end, v_mean = chain.amplifier_step(s[L.v_amp], u_held, self.cfg.rig.amplifier, h)
        x_new, M_hem, _ = self.hem.update(s[L.x], H_new, h)
        if M_new is None:
            r = self.coil.flux_residual(s[L.lam], s[L.i], v_mean, h, H_new, M_hem)
            return self._advance(s, v_end, v_mean, H_new, x_new, M_hem), r
        r = self.coil.flux_residual(s[L.lam], s[L.i], v_mean, h, H_new, M_new)
        return (self._advance(s, v_end, v_mean, H_new, x_new, M_new),
                ca.vertcat(r, M_new - M_hem))

    def substep_given_current(self, s, H_new, M_new):
        """(state after one substep, magnetization defect) with the field prescribed: the
        paper's route, where the coil current is the input. The coil then needs the mean
        voltage ``coil.voltage_for`` (32), which the state records as v_amp."""
        L, h = self.layout, self.h
        x_new, M_hem, _ = self.hem.update(s[L.x], H_new, h)
        v_mean = self.coil.voltage_for(s[L.lam], s[L.i], h, H_new, M_new)
        return self._advance(s, v_mean, v_mean, H_new, x_new, M_new), M_new - M_hem

    def _advance(self, s, v_end, v_mean, H_new, x_new, M_new):
        """The explicit part of a substep, given the end-of-substep field and HEM state."""
        L, h = self.layout, self.h
        i, lam, M, z = s[L.i], s[L.lam], s[L.M], s[L.z]
        i_new = self.coil.current(H_new)
        lam_new = self.coil.flux_after(lam, i, v_mean, h, i_new)
        F, F_new = magnetostrictive_force(M, self.force), magnetostrictive_force(M_new, self.force)
        z_new = foh_step(ca.DM(self.Phi), ca.DM(self.G0), ca.DM(self.G1), z, F, F_new)
        return ca.vertcat(i_new, lam_new, M_new, v_end, x_new, z_new)

    def amplitude_bound(self, C_out: np.ndarray, current_peak: float) -> float:
        """An upper bound on how far (m) the output ``C_out`` (a row on the structure and
        sensor states) can move from rest with currents within +-``current_peak`` (A),
        for any drive and horizon: the force stays between its values at the model's
        extreme magnetizations (every kernel positive at the largest field, negative at
        the smallest), so the output's change is at most that force range times the L1
        norm of the structure's impulse response, bounded by
        ``structure.impulse_l1_bound``. A reference beyond it cannot be reached; one
        within it may still not be."""
        H = np.array([float(self.coil.field(-current_peak)), float(self.coil.field(current_peak))])
        window = self.cfg.material.grid.field_window_A_per_m
        if window is not None:
            H = np.clip(H, *window)
        M_lo = float(self.hem.magnetization_function(np.zeros(self.hem.n), H.min()))
        M_hi = float(self.hem.magnetization_function(np.ones(self.hem.n), H.max()))
        p = self.force
        M = [M_lo, M_hi]
        if p.a2_N_m2_per_A2:                        # the quadratic's vertex, if inside
            vertex = p.M_ref_A_per_m - p.a1_N_per_A_m / (2 * p.a2_N_m2_per_A2)
            M += [vertex] if M_lo < vertex < M_hi else []
        F = [float(magnetostrictive_force(m, p)) for m in M]
        return float(impulse_l1_bound(self.mech, C_out) * (max(F) - min(F)))

    def displacement(self, s):
        """True tip displacement of a state (m)."""
        return ca.mtimes(ca.sparsify(ca.DM(self.C_y)), s[self.layout.z])

    @cached_property
    def _step_mx(self) -> ca.Function:
        s, u, noise = ca.MX.sym("s", self.layout.size), ca.MX.sym("u"), ca.MX.sym("noise", 2)
        s_new, out = self.step_expr(s, u, noise)
        return ca.Function("plant_step", [s, u, noise], [s_new, out],
                           ["s", "u", "noise"], ["s_next", "out"])

    @cached_property
    def step_function(self) -> ca.Function:
        """plant_step(s, u, noise) -> (s_next, outputs); outputs named in ``OUTPUTS``.

        Built in MX around the grid-mapped kernel and compiled (see codegen)."""
        return compile_function(self._step_mx) if self.compiled else self._step_mx

    @cached_property
    def model_digest(self) -> str:
        """A hash of what one sample computes: the step Function's serialization (every
        equation and parameter in it, quantization included) and the checks ``simulate``
        applies to a run. Actuators with equal digests simulate alike."""
        window = self.cfg.material.grid.field_window_A_per_m
        text = self._step_mx.serialize() + repr((window, COIL_RESIDUAL_LIMIT, ca.__version__))
        return hashlib.sha256(text.encode()).hexdigest()

    @cached_property
    def runner(self) -> Accumulator:
        """The step Function run over a horizon (see ``codegen.Accumulator``)."""
        return Accumulator(self.step_function)

    def noise(self, n: int) -> np.ndarray:
        """Seeded sensor noise at the ADC inputs (V), shape (2, n): one stream per
        actuator, continued from call to call (the protocol and the drive that follows
        get different samples; the same sequence of calls gives the same numbers)."""
        if not hasattr(self, "_rng"):
            self._rng = np.random.default_rng(self.cfg.rig.noise.seed)
        return sensor_noise(self.cfg.rig.noise, n, self._rng)

    def _check_window(self, H: np.ndarray) -> None:
        window = self.cfg.material.grid.field_window_A_per_m
        if window is not None and (H.min() < window[0] or H.max() > window[1]):
            raise ModelRangeError(
                f"{self.cfg.name}: the field reached {H.min():.4g}..{H.max():.4g} A/m, outside "
                f"material.grid.field_window_A_per_m [{window[0]:.4g}, {window[1]:.4g}] in "
                "which kernels may switch; widen the window (or set it to null)")

    def check_signals(self, sig: dict) -> None:
        """Refuse a run that left the model's field window or in which the coil's flux
        balance was not solved (its numbers would be presented as a simulation)."""
        bad = [k for k, v in sig.items() if not np.all(np.isfinite(v))]
        if bad:
            raise ModelRangeError(
                f"{self.cfg.name}: the simulation produced non-finite values of "
                f"{', '.join(bad)}; check the config for values that make the model singular")
        self._check_window(sig["H"])
        r = sig["coil_residual"]
        k = int(np.argmax(r))
        if r[k] > COIL_RESIDUAL_LIMIT:
            raise CoilSolveError(
                f"{self.cfg.name}: the coil's flux balance was left unsolved at sample {k} "
                f"(residual {r[k]:.3g} A/m, limit {COIL_RESIDUAL_LIMIT:g}) after "
                f"numerics.coil_newton_iterations = {self.newton_iterations}; raise it "
                "(at most 100) or numerics.substeps")

    def outputs_at(self, s: np.ndarray) -> dict:
        """Noise-free outputs of a state (the sample-0 row of a run); the measurements
        through the sensor chain and, like every later row, the ADCs' quantization."""
        L = self.layout
        y = float((self.C_y @ s[L.z]).item())
        y_meas, i_meas = self._measured(ca.DM(s), [0.0, 0.0])
        return {"V_dac": 0.0, "V_amp": float(s[L.v_amp]), "i": float(s[L.i]),
                "H": float(self.coil.field(s[L.i])), "M": float(s[L.M]), "y": y,
                "y_meas": float(y_meas), "i_meas": float(i_meas), "coil_residual": 0.0}

    def simulate(self, u_dac, s0=None, noise=None, keep_states: bool = False) -> SimulationResult:
        """Run the rig for DAC commands u_dac (V, one per sample) from state s0.

        With keep_states the result's ``states`` holds the state at every sample
        (columns 0..n), for example to initialize an optimizer."""
        u = np.asarray(u_dac, float).ravel()
        if not np.all(np.isfinite(u)):
            raise ModelRangeError(f"{self.cfg.name}: the DAC command is not a finite number at "
                                  f"sample {int(np.argmin(np.isfinite(u)))}")
        s = self.initial_state() if s0 is None else np.asarray(s0, float)
        noise = self.noise(u.size) if noise is None else np.asarray(noise, float)
        first = self.outputs_at(s)
        S, Y = self.runner.run(s, u.reshape(1, -1), noise, keep_states=keep_states)
        last = S[:, -1] if S.shape[1] else s
        Y = np.hstack([np.array([[first[k]] for k in OUTPUTS]), Y])
        sig = {k: Y[j] for j, k in enumerate(OUTPUTS)}
        self.check_signals(sig)
        sig["V_dac"] = np.append(sig["V_dac"][1:], np.nan)   # held over the following interval
        return SimulationResult(self.dt * np.arange(u.size + 1), sig, last,
                                np.hstack([s.reshape(-1, 1), S]) if keep_states else None)
