"""The plant interface: what the optimizer, the closed loop, the sweep and the fit need
from a hysteretic actuator on the rig, and the registry that finds a plant type by the
``type`` key of its config.

A plant is a discrete system on the rig's sample grid (period ``dt``), advanced in
``substeps`` equal steps per sample. Its state vector is laid out by a :class:`Layout`:
first ``head`` plant-specific states (among them the bounded ``drive``, a coil current or
a stack voltage, and ``M``, the hysteresis output at the start of the step), then the
HEM's moment fractions ``x``, then the linear structure and sensor states ``z``. Between
them sits one scalar hysteresis input, the "field" (A/m for a magnetic material, V/m for
a ferroelectric), linear in the drive. The HEM (:mod:`hysteresis_ocp.hem`) maps the
field history to the hysteresis output; the rest of the step is plant-specific.

The interface (abstract methods and attributes) is small; :class:`Plant` builds on it
the sample step with the DAC and ADC, the compiled runner, the seeded sensor noise,
``simulate`` and the protocol. A new plant type is a module with a subclass and its
config model, registered by :func:`register_plant`; see docs/extending.md.
"""
from __future__ import annotations

import hashlib
import json
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from ..codegen import Accumulator, compile_function
from ..config.schema import CONFIG_TYPES, PlantConfig
from ..errors import ConfigError, InputError, ModelRangeError
from . import chain

# step outputs every plant has (the closed loop, the sweep and the CLI read them by
# name), besides its drive (``Plant.drive_output``) and its own (``Plant.outputs``)
REQUIRED_OUTPUTS = ("V_dac", "H", "M", "y", "y_meas")


@dataclass
class Layout:
    """Index ranges of a plant's state vector.

    Parameters
    ----------
    n_hem : number of HEM moment fractions (0 in a condensed method's state).
    n_z : number of structure and sensor states.
    head : number of plant-specific states before the fractions.
    drive : index of the bounded drive state (coil current, stack voltage, ...).
    M : index of the hysteresis output at the start of the step.
    """

    n_hem: int
    n_z: int
    head: int = 4
    drive: int = 0
    M: int = 2

    @property
    def x(self) -> slice:
        return slice(self.head, self.head + self.n_hem)

    @property
    def z(self) -> slice:
        return slice(self.head + self.n_hem, self.head + self.n_hem + self.n_z)

    @property
    def size(self) -> int:
        return self.head + self.n_hem + self.n_z

    @property
    def without_fractions(self) -> np.ndarray:
        """Indices of the state without the HEM fractions (the condensed methods' state)."""
        return np.r_[0:self.x.start, self.z]

    def with_fractions(self, s, x):
        """The full state (CasADi) from a state without fractions ``s`` and fractions ``x``."""
        return ca.vertcat(s[:self.x.start], x, s[self.x.start:])

    def condensed(self) -> "Layout":
        """This layout without the fractions."""
        return type(self)(**{**self.__dict__, "n_hem": 0})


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


def sensor_noise(nz, n: int, rng: np.random.Generator) -> np.ndarray:
    """White noise at the two ADC inputs (V), shape (2, n), at the config's rig.noise
    rms levels (displacement channel, second channel), drawn from ``rng``."""
    if nz.displacement_V_rms == 0 and nz.current_V_rms == 0:
        return np.zeros((2, n))
    return rng.standard_normal((2, n)) * np.array([[nz.displacement_V_rms], [nz.current_V_rms]])


class Plant(ABC):
    """A hysteretic actuator on the rig: the design model or a virtual rig.

    Subclasses set, in their constructor, after ``Plant.__init__``: ``hem`` (the
    :class:`~hysteresis_ocp.hem.HEM`), ``layout``, ``C_y`` and ``C_meas`` (rows on the
    ``z`` states: the true displacement and what the rig reports, m), and implement the
    abstract methods. Units: SI; the field in the plant's own unit (``units["H"]``).

    Parameters
    ----------
    cfg : the plant's validated config.
    quantize : DAC and ADC rounding.
    compiled : the sample step as generated C (see ``codegen``), else CasADi's VM.
    active_set : the simulator evaluates the HEM on its active set (``hem.active``).
    """

    #: step outputs, in order; among them ``REQUIRED_OUTPUTS`` and ``drive_output``
    outputs: tuple[str, ...] = ()
    #: the output that is the drive's value at each sample, what it is and its unit
    drive_output: str = "drive"
    drive_name: str = "drive"
    drive_unit: str = ""
    #: the config key of ``drive_rating`` (for messages), or ""
    rating_key: str = ""
    #: column name (with unit) of each output, as result files name them
    units: dict[str, str] = {}
    #: how messages name the protocol run (``protocol_voltage``)
    protocol_label: str = "the protocol"
    #: the field's unit, and the config key of the field window
    field_unit: str = ""
    window_key: str = "field_window"
    #: the output that reports how well the step's implicit solve converged (or None),
    #: and the residual above which a sample counts as solved short
    residual_output: str | None = None
    residual_reported: float = float("inf")
    #: a typical size of the field (its unit): the optimizers' unit of field and residual
    field_scale: float = 1.0
    #: the simulator step's disturbance inputs, by name with unit (e.g. "F_load_N"), each
    #: one value per sample held over it; the optimizer's and the controllers' equations
    #: never see them (the design model does not know the load). Empty: none; such a
    #: plant's ``substep`` takes no disturbance argument
    disturbances: tuple[str, ...] = ()
    #: the config keys a parameter fit (``hysteresis_ocp.fit``) may estimate
    #: (``plant.fittable``)
    fittable: dict = {}

    def __init__(self, cfg: PlantConfig, quantize: bool = True, compiled: bool = True,
                 active_set: bool = True):
        self.cfg = cfg
        self.dt = 1.0 / cfg.rig.sample_rate_Hz
        self.substeps = cfg.numerics.substeps
        self.h = self.dt / self.substeps          # plant integration step, s
        self.quantize = quantize
        self.compiled = compiled
        self.active_set = active_set

    # --- what a plant type provides ----------------------------------------------------
    @abstractmethod
    def initial_state(self) -> np.ndarray:
        """The state at rest before the protocol (numpy, ``layout.size``)."""

    @abstractmethod
    def field_of_drive(self, drive):
        """The field for a drive value (float, numpy or CasADi; linear in the drive)."""

    @abstractmethod
    def substep(self, s, u_held):
        """The simulator's substep of length ``h`` with the DAC output ``u_held`` (V):
        (next state, the residual its implicit solve left, in field units). A plant
        with ``disturbances`` takes a third argument, their values held over the sample
        (a CasADi column in ``disturbances`` order)."""

    @abstractmethod
    def substep_given_field(self, s, u_held, H_new, M_new):
        """(next state, residuals) for a trial end-of-substep field and hysteresis output:
        the simulator's equations without its inner solve. Residuals: (the balance that
        fixes the field, in field units; ``M_new`` minus the HEM's output). The optimizer
        imposes them as constraints."""

    @abstractmethod
    def substep_given_drive(self, s, H_new, M_new):
        """The field prescribed (the drive is the input, the paper's route): (next state,
        ``M_new`` minus the HEM's output, the amplifier output this substep needs, V)."""

    @abstractmethod
    def sample_outputs(self, s, u_held, residual, noise):
        """The outputs after a sample (CasADi), in ``outputs`` order, from the state ``s``
        at its end, the DAC output, the largest substep residual and the ADC noise."""

    @abstractmethod
    def outputs_at(self, s: np.ndarray) -> dict:
        """Noise-free outputs of a state (the sample-0 row of a run), by name."""

    @abstractmethod
    def amplitude_bound(self, C_out: np.ndarray, drive_peak: float) -> float:
        """An upper bound (m) on how far the output ``C_out`` can move from rest with the
        drive within +-``drive_peak``, for any input and horizon."""

    @property
    @abstractmethod
    def drive_rating(self) -> float:
        """The drive's rms rating (its unit): the optimizer's rms bound."""

    @property
    def field_window(self) -> tuple[float, float] | None:
        """The field range in which the (reduced) HEM is valid, or None."""
        return None

    def dac_for_amplifier(self, v):
        """The DAC voltage for an amplifier output ``v`` (V): over the amplifier's gain,
        its lag ignored (the field route's voltage, as the paper's (32))."""
        return v / self.cfg.rig.amplifier.gain_V_per_V

    def protocol_voltage(self) -> np.ndarray:
        """DAC samples (V) of the protocol that sets the material's state before a drive
        (magnetization, poling); empty if none."""
        return np.zeros(0)

    def inverse_compensator(self):
        """The plant inverted sample by sample for a wanted displacement (an object with
        ``n_state``, ``state_of(s)`` and ``step_function(c, y_target) -> (u, c_next,
        status)``), for model-based controllers; a plant type without one raises."""
        raise InputError(f"{self.cfg.name}: plant type {self.cfg.type!r} has no inverse "
                         "compensator (controller inverse_pi needs one)")

    def check_residual(self, residual: np.ndarray) -> None:
        """Refuse a run whose implicit solve was left unsolved (default: nothing)."""

    # --- built on the interface --------------------------------------------------------
    def step_expr(self, s, u, noise, disturbance=None):
        """State after one sample and the sample's outputs (CasADi expressions), with the
        ``disturbances`` held over it (a column; None: none)."""
        u_held = chain.quantize(u, self.cfg.rig.dac) if self.quantize else u
        extra = (disturbance,) if self.disturbances and disturbance is not None else ()
        residual = 0
        for _ in range(self.substeps):
            s, r = self.substep(s, u_held, *extra)
            residual = ca.fmax(residual, ca.fabs(r))
        return s, self.sample_outputs(s, u_held, residual, noise)

    def displacement(self, s):
        """True tip displacement of a state (m)."""
        return ca.mtimes(ca.sparsify(ca.DM(self.C_y)), s[self.layout.z])

    def column(self, name: str) -> str:
        """The result-file column of output ``name`` (with its unit)."""
        return self.units.get(name, name)

    @cached_property
    def _step_mx(self) -> ca.Function:
        s, u, noise = ca.MX.sym("s", self.layout.size), ca.MX.sym("u"), ca.MX.sym("noise", 2)
        d = ca.MX.sym("d", len(self.disturbances))
        s_new, out = self.step_expr(s, u, noise, d)
        return ca.Function("plant_step", [s, u, noise, d], [s_new, out],
                           ["s", "u", "noise", "d"], ["s_next", "out"])

    @cached_property
    def step_function(self) -> ca.Function:
        """plant_step(s, u, noise, d) -> (s_next, outputs); outputs named in ``outputs``;
        d: the ``disturbances`` over the sample (no rows for a plant without)."""
        return compile_function(self._step_mx) if self.compiled else self._step_mx

    def disturbance_samples(self, disturbance, n: int) -> np.ndarray:
        """The disturbance inputs over n samples as the step takes them, (rows of
        ``disturbances``, n): None is zero; one row may be given as a 1-D array. A plant
        without disturbance inputs refuses a nonzero one."""
        rows = len(self.disturbances)
        if disturbance is None:
            return np.zeros((rows, n))
        d = np.asarray(disturbance, float)
        if not rows:
            if d.size and np.any(d != 0):
                raise InputError(f"disturbance: plant type {self.cfg.type!r} has no "
                                 "disturbance input (Plant.disturbances is empty)")
            return np.zeros((0, n))
        d = d.reshape(1, -1) if d.ndim == 1 and rows == 1 else d
        if d.shape != (rows, n):
            raise InputError(f"disturbance: shape {d.shape}, needs ({rows}, {n}): one row per "
                             f"input ({', '.join(self.disturbances)}), one value per sample")
        if not np.all(np.isfinite(d)):
            raise InputError(f"disturbance: not finite at sample "
                             f"{int(np.argmin(np.all(np.isfinite(d), axis=0)))}")
        return d

    def _digest_extra(self) -> str:
        """What ``simulate`` checks beyond the step, for ``model_digest``."""
        return repr((self.field_window, ca.__version__))

    @cached_property
    def model_digest(self) -> str:
        """A hash of what one sample computes: the step Function's serialization (every
        equation and parameter in it, quantization included) and the checks ``simulate``
        applies to a run. Plants with equal digests simulate alike."""
        text = self._step_mx.serialize() + self._digest_extra()
        return hashlib.sha256(text.encode()).hexdigest()

    @cached_property
    def runner(self) -> Accumulator:
        """The step Function run over a horizon (see ``codegen.Accumulator``)."""
        return Accumulator(self.step_function)

    def noise(self, n: int) -> np.ndarray:
        """Seeded sensor noise at the ADC inputs (V), shape (2, n): one stream per
        plant, continued from call to call (the protocol and the drive that follows
        get different samples; the same sequence of calls gives the same numbers)."""
        if not hasattr(self, "_rng"):
            self._rng = np.random.default_rng(self.cfg.rig.noise.seed)
        return sensor_noise(self.cfg.rig.noise, n, self._rng)

    def check_signals(self, sig: dict) -> None:
        """Refuse a run that left the model's field window or whose implicit solve was
        left unsolved (its numbers would be presented as a simulation)."""
        bad = [k for k, v in sig.items() if not np.all(np.isfinite(v))]
        if bad:
            raise ModelRangeError(
                f"{self.cfg.name}: the simulation produced non-finite values of "
                f"{', '.join(bad)}; check the config for values that make the model singular")
        window, H = self.field_window, sig["H"]
        if window is not None and (H.min() < window[0] or H.max() > window[1]):
            raise ModelRangeError(
                f"{self.cfg.name}: the field reached {H.min():.4g}..{H.max():.4g} "
                f"{self.field_unit}, outside {self.window_key} [{window[0]:.4g}, "
                f"{window[1]:.4g}] in which kernels may switch; widen the window (or set it "
                "to null)")
        if self.residual_output is not None:
            self.check_residual(sig[self.residual_output])

    def simulate(self, u_dac, s0=None, noise=None, keep_states: bool = False,
                 disturbance=None) -> SimulationResult:
        """Run the plant for DAC commands ``u_dac`` (V, one per sample) from state ``s0``
        (default ``initial_state()``). With ``keep_states`` the result's ``states`` holds
        the state at every sample (columns 0..n), for example to initialize an optimizer.
        ``disturbance``: the ``disturbances`` per sample (``disturbance_samples``;
        default zero)."""
        u = np.asarray(u_dac, float).ravel()
        if not np.all(np.isfinite(u)):
            raise ModelRangeError(f"{self.cfg.name}: the DAC command is not a finite number at "
                                  f"sample {int(np.argmin(np.isfinite(u)))}")
        s = self.initial_state() if s0 is None else np.asarray(s0, float)
        noise = self.noise(u.size) if noise is None else np.asarray(noise, float)
        first = self.outputs_at(s)
        d = self.disturbance_samples(disturbance, u.size)
        S, Y = self.runner.run(s, u.reshape(1, -1), noise, d, keep_states=keep_states)
        last = S[:, -1] if S.shape[1] else s
        Y = np.hstack([np.array([[first[k]] for k in self.outputs]), Y])
        sig = {k: Y[j] for j, k in enumerate(self.outputs)}
        self.check_signals(sig)
        sig["V_dac"] = np.append(sig["V_dac"][1:], np.nan)   # held over the following interval
        return SimulationResult(self.dt * np.arange(u.size + 1), sig, last,
                                np.hstack([s.reshape(-1, 1), S]) if keep_states else None)


_HEMS: dict[str, tuple] = {}        # see shared_hem


def shared_hem(key, build):
    """(HEM, initial fractions) from ``build()``, built once per process for ``key`` (a
    JSON-able description of what they depend on, the plant type first; the 8 latest
    kept): configs that differ elsewhere, such as a calibrated output scale, share them,
    and the HEM's symbolic build is the larger part of building a plant. The fractions
    are a copy, the caller's to change."""
    text = json.dumps(key, sort_keys=True, default=str)
    if text not in _HEMS:
        if len(_HEMS) >= 8:
            _HEMS.pop(next(iter(_HEMS)))
        _HEMS[text] = build()
    hem, x = _HEMS[text]
    return hem, x.copy()


def restrict_to_window(hem, x, window, margin_widths: float, window_key: str):
    """(HEM, fractions) reduced to the kernels that can switch within the field
    ``window`` ([low, high], or None: unchanged) or ``margin_widths`` switching widths of
    it (``HEM.restrict``); ``window_key`` names the config key in the error for a window
    in which no kernel switches."""
    if window is None:
        return hem, x
    small = hem.restrict(x, *window, margin_widths / hem.kernel.a)
    if small.n == 0:
        lo, hi = window
        raise ConfigError(f"{window_key} [{lo:g}, {hi:g}]: no kernel of the grid switches in "
                          "it (the coercive and interaction densities lie beyond it)")
    return small, x[small.kept]


PLANTS: dict[str, type[Plant]] = {}


def register_plant(name: str, plant: type[Plant], config_model: type[PlantConfig]) -> type[Plant]:
    """Make plant type ``plant`` (with its config model, a :class:`PlantConfig` subclass)
    available to configs whose ``type`` is ``name``. A plant type outside the package
    registers as ``"MODULE:NAME"``: a config naming it imports MODULE (in every process
    of a sweep), which registers it."""
    missing = set(REQUIRED_OUTPUTS) - set(plant.outputs) | (
        set() if plant.drive_output in plant.outputs else {plant.drive_output})
    if missing:
        raise TypeError(f"plant type {name!r}: its outputs lack {', '.join(sorted(missing))}")
    PLANTS[name] = plant
    CONFIG_TYPES[name] = config_model
    return plant


def build_plant(cfg: PlantConfig, **options) -> Plant:
    """The plant of ``cfg`` (by its ``type``); ``options`` as :class:`Plant`'s."""
    kind = getattr(cfg, "type", None)
    if kind not in PLANTS:
        raise ConfigError(f"type {kind!r}: must be one of {', '.join(PLANTS)}")
    return PLANTS[kind](cfg, **options)
