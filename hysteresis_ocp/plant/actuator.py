"""The virtual actuator and rig: one CasADi step function per sample, run with mapaccum.

Signal path per sample (10 kHz):
DAC (quantize, hold) -> amplifier (first order) -> coil + HEM (implicit flux balance)
-> force (11), plus the tip load (``disturbances``) -> structure + probe + signal
amplifier (exact first-order-hold discretization) -> ADC (noise, quantize). The current monitor feeds the same ADC.
Everything after the DAC advances in ``numerics.substeps`` equal substeps per sample:
the force's straight-line hold is second-order accurate, and within a sample the
current bends as the amplifier follows the DAC step.

State vector, in order: i (A), lambda (Wb-turns), M (A/m), v_amp (V), x (HEM fractions),
z (structure and sensor states). M is the magnetization at the start of the step, the
memory of the first-order hold of the force.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import CoilSolveError, ConfigError, ModelRangeError  # noqa: F401  (re-exported)
from ..config.schema import ActuatorConfig
from .balance import BalanceLayout, BalanceSteps
from .base import (Plant, SimulationResult, register_plant, restrict_to_window,  # noqa: F401
                   sensor_noise, shared_hem)
from .coil import CoilModel, CoilParameters
from .compensator import InverseCompensator
from .fittable import Fittable
from .material import build_hem
from .protocol import magnetization_voltage
from .structure import (ForceParameters, impulse_l1_bound, magnetostrictive_force,
                        static_state, structure_state_space)

OUTPUTS = ("V_dac", "V_amp", "i", "H", "M", "y", "y_meas", "i_meas", "coil_residual")
# largest flux residual (A/m) the coil solve may leave: 1e-5 of the field's range, a
# current error below 0.2 mA, under the current ADC's resolution (0.46 mA)
COIL_RESIDUAL_LIMIT = 1.0
# a residual above this (A/m) is a coil solve stopped short of its tolerance, counted and
# reported: the Newton iteration's stall at the rounding of H leaves at most about
# slope x 1e-8 A/m (4e-5 on the sharp rig kernel)
COIL_RESIDUAL_REPORTED = 1e-3


def _field_scale(cfg: ActuatorConfig) -> float:
    """Scale of a signed field parameter: 1 kA/m."""
    return 1e3


# the config keys a parameter fit may estimate (plant.fittable)
FITTABLE: dict[str, Fittable] = {
    "material.coercive.median_A_per_m": Fittable("log", "material.coercive.type=lognormal"),
    "material.coercive.sigma": Fittable("log", "material.coercive.type=lognormal"),
    "material.interaction.mean_A_per_m": Fittable("lin", "material.interaction.type=normal",
                                                  _field_scale),
    "material.interaction.std_A_per_m": Fittable("log", "material.interaction.type=normal"),
    "material.chi_m": Fittable("log"),
    "material.M_R_A_per_m": Fittable("log"),
    "material.tau_s": Fittable("log"),
    "material.gamma_m_s2_per_kg": Fittable("log"),
    "material.smoothing_width_A_per_m": Fittable("log", "material.smoothing_width_A_per_m=set"),
    "force.a1_N_per_A_m": Fittable("log"),
    "force.a2_N_m2_per_A2": Fittable("lin", "", lambda c: abs(c.force.a1_N_per_A_m) / 1e4 or 1e-3),
    "force.M_ref_A_per_m": Fittable("lin", "", lambda c: 1e4),
    "structure.lumped.stiffness_N_per_m": Fittable("log", "structure.model=lumped"),
    "structure.lumped.mass_kg": Fittable("log", "structure.model=lumped"),
    "structure.lumped.damping_N_s_per_m": Fittable("log", "structure.model=lumped"),
    "structure.rod.youngs_modulus_Pa": Fittable("log", "structure.model=rod"),
    "structure.rod.density_kg_per_m3": Fittable("log", "structure.model=rod"),
    "structure.rod.damping_Pa_s": Fittable("log", "structure.model=rod"),
    "structure.rod.tip_mass_kg": Fittable("log", "structure.model=rod"),
    "structure.rod.tip_stiffness_N_per_m": Fittable("log", "structure.model=rod"),
    "structure.rod.tip_damping_N_s_per_m": Fittable("log", "structure.model=rod"),
    "coil.resistance_ohm": Fittable("log", voltage_only=True),
    "coil.turns_per_m": Fittable("log"),
    "coil.bias_field_A_per_m": Fittable("lin", "", _field_scale),
}


@dataclass
class CoilLayout(BalanceLayout):
    """The magnetostrictive actuator's state layout: i (the drive), lambda, M, v_amp."""

    i: int = 0


class Actuator(BalanceSteps, Plant):
    """The magnetostrictive actuator (:class:`ActuatorConfig`) on its rig: the design
    model or a virtual rig; a :class:`~hysteresis_ocp.plant.base.Plant`.

    Parameters
    ----------
    cfg : the config.
    quantize : DAC and ADC rounding.
    compiled : the step as generated C.
    active_set : the coil solve evaluates the HEM on its active set (``hem.active``;
        frozen and saturated kernels by their exact limits), else every kernel in full.
    """

    outputs = OUTPUTS
    drive_output = "i"
    drive_name, drive_unit = "current", "A"
    rating_key = "coil.current_rating_A_rms"
    units = {"V_dac": "V_dac_V", "V_amp": "V_amp_V", "i": "i_A", "H": "H_A_per_m",
             "M": "M_A_per_m", "y": "y_m", "y_meas": "y_meas_m", "i_meas": "i_meas_A",
             "coil_residual": "coil_residual_A_per_m"}
    residual_output = "coil_residual"
    residual_reported = COIL_RESIDUAL_REPORTED
    residual_limit = COIL_RESIDUAL_LIMIT
    balance_label = "the coil's flux balance"
    field_scale = 1e4            # A/m
    fittable = FITTABLE
    field_unit = "A/m"
    window_key = "material.grid.field_window_A_per_m"
    protocol_label = "the magnetization protocol (protocol.magnetization)"

    def __init__(self, cfg: ActuatorConfig, quantize: bool = True, compiled: bool = True,
                 active_set: bool = True):
        super().__init__(cfg, quantize, compiled, active_set)
        self.hem, self.x0 = self._hem_and_initial_fractions(cfg)
        self.coil = self.balance = CoilModel(CoilParameters.from_config(cfg), self.hem.kernel.eta)
        self.force = ForceParameters.from_config(cfg)
        self._build_chain(structure_state_space(cfg), CoilLayout)

    # --- state ---------------------------------------------------------------------------
    @staticmethod
    def _hem_and_initial_fractions(cfg: ActuatorConfig):
        """The HEM (restricted to the field window, if the config has one) and the
        fractions of its kernels at rest in the bias field per ``initial_state``, shared
        within the process (``base.shared_hem``)."""
        def build():
            hem = build_hem(cfg.material)
            start = {"virgin": 0.5, "positive": 1.0, "negative": 0.0}[cfg.initial_state]
            x = hem.relaxed_state(cfg.coil.bias_field_A_per_m, start * np.ones(hem.n))
            grid = cfg.material.grid
            return restrict_to_window(hem, x, grid.field_window_A_per_m,
                                      grid.window_margin_widths, Actuator.window_key)
        return shared_hem(["magnetostrictive", cfg.material.model_dump(),
                           cfg.coil.bias_field_A_per_m, cfg.initial_state], build)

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
    def sample_outputs(self, s, u_held, residual, noise):
        L = self.layout
        i, M = s[L.i], s[L.M]
        return ca.vertcat(u_held, s[L.v_amp], i, self.coil.field(i), M, self.displacement(s),
                          *self._measured(s, noise), residual)

    def field_of_drive(self, drive):
        """H = n i + H_bias (18), A/m, for a coil current (A)."""
        return self.coil.field(drive)

    @property
    def drive_rating(self) -> float:
        """The coil's rms current rating, A."""
        return self.cfg.coil.current_rating_A_rms

    @property
    def field_window(self) -> tuple[float, float] | None:
        return self.cfg.material.grid.field_window_A_per_m

    def protocol_voltage(self) -> np.ndarray:
        """The magnetization sine of Section 5 (``protocol.magnetization``)."""
        return magnetization_voltage(self.cfg.protocol, self.dt)

    def force_of(self, M):
        """The magnetostrictive force (11) on the structure, N."""
        return magnetostrictive_force(M, self.force)

    def measured_current(self, s):
        """What the current monitor sees: the coil current, A."""
        return s[self.layout.i]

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

    def inverse_compensator(self):
        """The sample-by-sample inverse of this model (``plant.compensator``)."""
        return InverseCompensator(self)

    def outputs_at(self, s: np.ndarray) -> dict:
        """Noise-free outputs of a state (the sample-0 row of a run); the measurements
        through the sensor chain and, like every later row, the ADCs' quantization."""
        L = self.layout
        y = float((self.C_y @ s[L.z]).item())
        y_meas, i_meas = self._measured(ca.DM(s), [0.0, 0.0])
        return {"V_dac": 0.0, "V_amp": float(s[L.v_amp]), "i": float(s[L.i]),
                "H": float(self.coil.field(s[L.i])), "M": float(s[L.M]), "y": y,
                "y_meas": float(y_meas), "i_meas": float(i_meas), "coil_residual": 0.0}


register_plant("magnetostrictive", Actuator, ActuatorConfig)
