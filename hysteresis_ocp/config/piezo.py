"""The piezoelectric stack's config (plant type ``piezo_stack``): a multilayer
ferroelectric stack on the rig, its amplifier offset to a bias voltage.

SI units; every default's source is in docs/actuators.md. The material is given by the
datasheet quantities of :func:`hysteresis_ocp.hem.from_ferroelectric`, the field in V/m.
"""
from __future__ import annotations

from typing import ClassVar, Literal, Optional

from pydantic import Field, model_validator

from .schema import (CONFIG_TYPES, PlantConfig, Protocol, QuadratureGrid, Section, bounded,
                     field_window_type)

# the stack's field: 1e9 V/m (1 MV/mm) is beyond every dielectric's breakdown strength
MAX_E_FIELD = 1e9


class FerroGrid(QuadratureGrid):
    window_key: ClassVar[str] = "field_window_V_per_m"
    field_window_V_per_m: field_window_type(MAX_E_FIELD) = Field(
        None, description="[low, high] field in the layers (bias included) the stack stays "
        "in, V/m, within +-1e9 V/m (beyond any breakdown strength); kernels that cannot "
        "switch there are frozen out of the state. null: every kernel is a state")
    window_margin_widths: float = bounded(0, 1000, "kernels within this many switching "
                                          "widths of the window stay states", low_open=True,
                                          default=6.0)


class FerroMaterial(Section):
    """The ferroelectric's major loop and kernel (``hem.from_ferroelectric``'s arguments)."""

    coercive_field_V_per_m: float = bounded(1e4, 1e9, "E_c of the major loop, V/m (1 kV/mm "
                                            "= 1e6 V/m)")
    remanent_polarization_C_per_m2: float = bounded(1e-4, 2.0, "P_r, C/m^2 (1 uC/cm^2 = "
                                                    "0.01 C/m^2)")
    saturation_polarization_C_per_m2: float = bounded(1e-4, 2.0, "P_s, the saturated branch "
                                                      "extrapolated to E = 0, C/m^2")
    relative_permittivity: float = bounded(1.0, 1e5, "small-signal eps33^T / eps0 of the "
                                           "poled material", low_open=True)
    switching_time_s: float = bounded(1e-12, 1e3, "time a kernel held at its coercive "
                                      "field takes to switch, s")
    coercive_spread: float = bounded(0.01, 2.0, "lognormal shape of the coercive density",
                                     default=0.25)
    thermal_width_V_per_m: Optional[float] = bounded(
        1e-3, 1e8, "kernel switching width sqrt(2 eta/gamma), V/m; null: E_c / 500",
        default=None)
    kernel: Literal["rate_dependent", "rate_independent", "reversible"] = "rate_dependent"
    thermal_average: bool = True
    grid: FerroGrid


class Stack(Section):
    """The multilayer stack: layers electrically in parallel, mechanically in series."""

    layer_thickness_m: float = bounded(1e-6, 1e-2, "ceramic layer thickness t, m; the "
                                       "field is E = V / t")
    n_layers: int = Field(ge=1, le=100_000, description="layers N (geometry.length_m is "
                          "N t; the layers' total area N A carries the charge)")
    bias_voltage_V: float = bounded(-1e4, 1e4, "the amplifier's DC offset: the stack "
                                    "voltage at DAC 0 V, V; the drive is the stack voltage "
                                    "about it")
    voltage_rating_V_rms: float = bounded(0, 1e4, "rms bound of the drive (the stack "
                                          "voltage about the bias), V; the default drive "
                                          "peak is sqrt(2) times it", low_open=True)
    factory_poling_field_V_per_m: Optional[float] = bounded(
        0, 1e8, "the field the manufacturer poled the stack at before delivery, V/m: the "
        "initial fractions are the virgin ones settled at it, then at E = 0; null: virgin",
        default=None)
    d33_m_per_V: float = bounded(1e-13, 1e-8, "small-signal d33 of the poled material at "
                                 "E = 0, m/V; sets the electrostrictive Q = d33 / (2 P_r "
                                 "eps0 (eps_r - 1)); the strain S = Q (P^2 - P_r^2) is zero "
                                 "in the remanent state, where the sensor is zeroed")


class Electrical(Section):
    output_resistance_ohm: float = bounded(1e-3, 1e6, "the amplifier's output resistance "
                                           "in series with the stack, ohm")


class Mechanics(Section):
    """The stack and its load as one mass-spring-damper (lumped)."""

    youngs_modulus_Pa: float = bounded(1e8, 1e12, "1 / s33^E of the ceramic, Pa")
    density_kg_per_m3: float = bounded(100, 3e4, "ceramic density, kg/m^3")
    damping_ratio: float = bounded(0, 10, "modal damping ratio of the stack with its load",
                                   low_open=True)
    load_stiffness_N_per_m: float = bounded(0, 1e12, "spring of the load (a preload), N/m",
                                            default=0.0)
    load_mass_kg: float = bounded(0, 1e4, "mass carried at the tip, kg", default=0.0)


class Poling(Section):
    """The run's poling protocol: from rest at 0 V a linear ramp up to ``peak_V``, a
    hold, a ramp down to the bias, a fading sine about it (optional), a hold (DAC
    samples, ``plant.piezo``)."""

    peak_V: float = bounded(-1e4, 1e4, "stack voltage at the ramp's top, V")
    ramp_s: float = bounded(0, 10, "duration of each ramp, s", low_open=True)
    hold_s: float = bounded(0, 10, "hold at the top and at the bias, s", default=0.0)
    conditioning_amplitude_V: float = bounded(0, 1e4, "after the ramp down, a sine about "
                                              "the bias whose amplitude falls linearly from "
                                              "this to 0, V (0: none)", default=0.0)
    conditioning_cycles: float = bounded(0, 1e4, "its length in cycles", default=10.0)
    conditioning_frequency_Hz: float = bounded(0, 1e5, "its frequency, Hz", low_open=True,
                                               default=100.0)


class StackProtocol(Protocol):
    """A stack's protocol: its poling (no magnetization), then remnant subtraction."""

    magnetization: None = None
    poling: Poling


class PiezoStackConfig(PlantConfig):
    """A piezoelectric (ferroelectric) multilayer stack on the rig."""

    type: Literal["piezo_stack"] = Field("piezo_stack", description="the plant type")
    material: FerroMaterial
    stack: Stack
    electrical: Electrical
    mechanics: Mechanics
    protocol: StackProtocol

    @model_validator(mode="after")
    def _consistent(self):
        s, g = self.stack, self.geometry
        if abs(s.n_layers * s.layer_thickness_m / g.length_m - 1) > 1e-6:
            raise ValueError(f"geometry.length_m: {g.length_m:g} m is not stack.n_layers x "
                             f"stack.layer_thickness_m = {s.n_layers * s.layer_thickness_m:g} m")
        p, dac, G = self.protocol.poling, self.rig.dac.range_V, self.rig.amplifier.gain_V_per_V
        fading = p.conditioning_cycles / p.conditioning_frequency_Hz if \
            p.conditioning_amplitude_V else 0.0
        n = (2 * p.ramp_s + 2 * p.hold_s + fading) * self.rig.sample_rate_Hz
        if n > 1_000_000:
            raise ValueError(f"protocol.poling: {n:.3g} samples at rig.sample_rate_Hz; at "
                             "most 1e6")
        # the poling starts from rest at 0 V and peaks at peak_V: DAC (V - V_bias) / G
        for key, v in (("protocol.poling.peak_V", p.peak_V), ("stack.bias_voltage_V", 0.0),
                       ("protocol.poling.conditioning_amplitude_V",
                        s.bias_voltage_V + p.conditioning_amplitude_V)):
            if abs(v - s.bias_voltage_V) / G > dac:
                raise ValueError(f"{key}: the stack voltage {v:g} V needs "
                                 f"{(v - s.bias_voltage_V) / G:.3g} V at the DAC, beyond "
                                 f"rig.dac.range_V +-{dac:g} V at the amplifier's gain "
                                 f"{G:g} V/V and a {s.bias_voltage_V:g} V bias")
        return self


CONFIG_TYPES["piezo_stack"] = PiezoStackConfig
