# A soft-PZT multilayer stack of the 150 V class (10 x 10 x 20 mm, 200 layers of 100 um)
# on a 10 kHz rig with a piezo amplifier: the design model. SI units; the source or
# derivation of every value is in docs/actuators.md.
type: piezo_stack
name: pzt-stack
description: Lumped design model of a 10x10x20 mm soft-PZT stack (150 V class) and its rig.

material:                       # hem.from_ferroelectric's datasheet quantities
  coercive_field_V_per_m: 1.0e6             # catalogue: soft PZT 1.0-1.1 kV/mm
  remanent_polarization_C_per_m2: 0.30      # catalogue: soft PZT 0.30-0.35 C/m^2
  saturation_polarization_C_per_m2: 0.36    # assumed: P_r / P_s = 0.83
  relative_permittivity: 2400               # catalogue: PIC151 eps33^T / eps0
  switching_time_s: 1.0e-6                  # assumed: bulk domain switching, microseconds
  coercive_spread: 0.25                     # assumed (from_ferroelectric's default)
  thermal_width_V_per_m: 25.0e3             # numerics: design smoothing, E_c / 40
  kernel: rate_dependent
  thermal_average: true
  grid: {n_coercive: 8, n_interaction: 32, field_window_V_per_m: [-0.35e6, 1.55e6]}

geometry:
  length_m: 0.020               # derived: 200 x 100 um
  area_m2: 1.0e-4               # the 10 x 10 mm class

stack:
  layer_thickness_m: 100.0e-6   # the 150 V class: 1.5 kV/mm at 150 V
  n_layers: 200                 # derived: 20 mm / 100 um
  bias_voltage_V: 60.0          # the middle of the semi-bipolar range -30..150 V
  voltage_rating_V_rms: 63.64   # derived: a full-range sine, 90 V / sqrt(2): peak +-90 V
  factory_poling_field_V_per_m: 3.0e6   # catalogue: soft PZT is poled at 2-3 kV/mm
  d33_m_per_V: 500.0e-12        # catalogue: PIC151 small-signal d33

electrical:
  output_resistance_ohm: 10.0   # assumed: a linear piezo amplifier's output stage

mechanics:
  youngs_modulus_Pa: 52.6e9     # catalogue: 1 / s33^E, s33^E = 19.0e-12 m^2/N
  density_kg_per_m3: 7800       # catalogue: PIC151
  damping_ratio: 0.05           # assumed: stack with its mount and load
  load_stiffness_N_per_m: 1.0e7 # assumed: a preload spring, 4 % of the stack's 263 N/um
  load_mass_kg: 0.1             # assumed: a 100 g mirror mount (first mode 8.4 kHz)

rig:
  sample_rate_Hz: 10000
  dac: {bits: 16, range_V: 10}
  amplifier: {gain_V_per_V: 9, bandwidth_Hz: 20000}        # assumed: +-10 V -> -30..150 V
  current_monitor: {A_per_V: 0.2}                           # assumed: 2 A full scale
  probe: {m_per_V: 2.5e-6, bandwidth_Hz: 10000}             # assumed: capacitive, +-25 um
  signal_amplifier: {gain_V_per_V: 1, bandwidth_Hz: 100000} # assumed: buffer
  adc: {bits: 16, range_V: 10}
  noise: {displacement_V_rms: 0.0, current_V_rms: 0.0, seed: 0}

protocol:                       # poling: 0 V -> 150 V -> the 60 V bias, fading sine (docs/actuators.md)
  poling: {peak_V: 150.0, ramp_s: 0.02, hold_s: 0.005, conditioning_amplitude_V: 60.0,
           conditioning_cycles: 10.0, conditioning_frequency_Hz: 100.0}
  subtract_remnant: true

ocp:
  reference: {amplitude_m: 5.0e-6}
  weights: {Q_per_m2_s: 3.6e13}  # derived: oty77's 1e12 at 30 um, scaled by (30/5)^2

control:                        # hocp pi-design on pzt-stack-rig.yaml, gain margin 2 (docs/actuators.md)
  pi: {K_P_V_per_ppm: 0.009282, integral_time_s: 5.0e-5}
