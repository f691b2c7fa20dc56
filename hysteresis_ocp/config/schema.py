"""The actuator-and-rig configuration: every physical parameter, its unit and meaning.

SI units throughout; a key whose number could be misread carries its unit in its name.
Sources of the default values are in ``docs/model.md``. Models are frozen and reject
unknown keys, so a typo is an error and not a silently ignored setting.
"""
from __future__ import annotations

from typing import Annotated, ClassVar, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .ipopt_options import refused_ipopt_option

Pos = Annotated[float, Field(gt=0)]
# the protocol is simulated before every run (the paper's half cycle: 5000 samples)
MAX_PROTOCOL_SAMPLES = 1_000_000

# Physical ranges. Each bound lies beyond what any material, actuator or rig has, so a
# value outside is a slip (a wrong unit, a lost exponent) and not a design: refused
# before the model's quantities overflow into nonsense. The reason is in each Field.
# Fields, A/m: 1e7 A/m (mu0 H = 12.6 T) is beyond permanent magnets' fields and the
# largest coercive fields known (rare-earth magnets, about 3e6 A/m).
MAX_FIELD = 1e7
# Magnetizations, A/m: above FeCo's 1.95e6 A/m, the largest saturation of any bulk material.
MAX_MAGNETIZATION = 3e6
# each quadrature point is a moment fraction integrated every plant step; 1e4 admits
# experiments/quadrature_convergence.py's 48 x 192 reference grid, four times the rig's
# 24 x 96
MAX_KERNELS = 10_000


def bounded(low: float, high: float, why: str, *, low_open: bool = False, **kw):
    """A Field from ``low`` (excluded if ``low_open``) to ``high``, ``why`` in its description."""
    lo = {"gt": low} if low_open else {"ge": low}
    return Field(**lo, le=high, description=why, **kw)


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


# --- constitutive law ------------------------------------------------------------------
class LogNormalDensity(Section):
    type: Literal["lognormal"]
    median_A_per_m: float = bounded(0, MAX_FIELD, "median coercive field, A/m; at most "
                                    "1e7 A/m, beyond the coercive field of any magnet",
                                    low_open=True)
    sigma: float = bounded(0, 5, "shape (standard deviation of log Hc), dimensionless; 4 "
                           "std of 5 span Hc over e^+-20, wider than any measured "
                           "distribution", low_open=True)
    span_std: float = bounded(1, 10, "grid half-width in standard deviations; within 1 std "
                              "a third of the density is lost, beyond 10 the tails hold "
                              "about 1e-23 of it", default=4.0)


class NormalDensity(Section):
    type: Literal["normal"]
    mean_A_per_m: float = bounded(-MAX_FIELD, MAX_FIELD, "mean interaction field, A/m; "
                                  "within +-1e7 A/m, beyond any magnet's field", default=0.0)
    std_A_per_m: float = bounded(0, MAX_FIELD, "standard deviation of interaction field, "
                                 "A/m; at most 1e7 A/m, beyond any magnet's field",
                                 low_open=True)
    span_std: float = bounded(1, 10, "grid half-width in standard deviations; within 1 std "
                              "a third of the density is lost, beyond 10 the tails hold "
                              "about 1e-23 of it", default=4.0)


class TabulatedDensity(Section):
    type: Literal["tabulated"]
    points_A_per_m: list[Annotated[float, Field(ge=-MAX_FIELD, le=MAX_FIELD)]] = Field(
        min_length=2, max_length=MAX_KERNELS, description="increasing field points, A/m, "
        "within +-1e7 A/m (beyond any magnet's field); at most as many as the grid's kernels")
    values: list[Annotated[float, Field(ge=0, le=1e100)]] = Field(
        min_length=2, max_length=MAX_KERNELS, description="density at the points (any "
        "scale: only ratios matter; at most 1e100 so that their sum stays finite)")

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


def field_window_type(bound: float):
    """A quadrature grid's field window: null, or [low, high] within +-``bound``."""
    return Optional[Annotated[list[Annotated[float, Field(ge=-bound, le=bound)]],
                              Field(min_length=2, max_length=2)]]


class QuadratureGrid(Section):
    """The HEM's quadrature grid in the coercive and interaction fields; a subclass adds
    its field window under the key ``window_key`` (with the field's unit)."""

    window_key: ClassVar[str]
    n_coercive: int = Field(ge=1, le=400, description="quadrature points in the coercive "
                            "field; with n_interaction at most 1e4 kernels (MAX_KERNELS)")
    n_interaction: int = Field(ge=1, le=400, description="quadrature points in the "
                               "interaction field")

    @model_validator(mode="after")
    def _window(self):
        w = getattr(self, self.window_key)
        if w is not None and not w[0] < w[1]:
            raise ValueError(f"{self.window_key} must be [low, high] with low < high")
        n = self.n_coercive * self.n_interaction
        if n > MAX_KERNELS:
            raise ValueError(f"n_coercive x n_interaction is {n} kernels; at most "
                             f"{MAX_KERNELS} (each is a state integrated at every plant step)")
        return self


class Grid(QuadratureGrid):
    window_key: ClassVar[str] = "field_window_A_per_m"
    field_window_A_per_m: field_window_type(MAX_FIELD) = Field(
        None, description="[low, high] applied field (bias included) the actuator stays in, "
        "within +-1e7 A/m (beyond any magnet's field); kernels that cannot switch there are "
        "frozen out of the state. A run that leaves the window is an error. null: every "
        "kernel is a state")
    window_margin_widths: float = bounded(0, 1000, "kernels within this many switching "
                                          "widths of the window stay states; at most 1000 "
                                          "(1000 of the design's 1 kA/m widths is 1e6 A/m, "
                                          "wider than the fields an actuator sees)",
                                          low_open=True, default=6.0)


class Material(Section):
    """Homogenized energy model (Table 1 and the densities)."""

    chi_m: float = bounded(1e-6, 1e6, "reversible susceptibility 1/eta, dimensionless; "
                           "from a weak paramagnet (1e-6) to the permeability of the "
                           "softest magnetic alloys (1e6)")
    M_R_A_per_m: float = bounded(0, MAX_MAGNETIZATION, "local remanent magnetization, A/m; "
                                 "at most 3e6 A/m, above the largest saturation of any bulk "
                                 "material (FeCo, 1.95e6 A/m)", low_open=True)
    gamma_m_s2_per_kg: float = bounded(1e-8, 1e14, "V/(kT) in SI units, m s^2/kg: a "
                                       "switching volume V from (1 nm)^3 to (1 mm)^3 at "
                                       "1 to 1500 K")
    tau_s: float = bounded(1e-15, 1e3, "relaxation time, s: from below an atomic "
                           "attempt time (about 1e-13 s) to the slowest magnetic after-effects")
    smoothing_width_A_per_m: Optional[float] = bounded(
        1e-6, MAX_FIELD, "design smoothing: kernel switching width sqrt(2 eta/gamma) in "
        "A/m (Table 1 gives 0.063 A/m); tau is scaled with gamma so the switching "
        "likelihood at the coercive field keeps its Table 1 value; from 1e-6 A/m, sharper "
        "than any measured kernel, to 1e7 A/m, beyond any coercive field. null: the "
        "Table 1 kernel", default=None)
    kernel: Literal["rate_dependent", "rate_independent", "reversible"] = Field(
        "rate_dependent", description="rate_independent: relays (gamma -> inf); "
        "reversible: hysteresis off, M = chi_m H + const")
    thermal_average: bool = Field(True, description="Boltzmann well averages (7)")
    coercive: Density
    interaction: Density
    grid: Grid


# --- actuator ----------------------------------------------------------------------------
class Geometry(Section):
    length_m: float = bounded(1e-6, 10, "rod length l, m; from a 1 um film to 10 m, "
                              "longer than any actuator rod")
    area_m2: float = bounded(1e-12, 1, "rod cross-section A, m^2; from a 1 um square to "
                             "1 m^2, more than any actuator's")


class Coil(Section):
    turns_per_m: float = bounded(1, 1e7, "N/l: field per coil current, (A/m)/A; at 1e7 "
                                 "one ampere makes 12.6 T, beyond any actuator coil")
    resistance_ohm: float = bounded(1e-6, 1e6, "series resistance of coil and leads, ohm; "
                                    "from the micro-ohms of thick copper leads to a megohm, "
                                    "which no drive coil has")
    bias_field_A_per_m: float = bounded(-MAX_FIELD, MAX_FIELD, "permanent-magnet bias "
                                        "field, A/m; within +-1e7 A/m, beyond any magnet's")
    current_rating_A_rms: float = bounded(0, 1e4, "coil rating, A rms; at most 10 kA, "
                                          "beyond any actuator coil", low_open=True)


class Force(Section):
    a1_N_per_A_m: float = bounded(-1e4, 1e4, "piezomagnetic coefficient a1, N/(A m); a1 M "
                                  "is the magnetoelastic stress: 1e4 times the largest "
                                  "magnetization (3e6 A/m) is 30 GPa, a strain of 1 in "
                                  "Terfenol-D, whose blocked stress is about 50 MPa")
    a2_N_m2_per_A2: float = bounded(-1e-2, 1e-2, "magnetostrictive coefficient a2, "
                                    "N m^2/A^2; 1e-2 times the square of the largest "
                                    "magnetization (3e6 A/m) is a stress of 90 GPa, beyond "
                                    "any material's", default=0.0)
    M_ref_A_per_m: float = bounded(-MAX_MAGNETIZATION, MAX_MAGNETIZATION, "reference (bias) "
                                   "magnetization M^r in (11), A/m; within +-3e6 A/m, the "
                                   "largest saturation of any material")


class Lumped(Section):
    """Lumped structure (14)-(16): the rod and its load as one mass-spring-damper."""

    stiffness_N_per_m: float = bounded(1e-3, 1e12, "k in (14), rod and load in series, "
                                       "N/m; up to 1e12 N/m, a 1 m^2 steel block 0.2 m long")
    mass_kg: float = bounded(1e-9, 1e4, "m in (14), the moving mass, kg; from 1 ug to 10 t")
    damping_N_s_per_m: float = bounded(0, 1e9, "c in (14), N s/m; c/k is a time constant, "
                                       "and 1e9 N s/m on the stiffest allowed structure is "
                                       "1 ms: overdamped above 160 Hz, beyond any "
                                       "structure's damping")


class Rod(Section):
    """Distributed rod (10)-(13), linear finite elements, fixed at x = 0, load at x = l."""

    youngs_modulus_Pa: float = bounded(1e6, 1.2e12, "E of the rod at its bias and preload, "
                                       "Pa; from rubber (1e6 Pa) to diamond (1.2e12 Pa)")
    density_kg_per_m3: float = bounded(10, 3e4, "rho of the rod, kg/m^3; from aerogels to "
                                       "above osmium (22.6e3 kg/m^3)")
    damping_Pa_s: float = bounded(0, 1e9, "Kelvin-Voigt coefficient c_D in (11), Pa s; c_D/E "
                                  "is a relaxation time, and 1e9 Pa s on the stiffest rod "
                                  "(diamond) is 0.8 ms: overdamped above 200 Hz, beyond any "
                                  "material's internal friction")
    tip_stiffness_N_per_m: float = bounded(0, 1e12, "k_L in (13), N/m; up to 1e12 N/m, a 1 "
                                           "m^2 steel block 0.2 m long")
    tip_damping_N_s_per_m: float = bounded(0, 1e9, "c_L in (13), N s/m; as the lumped damping")
    tip_mass_kg: float = bounded(0, 1e4, "m_L in (13), kg; up to 10 t")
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
    bits: int = Field(ge=1, le=32, description="resolution; 32 bits, beyond any converter")
    range_V: float = bounded(0, 1e3, "full scale is -range_V .. +range_V; converters span "
                             "volts to tens of volts, 1 kV none", low_open=True)


class Filter(Section):
    gain_V_per_V: float = bounded(1e-6, 1e6, "gain, V/V; within +-120 dB, the range of "
                                  "instrument and power amplifiers")
    bandwidth_Hz: float = bounded(1e-3, 1e9, "first-order low-pass corner, Hz; from 1 mHz "
                                  "to 1 GHz, the range of analog electronics")


class CurrentMonitor(Section):
    A_per_V: float = bounded(1e-6, 1e6, "amperes per monitor volt; from a uA/V shunt "
                             "amplifier to a MA/V (kA at mV) current transformer")


class Probe(Section):
    m_per_V: float = bounded(1e-12, 1, "displacement per probe volt, m/V; from a pm/V "
                             "capacitive probe to 1 m/V, coarser than any")
    bandwidth_Hz: float = bounded(1e-3, 1e9, "probe bandwidth, Hz; from 1 mHz to 1 GHz, the "
                                  "range of analog electronics")


class Noise(Section):
    displacement_V_rms: float = bounded(0, 1e3, "at the ADC input, V rms; at most 1 kV, "
                                        "beyond any converter's full scale", default=0.0)
    current_V_rms: float = bounded(0, 1e3, "at the ADC input, V rms; at most 1 kV, beyond "
                                   "any converter's full scale", default=0.0)
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of the noise generator "
                      "(a 63-bit integer)")


class Rig(Section):
    sample_rate_Hz: float = bounded(1, 1e7, "controller rate, Hz; from 1 Hz to 10 MHz, the "
                                    "range of real-time control boards (the DS1104: 10 kHz)")
    dac: Converter
    amplifier: Filter
    current_monitor: CurrentMonitor
    probe: Probe
    signal_amplifier: Filter
    adc: Converter
    noise: Noise = Noise()


class Magnetization(Section):
    frequency_Hz: Pos = Field(description="sine frequency, Hz; below the rig's Nyquist "
                              "frequency, and long enough at most 1e6 samples")
    amplitude_V: float = Field(description="DAC volts, within the DAC range")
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

    # weights are choices, not physics: bounded where the cost's terms stay in floating-
    # point range (the errors are at most the 10 m rod length, the inputs 1 kV)
    Q_per_m2_s: float = bounded(0, 1e30, "tracking weight, 1/(m^2 s); > 0: with none, "
                                "nothing is tracked; at most 1e30", low_open=True, default=1e12)
    R_per_V2_s: float = bounded(0, 1e30, "input weight, 1/(V^2 s) (DAC volts); at most 1e30",
                                default=1e-6)
    P_per_m2: float = bounded(0, 1e30, "terminal weight, 1/m^2; at most 1e30", default=0.0)
    Rd_per_V2_s: float = bounded(0, 1e30, "weight on the DAC input's change between "
                                 "samples, 1/(V^2 s): sum_k dt Rd (u_k - u_k-1)^2; at most 1e30",
                                 default=0.0)


class Reference(Section):
    amplitude_m: Pos = Field(30e-6, description="sine amplitude of the reference, m; at "
                             "most geometry.length_m (a strain of 1, which no solid takes)")
    periods: Pos = Field(4.25, description="horizon in reference periods")
    lead_in_s: float = bounded(0, 1, "the drive starts this long before the reference, "
                               "untracked, s (rounded to samples); a sine starts at full "
                               "slope, which no bounded input follows from rest; the drive "
                               "needs milliseconds, 1 s is 10^4 rig samples", default=5e-4)


OWN_KEYS = frozenset({"max_iter", "tol", "print_level", "mu_strategy"})


class Ipopt(Section):
    max_iter: int = Field(200, ge=1, le=100_000)
    tol: float = bounded(0, 1, "IPOPT's convergence tolerance (scaled)", low_open=True,
                         default=1e-8)
    print_level: int = Field(0, ge=0, le=12)
    mu_strategy: Literal["monotone", "adaptive"] = Field(
        "adaptive", description="barrier parameter update: adaptive (default; up to 2.4x "
        "fewer iterations on the paper's cases, docs/ocp.md) or IPOPT's monotone")
    options: dict[str, Union[int, float, str]] = Field(
        default_factory=dict, description="further IPOPT options, passed as they are; only "
        "those that cannot touch the file system (IPOPT_OPTIONS)")

    @model_validator(mode="after")
    def _no_shadowed_options(self):
        # these have their own keys; in `options` they would be overwritten or fight them
        own = sorted(set(self.options) & OWN_KEYS)
        if own:
            raise ValueError(f"options.{own[0]}: set ocp.ipopt.{own[0]} instead (it has its "
                             "own key)")
        return self

    @field_validator("options")
    @classmethod
    def _whitelisted(cls, options):
        for key, value in options.items():
            refusal = None if key in OWN_KEYS else refused_ipopt_option(key, value)
            if refusal:
                raise ValueError(refusal)
        return options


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
    current_peak_A: Optional[float] = bounded(0, 1e4, "bound on |i|, A; default sqrt(2) "
                                              "times the coil rating; at most 10 kA, beyond "
                                              "any actuator coil", low_open=True, default=None)
    rms_current_bound: bool = Field(True, description="keep the current's rms over the "
                                    "horizon within the coil rating")
    continuation_widths_A_per_m: list[Annotated[float, Field(gt=0, le=MAX_FIELD)]] = Field(
        [], max_length=50, description="wider design-kernel switching widths solved first, each "
        "warm-starting the next, before the config's own width (for kernels sharper than "
        "a cold start can take; the 1 kA/m default needs none); each at most 1e7 A/m, "
        "beyond any coercive field")
    acceptable_error_percent: float = bounded(
        0, 1000, "a converged solve whose predicted percent RMS error (35) is above this "
        "did not achieve the reference (beyond the actuator's stroke or bandwidth within the "
        "bounds): reported as failed; at most 1000", low_open=True, default=1.0)
    hessian: Literal["gauss-newton", "exact"] = Field(
        "gauss-newton", description="Hessian of the Lagrangian given to IPOPT: the cost's "
        "and the rms bound's only (Gauss-Newton, default: positive semidefinite, 1.4-4x fewer "
        "iterations on the paper's cases, docs/ocp.md), or with the dynamics' curvature")
    gauss_newton_max_iter: int = Field(
        20, ge=1, le=100_000, description="a Gauss-Newton solve not converged after this many "
        "iterations goes on from there with the exact Hessian (up to ocp.ipopt.max_iter "
        "more): Gauss-Newton crawls when the residual is large, as for a reference beyond "
        "the actuator's reach")
    window_samples: Optional[int] = Field(
        None, ge=10, le=100_000, description="solve a horizon longer than window_samples + "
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
    window_overlap_samples: int = Field(50, ge=0, le=100_000, description="samples each window "
                                        "optimizes beyond the ones it keeps (50 = 5 ms: "
                                        "cost within 0.6 % of the full solve at 1 kHz, "
                                        "docs/ocp.md)")
    ipopt: Ipopt = Ipopt()


class PI(Section):
    """PI law (26), D(s) = K_P + K_I / s, on the measured displacement in ppm of the rod
    length (1 ppm of the 0.1 m rod = 0.1 um). Defaults: the paper's gains (Section 4.1)."""

    K_P_V_per_ppm: float = bounded(0, 1e3, "proportional gain, DAC volts per ppm; 1e3 V/ppm "
                                   "saturates a 10 V DAC at 0.01 ppm of error", low_open=True,
                                   default=2e-2)
    integral_time_s: float = bounded(0, 1e6, "K_P / K_I, s (the paper's 30 s); at most 1e6 s, "
                                     "longer than any run", low_open=True, default=30.0)


class InversePI(Section):
    """The linear loop around the inverse compensator (controller inverse_pi): a PI on the
    measured displacement whose output is a displacement, added to the reference one
    sample ahead. Defaults: integral action for a sensitivity peak of 1.4 on the
    compensated loop taken as a delay of 1.27 samples (docs/control.md)."""

    K_P: float = bounded(0, 10, "proportional gain, m of wanted displacement per m of error",
                         default=0.0)
    K_I_per_s: float = bounded(0, 1e6, "integral gain, m per (m s) of error", default=2930.0)


class MPCWeights(Section):
    """The receding-horizon cost, J = sum_j dt (Q e_j^2 + R u_j^2 + Rd (u_j - u_j-1)^2)
    over the horizon's samples, e_j the predicted measured displacement minus the
    reference (m), u_j the DAC command (V)."""

    Q_per_m2_s: float = bounded(0, 1e30, "tracking weight, 1/(m^2 s); > 0; at most 1e30",
                                low_open=True, default=1e12)
    R_per_V2_s: float = bounded(0, 1e30, "input weight, 1/(V^2 s); at most 1e30", default=0.0)
    Rd_per_V2_s: float = bounded(0, 1e30, "weight on the command's change between samples, "
                                 "1/(V^2 s); at most 1e30", default=1e-3)

    @model_validator(mode="after")
    def _input_weighed(self):
        # without an input weight the QP's Hessian is singular where the input does not
        # reach the output within the horizon
        if self.R_per_V2_s <= 0 and self.Rd_per_V2_s <= 0:
            raise ValueError("R_per_V2_s, Rd_per_V2_s: one of them must be > 0 (the QP's "
                             "Hessian is singular without an input weight)")
        return self


class MPCObserver(Section):
    """The observer's noise model, from which its steady Kalman gain is computed on the
    prediction model linearized at the operating point: the measured displacement is the
    model's, times an output scale s, plus an integrating output disturbance d and noise
    v: y_meas = s h(x) + d + v."""

    input_noise_V_rms: float = bounded(0, 10, "process noise entering like the DAC command, "
                                       "V rms per sample; at most the DAC's 10 V",
                                       default=0.01)
    disturbance_step_m_rms: float = bounded(0, 1e-3, "random-walk step of d (order 1, m) "
                                            "or of its slope (order 2, m per sample), rms "
                                            "per sample; at most 1 mm", low_open=True,
                                            default=2e-7)
    measurement_noise_m_rms: float = bounded(0, 1e-3, "measurement noise v, m rms; at most "
                                             "1 mm", low_open=True, default=1e-8)
    output_scale_step_rms: float = bounded(0, 0.1, "random-walk step of the output scale "
                                           "s (y_meas = s h(x) + d), per sample, "
                                           "dimensionless; 0: s = 1, not estimated",
                                           default=3e-4)
    disturbance_order: int = Field(1, ge=1, le=2, description="1: d a random walk, held "
                                   "over the horizon; 2: a ramp whose slope is the random "
                                   "walk (m per sample), extrapolated over the horizon")


class MPC(Section):
    """Receding-horizon control (controller mpc): a condensed tracking QP on the design
    model over the horizon, one Gauss-Newton step per sample from the shifted plan about
    a base the model prepares every update, the state from an observer on the
    measurement (docs/control.md)."""

    horizon_samples: int = Field(15, ge=2, le=200, description="prediction horizon N, "
                                 "rig samples (the loop previews the reference this far)")
    update_interval_samples: int = Field(5, ge=1, le=200, description="samples between "
                                         "updates M, each the nonlinear model's run (the "
                                         "base) that the QP of every sample linearizes "
                                         "about; the update rate is the sample rate over M")
    substeps: int = Field(1, ge=1, le=64, description="numerics.substeps of the observer's "
                          "and the prediction's design model (the same equations, a cheaper "
                          "discretization than the design's own)")
    solver: Literal["daqp", "qrqp", "osqp", "qpoases"] = Field(
        "daqp", description="the QP solver (CasADi conic plugin)")
    weights: MPCWeights = MPCWeights()
    observer: MPCObserver = MPCObserver()

    @model_validator(mode="after")
    def _update_within_horizon(self):
        if self.update_interval_samples > self.horizon_samples:
            raise ValueError(f"update_interval_samples: {self.update_interval_samples} is "
                             f"beyond horizon_samples {self.horizon_samples} (the plan "
                             "would run out between updates)")
        return self


class HybridMPC(MPC):
    """The MPC perturbation loop's settings (controller hybrid_mpc): control.mpc's, of
    which it runs every sample (its update interval and output scale are not used)."""

    @model_validator(mode="after")
    def _update_within_horizon(self):        # no update interval: nothing to check
        return self


class HybridLTV(Section):
    """The perturbation feedback of controller hybrid_ltv: LQG gains designed along the
    optimal trajectory of the design model, linearized there (an LTV LQR and an LTV
    Kalman filter; docs/control.md, "hybrid_ltv"). The LQR weighs the measured output's
    deviation from its nominal against the command's: cost sum (dy/output_scale_m)^2 +
    (du/input_scale_V)^2. The Kalman filter's model: the design model plus an input
    disturbance (a random walk, and optionally oscillators at the reference's harmonics),
    white input noise and measurement noise."""

    output_scale_m: float = bounded(0, 1.0, "output deviation weighed as input_scale_V of "
                                    "command deviation, m", low_open=True, default=1e-6)
    input_scale_V: float = bounded(0, 100.0, "command deviation weighed as output_scale_m of "
                                   "output deviation, V", low_open=True, default=1.0)
    measurement_noise_m: float = bounded(0, 1.0, "rms noise of the measured displacement per "
                                         "sample, m (the rig's probe: about 10 nm)",
                                         low_open=True, default=1e-8)
    input_noise_V: float = bounded(0, 100.0, "rms white noise at the DAC input per sample, V "
                                   "(the model's error seen as an input)", default=1e-4)
    disturbance_step_V: float = bounded(0, 100.0, "rms step per sample of the input "
                                        "disturbance's random walk, V (its integral action)",
                                        default=1e-4)
    harmonics: int = Field(20, ge=0, le=50, description="oscillators in the input "
                           "disturbance at 1..harmonics times the reference's fundamental "
                           "(the internal model of a periodic mismatch), those up to "
                           "harmonics_up_to_Hz; 0: the random walk only")
    harmonics_up_to_Hz: float = bounded(0, 1e6, "highest harmonic modelled, Hz (below the "
                                        "loop's phase crossover; and below Nyquist)",
                                        low_open=True, default=2000.0)
    disturbance_prior_V: float = bounded(0, 100.0, "rms of each disturbance state (the "
                                         "random walk, each oscillator's) at the start, V: "
                                         "how large a mismatch the filter expects before "
                                         "it has seen any", default=1e-3)
    harmonic_step_V: float = bounded(0, 100.0, "rms step per sample of each harmonic "
                                     "oscillator's state, V (how fast it learns the "
                                     "periodic error)", default=3e-5)


class Control(Section):
    """Feedback on the rig (Section 4): the PI controller and the perturbation loop (33)."""

    pi: PI = PI()
    hybrid: Optional[PI] = Field(
        None, description="gains of the perturbation loop (33)-(34) of the controllers "
        "that add feedback to an optimal feedforward (hybrid); default: control.pi's")
    inverse_pi: InversePI = InversePI()
    mpc: MPC = MPC()
    hybrid_ltv: HybridLTV = HybridLTV()
    hybrid_mpc: Optional[HybridMPC] = Field(
        None, description="settings of the MPC perturbation loop (controller hybrid_mpc: "
        "horizon, weights, observer, solver; its update interval and output scale are "
        "not used); default: control.mpc's")


class PlantConfig(Section):
    """What every plant config has: its type, the actuator's geometry, the rig, the
    protocol, the numerics and the optimal-control and feedback settings. Each plant
    type's config (``CONFIG_TYPES``) adds its own sections."""

    type: str = Field("magnetostrictive", description="the plant type (plant.base.PLANTS)")
    name: str = Field(max_length=200)
    description: str = Field("", max_length=10_000)
    geometry: Geometry
    rig: Rig
    protocol: Protocol
    numerics: Numerics = Numerics()
    ocp: OCP = OCP()
    control: Control = Control()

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
        nyquist = self.rig.sample_rate_Hz / 2
        if not m.frequency_Hz < nyquist:
            raise ValueError(f"protocol.magnetization.frequency_Hz: {m.frequency_Hz:g} Hz is not "
                             f"below the Nyquist frequency {nyquist:g} Hz of rig.sample_rate_Hz")
        return self

    @model_validator(mode="after")
    def _reference_within_the_rod(self):
        a, length = self.ocp.reference.amplitude_m, self.geometry.length_m
        if a > length:
            raise ValueError(f"ocp.reference.amplitude_m: {a:g} m is beyond the rod's length "
                             f"{length:g} m (geometry.length_m): a strain above 1")
        return self


class ActuatorConfig(PlantConfig):
    """A magnetostrictive actuator (the paper's Terfenol-D rod in its coil) and its test
    rig: the design model or the plant."""

    type: Literal["magnetostrictive"] = Field("magnetostrictive", description="the plant type")
    material: Material
    coil: Coil
    force: Force
    structure: Structure
    initial_state: Literal["virgin", "positive", "negative"] = Field(
        "virgin", description="moment fractions before the protocol: virgin (1/2) or "
        "saturated, each then settled in the bias field")


# the config model of each plant type, by the ``type`` key (``plant.base.register_plant``)
CONFIG_TYPES: dict[str, type[PlantConfig]] = {"magnetostrictive": ActuatorConfig}
