# Fitted by hocp fit from configs/pzt-stack.yaml and simulate.csv
# fitted keys: stack.d33_m_per_V, electrical.output_resistance_ohm, material.relative_permittivity, mechanics.load_mass_kg, mechanics.damping_ratio, rig.amplifier.bandwidth_Hz
# report: results/pzt-ident/fit
# solver: `xtol` termination condition is satisfied. (converged)
type: piezo_stack
name: pzt-stack
description: 'Fitted by hocp fit from configs/pzt-stack.yaml and simulate.csv fitted
  keys: stack.d33_m_per_V, electrical.output_resistance_ohm, material.relative_permittivity,
  mechanics.load_mass_kg, mechanics.damping_ratio, rig.amplifier.bandwidth_Hz report:
  results/pzt-ident/fit (solver: `xtol` termination condition is satisfied. (converged))'
geometry: {length_m: 0.02, area_m2: 0.0001}
rig:
  sample_rate_Hz: 10000.0
  dac: {bits: 16, range_V: 10.0}
  amplifier: {gain_V_per_V: 9.0, bandwidth_Hz: 18020.886738074973}
  current_monitor: {A_per_V: 0.2}
  probe: {m_per_V: 2.5e-06, bandwidth_Hz: 10000.0}
  signal_amplifier: {gain_V_per_V: 1.0, bandwidth_Hz: 100000.0}
  adc: {bits: 16, range_V: 10.0}
  noise: {displacement_V_rms: 0.0, current_V_rms: 0.0, seed: 0}
protocol:
  magnetization: null
  subtract_remnant: true
  poling: {peak_V: 150.0, ramp_s: 0.02, hold_s: 0.005, conditioning_amplitude_V: 60.0,
    conditioning_cycles: 10.0, conditioning_frequency_Hz: 100.0}
numerics: {substeps: 2, coil_newton_iterations: 30}
ocp:
  input: voltage
  output: displacement
  reference: {amplitude_m: 5.0e-06, periods: 4.25, lead_in_s: 0.0005}
  weights: {Q_per_m2_s: 36000000000000.0, R_per_V2_s: 1.0e-06, P_per_m2: 0.0, Rd_per_V2_s: 0.0}
  current_peak_A: null
  rms_current_bound: true
  continuation_widths_A_per_m: []
  acceptable_error_percent: 1.0
  hessian: gauss-newton
  gauss_newton_max_iter: 20
  window_samples: null
  method: condensed
  condensing_block_samples: 50
  window_overlap_samples: 50
  ipopt:
    max_iter: 200
    tol: 1.0e-08
    print_level: 0
    mu_strategy: adaptive
    options: {}
control:
  pi: {K_P_V_per_ppm: 0.009282, integral_time_s: 5.0e-05}
  hybrid: null
  inverse_pi: {K_P: 0.0, K_I_per_s: 2930.0}
material:
  coercive_field_V_per_m: 1000000.0
  remanent_polarization_C_per_m2: 0.3
  saturation_polarization_C_per_m2: 0.36
  relative_permittivity: 2557.4676549008004
  switching_time_s: 1.0e-06
  coercive_spread: 0.25
  thermal_width_V_per_m: 25000.0
  kernel: rate_dependent
  thermal_average: true
  grid:
    n_coercive: 8
    n_interaction: 32
    field_window_V_per_m: [-350000.0, 1550000.0]
    window_margin_widths: 6.0
stack: {layer_thickness_m: 0.0001, n_layers: 200, bias_voltage_V: 60.0, voltage_rating_V_rms: 63.64,
  factory_poling_field_V_per_m: 3000000.0, d33_m_per_V: 5.470504459522392e-10}
electrical: {output_resistance_ohm: 10.824525480593017}
mechanics: {youngs_modulus_Pa: 52600000000.0, density_kg_per_m3: 7800.0, damping_ratio: 0.04003581565372512,
  load_stiffness_N_per_m: 10000000.0, load_mass_kg: 0.11050082797753367}
