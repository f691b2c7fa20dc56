# Etrema OTY77 Terfenol-D actuator on the paper's dSPACE rig: the calibrated default.
# SI units; sources of every value in docs/model.md.
name: oty77
description: Lumped design model of the OTY77 actuator and rig (Oates et al.), calibrated.

material:
  chi_m: 3.3                    # Table 1
  M_R_A_per_m: 190e3            # Table 1
  gamma_m_s2_per_kg: 1.23e8     # Table 1
  tau_s: 1.15e-4                # Table 1
  smoothing_width_A_per_m: 1000 # design smoothing (docs/model.md)
  kernel: rate_dependent
  thermal_average: true
  coercive: {type: lognormal, median_A_per_m: 4.0e3, sigma: 0.6}
  interaction: {type: normal, mean_A_per_m: 0.0, std_A_per_m: 30.0e3}
  grid: {n_coercive: 8, n_interaction: 32, field_window_A_per_m: [5.0e3, 75.0e3]}

geometry:
  length_m: 0.1                 # Section 2: rod 100 mm
  area_m2: 1.27e-4              # Table 2

coil:
  turns_per_m: 6200             # Section 2: 6.2 kA/m per A
  resistance_ohm: 3.696         # 17 V / 4.6 A (Section 3.4)
  bias_field_A_per_m: 40e3      # Section 2
  current_rating_A_rms: 3.4     # Section 2

force:
  a1_N_per_A_m: 65.4            # calibrated: experiments/calibrate_oty77.py
  a2_N_m2_per_A2: 0.0           # Table 2
  M_ref_A_per_m: 190e3          # Table 1 (M^r)

structure:
  model: lumped
  lumped:
    stiffness_N_per_m: 1.96e7   # Table 2
    mass_kg: 0.013              # Table 2
    damping_N_s_per_m: 2.3e3    # Table 2

rig:
  sample_rate_Hz: 10000         # Section 2
  dac: {bits: 16, range_V: 10}  # DS1104
  amplifier: {gain_V_per_V: 17, bandwidth_Hz: 20000}       # AE Techron LVC 5050
  current_monitor: {A_per_V: 3.0}                           # 1 V per 3 A
  probe: {m_per_V: 2.57e-4, bandwidth_Hz: 12500}            # Lion Precision PX405
  signal_amplifier: {gain_V_per_V: 10, bandwidth_Hz: 10000} # OMNI-AMP III
  adc: {bits: 16, range_V: 10}  # DS1104
  noise: {displacement_V_rms: 0.0, current_V_rms: 0.0, seed: 0}

protocol:
  magnetization: {frequency_Hz: 1.0, amplitude_V: 1.0, cycles: 0.5}   # Section 5
  subtract_remnant: true

initial_state: virgin
