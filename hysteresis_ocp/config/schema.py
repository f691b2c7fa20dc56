"""The actuator-and-rig configuration: every physical parameter, its unit and meaning.

SI units throughout; a key whose number could be misread carries its unit in its name.
Sources of the default values are in ``docs/model.md``. Models are frozen and reject
unknown keys, so a typo is an error and not a silently ignored setting.
"""
from __future__ import annotations

from typing import Annotated, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, model_validator

Pos = Annotated[float, Field(gt=0)]
# the protocol is simulated before every run (the paper's half cycle: 5000 samples)
MAX_PROTOCOL_SAMPLES = 1_000_000
NonNeg = Annotated[float, Field(ge=0)]


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


# --- constitutive law ------------------------------------------------------------------
class LogNormalDensity(Section):
    type: Literal["lognormal"]
    median_A_per_m: Pos = Field(description="median coercive field, A/m")
    sigma: Pos = Field(description="shape (standard deviation of log Hc), dimensionless")
    span_std: Pos = Field(4.0, description="grid half-width in standard deviations")


class NormalDensity(Section):
    type: Literal["normal"]
    mean_A_per_m: float = Field(0.0, description="mean interaction field, A/m")
    std_A_per_m: Pos = Field(description="standard deviation of interaction field, A/m")
    span_std: Pos = Field(4.0, description="grid half-width in standard deviations")


class TabulatedDensity(Section):
    type: Literal["tabulated"]
    points_A_per_m: list[float] = Field(min_length=2, description="increasing field points, A/m")
    values: list[NonNeg] = Field(min_length=2, description="density at the points (any scale)")

    @model_validator(mode="after")
    def _check(self):
        if len(self.points_A_per_m) != len(self.values):
            raise ValueError("points_A_per_m and values must have the same length")
        if any(b <= a for a, b in zip(self.points_A_per_m, self.points_A_per_m[1:])):
            raise ValueError("points_A_per_m must be strictly increasing")
        if sum(self.values) <= 0:
            raise ValueError("values must not all be zero")
        return self


Density = Annotated[Union[LogNormalDensity, NormalDensity, TabulatedDensity],
                    Field(discriminator="type")]


class Grid(Section):
    n_coercive: int = Field(ge=1, le=400, description="quadrature points in Hc")
    n_interaction: int = Field(ge=1, le=400, description="quadrature points in HI")
    field_window_A_per_m: Optional[Annotated[list[float], Field(min_length=2, max_length=2)]] = Field(
        None, description="[low, high] applied field (bias included) the actuator stays in; "
        "kernels that cannot switch there are frozen out of the state. A run that leaves "
        "the window is an error. null: every kernel is a state")
    window_margin_widths: Pos = Field(6.0, description="kernels within this many switching "
                                      "widths of the window stay states")

    @model_validator(mode="after")
    def _window(self):
        w = self.field_window_A_per_m
        if w is not None and not w[0] < w[1]:
            raise ValueError("field_window_A_per_m must be [low, high] with low < high")
        return self


class Material(Section):
    """Homogenized energy model (Table 1 and the densities)."""

    chi_m: Pos = Field(description="reversible susceptibility 1/eta, dimensionless")
    M_R_A_per_m: Pos = Field(description="local remanent magnetization, A/m")
    gamma_m_s2_per_kg: Pos = Field(description="V/(kT) in SI units, m s^2/kg")
    tau_s: Pos = Field(description="relaxation time, s")
    smoothing_width_A_per_m: Optional[Pos] = Field(
        None, description="design smoothing: kernel switching width sqrt(2 eta/gamma) in "
        "A/m (Table 1 gives 0.063 A/m); tau is scaled with gamma so the switching "
        "likelihood at the coercive field keeps its Table 1 value. null: the Table 1 kernel")
    kernel: Literal["rate_dependent", "rate_independent", "reversible"] = Field(
        "rate_dependent", description="rate_independent: relays (gamma -> inf); "
        "reversible: hysteresis off, M = chi_m H + const")
    thermal_average: bool = Field(True, description="Boltzmann well averages (7)")
    coercive: Density
    interaction: Density
    grid: Grid


# --- actuator ----------------------------------------------------------------------------
class Geometry(Section):
    length_m: Pos = Field(description="rod length l, m")
    area_m2: Pos = Field(description="rod cross-section A, m^2")


class Coil(Section):
    turns_per_m: Pos = Field(description="N/l: field per coil current, (A/m)/A")
    resistance_ohm: Pos = Field(description="series resistance of coil and leads, ohm")
    bias_field_A_per_m: float = Field(description="permanent-magnet bias field, A/m")
    current_rating_A_rms: Pos = Field(description="coil rating, A rms")


class Force(Section):
    a1_N_per_A_m: float = Field(description="piezomagnetic coefficient a1, N/(A m)")
    a2_N_m2_per_A2: float = Field(0.0, description="magnetostrictive coefficient a2, N m^2/A^2")
    M_ref_A_per_m: float = Field(description="reference (bias) magnetization M^r in (11), A/m")


class Lumped(Section):
    """Lumped structure (14)-(16): the rod and its load as one mass-spring-damper."""

    stiffness_N_per_m: Pos = Field(description="k in (14), rod and load in series, N/m")
    mass_kg: Pos = Field(description="m in (14), the moving mass, kg")
    damping_N_s_per_m: NonNeg = Field(description="c in (14), N s/m")


class Rod(Section):
    """Distributed rod (10)-(13), linear finite elements, fixed at x = 0, load at x = l."""

    youngs_modulus_Pa: Pos = Field(description="E of the rod at its bias and preload, Pa")
    density_kg_per_m3: Pos = Field(description="rho of the rod, kg/m^3")
    damping_Pa_s: NonNeg = Field(description="Kelvin-Voigt coefficient c_D in (11), Pa s")
    tip_stiffness_N_per_m: NonNeg = Field(description="k_L in (13)")
    tip_damping_N_s_per_m: NonNeg = Field(description="c_L in (13)")
    tip_mass_kg: NonNeg = Field(description="m_L in (13)")
    n_elements: int = Field(ge=1, le=200, description="linear finite elements along the rod")
    modes: Optional[int] = Field(
        None, ge=1, description="keep the rod's lowest `modes` vibration modes and its static "
        "shape under a tip force (a Galerkin reduction, exact at 0 Hz); null: all "
        "2 n_elements finite-element states")

    @model_validator(mode="after")
    def _check_modes(self):
        if self.modes is not None and self.modes >= self.n_elements:
            raise ValueError(f"modes must be below n_elements ({self.n_elements}), "
                             f"not {self.modes}; null keeps the full rod")
        return self


class Structure(Section):
    model: Literal["lumped", "rod"]
    lumped: Optional[Lumped] = None
    rod: Optional[Rod] = None

    @model_validator(mode="after")
    def _selected_present(self):
        if getattr(self, self.model) is None:
            raise ValueError(f"model is '{self.model}' but section '{self.model}' is missing")
        return self


# --- rig -------------------------------------------------------------------------------
class Converter(Section):
    bits: int = Field(ge=1, le=32)
    range_V: Pos = Field(description="full scale is -range_V .. +range_V")


class Filter(Section):
    gain_V_per_V: Pos
    bandwidth_Hz: Pos = Field(description="first-order low-pass corner, Hz")


class CurrentMonitor(Section):
    A_per_V: Pos = Field(description="amperes per monitor volt")


class Probe(Section):
    m_per_V: Pos = Field(description="displacement per probe volt, m/V")
    bandwidth_Hz: Pos


class Noise(Section):
    displacement_V_rms: NonNeg = Field(0.0, description="at the ADC input, V rms")
    current_V_rms: NonNeg = Field(0.0, description="at the ADC input, V rms")
    seed: int = Field(0, ge=0, description="seed of the noise generator")


class Rig(Section):
    sample_rate_Hz: Pos
    dac: Converter
    amplifier: Filter
    current_monitor: CurrentMonitor
    probe: Probe
    signal_amplifier: Filter
    adc: Converter
    noise: Noise = Noise()


class Magnetization(Section):
    frequency_Hz: Pos
    amplitude_V: float = Field(description="DAC volts")
    cycles: Pos = Field(description="number of sine cycles (0.5: a half cycle)")


class Protocol(Section):
    """Section 5: a magnetization half cycle before the drive, then remnant subtraction."""

    magnetization: Optional[Magnetization]
    subtract_remnant: bool = True


class Numerics(Section):
    """How the plant is integrated (not physics: results must converge in these)."""

    substeps: int = Field(2, ge=1, le=64, description="plant steps per rig sample "
                          "(the DAC holds its value over all of them)")
    coil_newton_iterations: int = Field(30, ge=1, le=100, description="safeguarded Newton "
                                        "iterations of the implicit coil/HEM solve per step")


class Weights(Section):
    """Cost (27)-(28), discretized: J = 1/2 sum_k dt (Q e_k^2 + R u_k^2) + 1/2 P e_N^2."""

    Q_per_m2_s: Pos = Field(1e12, description="tracking weight, 1/(m^2 s); > 0: with none, nothing is tracked")
    R_per_V2_s: NonNeg = Field(1e-6, description="input weight, 1/(V^2 s) (DAC volts)")
    P_per_m2: NonNeg = Field(0.0, description="terminal weight, 1/m^2")
    Rd_per_V2_s: NonNeg = Field(0.0, description="weight on the DAC input's change "
                                "between samples, 1/(V^2 s): sum_k dt Rd (u_k - u_k-1)^2")


class Reference(Section):
    amplitude_m: Pos = Field(30e-6, description="sine amplitude of the reference, m")
    periods: Pos = Field(4.25, description="horizon in reference periods")
    lead_in_s: NonNeg = Field(5e-4, description="the drive starts this long before the "
                              "reference, untracked, s (rounded to samples); a sine "
                              "starts at full slope, which no bounded input follows from rest")


class Ipopt(Section):
    max_iter: int = Field(200, ge=1)
    tol: Pos = 1e-8
    print_level: int = Field(0, ge=0, le=12)
    mu_strategy: Literal["monotone", "adaptive"] = Field(
        "adaptive", description="barrier parameter update: adaptive (default; up to 2.4x "
        "fewer iterations on the paper's cases, docs/ocp.md) or IPOPT's monotone")
    options: dict[str, Union[int, float, str]] = Field(
        default_factory=dict, description="further IPOPT options, passed as they are")

    @model_validator(mode="after")
    def _no_shadowed_options(self):
        # these have their own keys; in `options` they would be overwritten or fight them
        own = sorted(set(self.options) & {"max_iter", "tol", "print_level", "mu_strategy"})
        if own:
            raise ValueError(f"options.{own[0]}: set ocp.ipopt.{own[0]} instead (it has its "
                             "own key)")
        return self


class OCP(Section):
    """The offline optimal tracking problem (Section 4.2)."""

    input: Literal["voltage", "field"] = Field(
        "voltage", description="optimize the DAC voltage with the coil in the model "
        "(default), or the field (the paper's route) and reconstruct the voltage by (32)")
    output: Literal["displacement", "measurement"] = Field(
        "displacement", description="tracked output: the rod's true displacement, or the "
        "displacement the sensor chain reports (probe and signal amplifier lag it)")
    reference: Reference = Reference()
    weights: Weights = Weights()
    current_peak_A: Optional[Pos] = Field(None, description="bound on |i|; default "
                                          "sqrt(2) times the coil rating")
    rms_current_bound: bool = Field(True, description="keep the current's rms over the "
                                    "horizon within the coil rating")
    continuation_widths_A_per_m: list[Pos] = Field(
        [], description="wider design-kernel switching widths solved first, each "
        "warm-starting the next, before the config's own width (for kernels sharper than "
        "a cold start can take; the 1 kA/m default needs none)")
    acceptable_error_percent: Pos = Field(
        1.0, description="a converged solve whose predicted percent RMS error (35) is above "
        "this did not achieve the reference (beyond the actuator's stroke or bandwidth "
        "within the bounds): reported as failed")
    hessian: Literal["gauss-newton", "exact"] = Field(
        "gauss-newton", description="Hessian of the Lagrangian given to IPOPT: the cost's "
        "and the rms bound's only (Gauss-Newton, default: positive semidefinite, 1.4-4x fewer "
        "iterations on the paper's cases, docs/ocp.md), or with the dynamics' curvature")
    gauss_newton_max_iter: int = Field(
        20, ge=1, description="a Gauss-Newton solve not converged after this many "
        "iterations goes on from there with the exact Hessian (up to ocp.ipopt.max_iter "
        "more): Gauss-Newton crawls when the residual is large, as for a reference beyond "
        "the actuator's reach")
    window_samples: Optional[int] = Field(
        None, ge=10, description="solve a horizon longer than window_samples + "
        "window_overlap_samples in overlapping windows that keep this many samples each "
        "(time linear in the horizon, close to but not the full-horizon optimum; "
        "docs/ocp.md, 'Long horizons'; e.g. 100); voltage input without continuation only, "
        "the others solve one NLP; null (default): one NLP over the whole horizon")
    method: Literal["condensed", "full"] = Field(
        "condensed", description="transcription of the direct method: 'condensed' keeps the "
        "HEM's moment fractions out of the NLP (functions of the field history, their "
        "derivatives chained in closed form; docs/ocp.md, 'Methods'), 'full' keeps every "
        "fraction as a shooting state")
    condensing_block_samples: Optional[int] = Field(
        50, ge=1, le=100000, description="condensed method: the fractions become NLP "
        "variables again every this many samples, so that the dense coupling blocks stay "
        "this wide and the time grows linearly with the horizon (docs/ocp.md, 'Methods'); "
        "null: one block over the whole horizon")
    window_overlap_samples: int = Field(50, ge=0, description="samples each window "
                                        "optimizes beyond the ones it keeps (50 = 5 ms: "
                                        "cost within 0.6 % of the full solve at 1 kHz, "
                                        "docs/ocp.md)")
    ipopt: Ipopt = Ipopt()


class PI(Section):
    """PI law (26), D(s) = K_P + K_I / s, on the measured displacement in ppm of the rod
    length (1 ppm of the 0.1 m rod = 0.1 um). Defaults: the paper's gains (Section 4.1)."""

    K_P_V_per_ppm: Pos = Field(2e-2, description="proportional gain, DAC volts per ppm")
    integral_time_s: Pos = Field(30.0, description="K_P / K_I, s (the paper's 30 s)")


class Control(Section):
    """Feedback on the rig (Section 4): the PI controller and the perturbation loop (33)."""

    pi: PI = PI()


class ActuatorConfig(Section):
    """A complete actuator and test rig: the design model or the plant."""

    name: str
    description: str = ""
    material: Material
    geometry: Geometry
    coil: Coil
    force: Force
    structure: Structure
    rig: Rig
    protocol: Protocol
    numerics: Numerics = Numerics()
    ocp: OCP = OCP()
    control: Control = Control()
    initial_state: Literal["virgin", "positive", "negative"] = Field(
        "virgin", description="moment fractions before the protocol: virgin (1/2) or "
        "saturated, each then settled in the bias field")

    @model_validator(mode="after")
    def _protocol_within_the_rig(self):
        m = self.protocol.magnetization
        if m is None:
            return self
        full = self.rig.dac.range_V
        if not abs(m.amplitude_V) <= full:
            raise ValueError(f"protocol.magnetization.amplitude_V: {m.amplitude_V:g} V is "
                             f"beyond the DAC range +-{full:g} V (rig.dac.range_V)")
        n = m.cycles / m.frequency_Hz * self.rig.sample_rate_Hz
        if not n <= MAX_PROTOCOL_SAMPLES:
            raise ValueError(f"protocol.magnetization: cycles / frequency_Hz is {n:.3g} samples "
                             f"at rig.sample_rate_Hz; at most {MAX_PROTOCOL_SAMPLES}")
        return self
