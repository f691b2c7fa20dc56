"""A piezoelectric multilayer stack on the rig (plant type ``piezo_stack``,
:class:`~hysteresis_ocp.config.piezo.PiezoStackConfig`); docs/actuators.md.

Signal path per sample: DAC (quantize, hold) -> amplifier (first order, its output offset
by the bias voltage) -> output resistance R charging the stack -> HEM of the polarization
(implicit charge balance) -> electrostrictive strain -> lumped stack and load -> sensor
chain -> ADC. The N layers are electrically in parallel, each of thickness t and area A:

* field E = V_s / t = (d + V_bias) / t, with the drive d the stack voltage about the bias;
* charge q = N A D = N A eps0 (E + M), M = P / eps0 the HEM's moment in the absorbed
  convention (its reversible part is the wells' slope 1/eta = eps_r - 1), so the
  capacitance, nonlinear through dP/dE and switching included, is the HEM's own;
* R dq/dt = v_amp - d (both about the bias): the coil's balance of ``plant.coil`` with
  lambda = R q, R_coil = 1, n = 1/t, H_bias = V_bias / t, gain R N A eps0; the same
  safeguarded Newton solve, the same constraints for the optimizer (``plant.balance``);
* strain S = Q (P^2 - P_r^2) (electrostriction, P = eps0 M; zero in the remanent state),
  so about a poled state P_0 the piezoelectric coefficient is d33 = 2 Q P_0 eps0
  (eps_r - 1); Q from the datasheet's small-signal d33 at P_0 = P_r. The force on the
  lumped structure is the blocked force Y A S, plus the tip load F_load (the plant's
  disturbance input): m y'' + c y' + (Y A / L + k_L) y = Y A S + F_load.

State: d (V), lambda = R q (V s), M (V/m), v_amp (V, about the bias), the HEM's
fractions, structure and sensor states.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..config.piezo import PiezoStackConfig
from ..config.schema import Lumped
from ..errors import ConfigError
from ..hem import from_ferroelectric
from ..hem.physical import EPS0
from .balance import BalanceSteps
from .base import Plant, register_plant, restrict_to_window, shared_hem
from .fittable import Fittable
from .coil import CoilModel, CoilParameters
from .structure import impulse_l1_bound, lumped_state_space, static_state

OUTPUTS = ("V_dac", "V_amp", "V_drive", "H", "M", "y", "y_meas", "i_meas", "charge_residual")
# largest charge-balance residual (V/m) the solve may leave: 1e-5 of the 1 MV/m fields, as
# the coil's 1 A/m on its 1e5 A/m
CHARGE_RESIDUAL_LIMIT = 10.0
CHARGE_RESIDUAL_REPORTED = 1e-2
# the config keys a parameter fit may estimate (plant.fittable): every positive datasheet or rig
# quantity the step reads, within a factor of 10 of the start (datasheet tolerances are
# percent; a factor beyond 10 is another component)
_LOG10 = Fittable("log", bound=10.0)
FITTABLE: dict[str, Fittable] = {
    **{f"material.{k}": _LOG10 for k in (
        "coercive_field_V_per_m", "remanent_polarization_C_per_m2",
        "saturation_polarization_C_per_m2", "relative_permittivity", "switching_time_s",
        "coercive_spread")},
    "material.thermal_width_V_per_m": Fittable("log", "material.thermal_width_V_per_m=set",
                                               bound=10.0),
    "stack.d33_m_per_V": _LOG10,
    "electrical.output_resistance_ohm": _LOG10,
    **{f"mechanics.{k}": _LOG10 for k in (
        "youngs_modulus_Pa", "density_kg_per_m3", "damping_ratio", "load_stiffness_N_per_m",
        "load_mass_kg")},
    "rig.amplifier.gain_V_per_V": _LOG10,
    "rig.amplifier.bandwidth_Hz": _LOG10,
}

def electrostriction_Q(cfg: PiezoStackConfig) -> float:
    """Q = d33 / (2 P_r eps0 (eps_r - 1)), m^4/C^2: S = Q P^2 has the datasheet's
    small-signal d33 about the remanent state."""
    m = cfg.material
    return cfg.stack.d33_m_per_V / (2 * m.remanent_polarization_C_per_m2 * EPS0
                                    * (m.relative_permittivity - 1))


def lumped_mechanics(cfg: PiezoStackConfig) -> Lumped:
    """The stack and load as one mass-spring-damper: k = Y A / L + k_L, m = rho A L / 3
    + m_L (a fixed-free rod's kinetic energy with a linear mode shape), c = 2 zeta sqrt(k m)."""
    g, mech = cfg.geometry, cfg.mechanics
    k = mech.youngs_modulus_Pa * g.area_m2 / g.length_m + mech.load_stiffness_N_per_m
    m = mech.density_kg_per_m3 * g.area_m2 * g.length_m / 3 + mech.load_mass_kg
    return Lumped(stiffness_N_per_m=k, mass_kg=m,
                  damping_N_s_per_m=2 * mech.damping_ratio * (k * m) ** 0.5)


def poling_voltage(cfg: PiezoStackConfig, dt: float) -> np.ndarray:
    """DAC samples of the poling protocol: from 0 V a ramp to ``peak_V``, a hold, a ramp
    to the bias, the fading conditioning sine about it (if any), a hold (stack voltages
    over the amplifier's gain, about the bias)."""
    p, V_b = cfg.protocol.poling, cfg.stack.bias_voltage_V
    n_r, n_h = int(round(p.ramp_s / dt)), int(round(p.hold_s / dt))
    up = np.linspace(0.0, p.peak_V, n_r, endpoint=False)
    down = np.linspace(p.peak_V, V_b, n_r + 1)[1:]
    f, A = p.conditioning_frequency_Hz, p.conditioning_amplitude_V
    t = dt * np.arange(int(round(p.conditioning_cycles / f / dt)) if A else 0)
    fading = 1 - t * f / max(p.conditioning_cycles, 1e-300)
    sine = V_b + A * fading * np.sin(2 * np.pi * f * t)
    V = np.concatenate([up, np.full(n_h, p.peak_V), down, sine, np.full(n_h, V_b)])
    return (V - V_b) / cfg.rig.amplifier.gain_V_per_V


class PiezoStack(BalanceSteps, Plant):
    """The piezo stack (:class:`PiezoStackConfig`) on its rig; a
    :class:`~hysteresis_ocp.plant.base.Plant`. Parameters as :class:`Plant`'s."""

    outputs = OUTPUTS
    drive_output = "V_drive"
    drive_name, drive_unit = "voltage", "V"
    rating_key = "stack.voltage_rating_V_rms"
    units = {"V_dac": "V_dac_V", "V_amp": "V_amp_V", "V_drive": "V_drive_V",
             "H": "E_V_per_m", "M": "M_V_per_m", "y": "y_m", "y_meas": "y_meas_m",
             "i_meas": "i_meas_A", "charge_residual": "charge_residual_V_per_m"}
    residual_output = "charge_residual"
    residual_reported = CHARGE_RESIDUAL_REPORTED
    residual_limit = CHARGE_RESIDUAL_LIMIT
    balance_label = "the stack's charge balance"
    field_scale = 1e5            # V/m
    field_unit = "V/m"
    window_key = "material.grid.field_window_V_per_m"
    protocol_label = "the poling protocol (protocol.poling)"
    fittable = FITTABLE

    def __init__(self, cfg: PiezoStackConfig, quantize: bool = True, compiled: bool = True,
                 active_set: bool = True):
        super().__init__(cfg, quantize, compiled, active_set)
        st, g = cfg.stack, cfg.geometry
        self.hem, self.x0 = _hem_and_initial_fractions(cfg)
        self.t_layer, self.V_bias = st.layer_thickness_m, st.bias_voltage_V
        self.R_out = cfg.electrical.output_resistance_ohm
        self.charge_gain = st.n_layers * g.area_m2 * EPS0          # q per V/m of E + M
        self.balance = CoilModel(CoilParameters(1 / self.t_layer, self.V_bias / self.t_layer,
                                                1.0, self.R_out * self.charge_gain),
                                 self.hem.kernel.eta)
        self.Q = electrostriction_Q(cfg)
        self.P_r = cfg.material.remanent_polarization_C_per_m2
        self.blocked_force_per_strain = cfg.mechanics.youngs_modulus_Pa * g.area_m2   # N
        self._build_chain(lumped_state_space(lumped_mechanics(cfg)))

    # --- the stack's laws -------------------------------------------------------------
    def field_of_drive(self, drive):
        """E = (d + V_bias) / t, V/m, for a stack voltage d about the bias (V)."""
        return self.balance.field(drive)

    def polarization(self, M):
        """P = eps0 M, C/m^2."""
        return EPS0 * M

    def strain(self, M):
        """S = Q (P^2 - P_r^2) (electrostriction), dimensionless: from the remanent state
        (the datasheet's zero of stroke, where the sensor is zeroed)."""
        P = self.polarization(M)
        return self.Q * (P * P - self.P_r ** 2)

    def force_of(self, M):
        """The blocked force Y A S on the lumped structure, N."""
        return self.blocked_force_per_strain * self.strain(M)

    def charge(self, s):
        """The stack's charge q = lambda / R, C."""
        return s[self.layout.lam] / self.R_out

    def measured_current(self, s):
        """What the current monitor sees: the amplifier's output current (v_amp - d) / R
        at a state, A."""
        L = self.layout
        return (s[L.v_amp] - s[L.drive]) / self.R_out

    @property
    def small_signal_capacitance(self) -> float:
        """N A eps0 (1 + 1/eta) / t = N A eps0 eps_r / t: the capacitance without
        switching, F."""
        return self.charge_gain * (1 + 1 / self.hem.kernel.eta) / self.t_layer

    # --- the interface ----------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        """The stack at rest at 0 V (E = 0), its fractions virgin or factory-poled
        (``stack.factory_poling_field_V_per_m``) and settled there."""
        L = self.layout
        M = float(self.hem.magnetization_function(self.x0, 0.0))
        s = np.zeros(L.size)
        s[L.drive] = s[L.v_amp] = -self.V_bias
        s[L.lam], s[L.M], s[L.x] = self.balance.flux(0.0, M), M, self.x0
        s[L.z] = static_state(self.mech) * float(self.force_of(M))
        return s

    @property
    def drive_rating(self) -> float:
        """The stack voltage's rms rating about the bias, V."""
        return self.cfg.stack.voltage_rating_V_rms

    @property
    def field_window(self):
        return self.cfg.material.grid.field_window_V_per_m

    def protocol_voltage(self) -> np.ndarray:
        return poling_voltage(self.cfg, self.dt)


    def sample_outputs(self, s, u_held, residual, noise):
        L = self.layout
        return ca.vertcat(u_held, s[L.v_amp] + self.V_bias, s[L.drive],
                          self.field_of_drive(s[L.drive]), s[L.M], self.displacement(s),
                          *self._measured(s, noise), residual)

    def outputs_at(self, s: np.ndarray) -> dict:
        L = self.layout
        y_meas, i_meas = self._measured(ca.DM(s), [0.0, 0.0])
        return {"V_dac": 0.0, "V_amp": float(s[L.v_amp]) + self.V_bias,
                "V_drive": float(s[L.drive]), "H": float(self.field_of_drive(s[L.drive])),
                "M": float(s[L.M]), "y": float((self.C_y @ s[L.z]).item()),
                "y_meas": float(y_meas), "i_meas": float(i_meas), "charge_residual": 0.0}

    def amplitude_bound(self, C_out: np.ndarray, drive_peak: float) -> float:
        """As the magnetostrictive actuator's: the force Y A Q P^2 stays between its values
        at the model's extreme polarizations (every kernel up at the largest field, down
        at the smallest; the parabola's vertex P = 0 if between), times the L1 norm of
        the structure's impulse response."""
        E = np.array([float(self.field_of_drive(-drive_peak)),
                      float(self.field_of_drive(drive_peak))])
        if self.field_window is not None:
            E = np.clip(E, *self.field_window)
        M_lo = float(self.hem.magnetization_function(np.zeros(self.hem.n), E.min()))
        M_hi = float(self.hem.magnetization_function(np.ones(self.hem.n), E.max()))
        F = [float(self.force_of(m)) for m in (M_lo, M_hi)] + ([0.0] if M_lo < 0 < M_hi else [])
        return float(impulse_l1_bound(self.mech, C_out) * (max(F) - min(F)))



def material_of(cfg: PiezoStackConfig):
    """The config's ferroelectric (``hem.MaterialParameters``)."""
    m = cfg.material
    try:
        return from_ferroelectric(
            coercive_field_V_per_m=m.coercive_field_V_per_m,
            remanent_polarization_C_per_m2=m.remanent_polarization_C_per_m2,
            saturation_polarization_C_per_m2=m.saturation_polarization_C_per_m2,
            relative_permittivity=m.relative_permittivity, switching_time_s=m.switching_time_s,
            coercive_spread=m.coercive_spread, thermal_width_V_per_m=m.thermal_width_V_per_m,
            thermal_average=m.thermal_average, mode=m.kernel)
    except ValueError as exc:
        raise ConfigError(f"material: {exc}") from None


def _hem_and_initial_fractions(cfg: PiezoStackConfig):
    """The HEM (restricted to the field window, if any) and the fractions at rest at
    E = 0: virgin, or after the factory poling field; shared within the process
    (``base.shared_hem``)."""
    poled = cfg.stack.factory_poling_field_V_per_m

    def build():
        grid = cfg.material.grid
        hem = material_of(cfg).hem(grid.n_coercive, grid.n_interaction)
        x = hem.relaxed_state(0.0, None if poled is None else hem.relaxed_state(poled))
        return restrict_to_window(hem, x, grid.field_window_V_per_m,
                                  grid.window_margin_widths, PiezoStack.window_key)
    return shared_hem(["piezo_stack", cfg.material.model_dump(), poled], build)


register_plant("piezo_stack", PiezoStack, PiezoStackConfig)
