# The virtual test rig: the OTY77 "as built", which the controllers do not know exactly.
# Mismatched against the design models on purpose (docs/control.md, "The mismatched rig"):
# distributed rod, the sharp Table 1 kernel on a fine quadrature grid, parameters off by
# what a real calibration leaves, seeded sensor noise. Nothing here is tuned to make any
# controller look good; every offset and its reason is in docs/control.md.
extends: oty77-rod.yaml
name: oty77-rig
description: Mismatched virtual rig (rod, sharp kernel, 24x96 grid, calibration offsets, noise).

material:
  chi_m: 3.17                   # -4 %: inductance never measured (paper Section 6)
  tau_s: 1.27e-4                # +10 %: rate parameters poorly identified (Section 6)
  smoothing_width_A_per_m: null # the Table 1 kernel (switching width 0.063 A/m)
  coercive: {type: lognormal, median_A_per_m: 4.3e3, sigma: 0.55}   # +7.5 %, -8 %
  interaction: {type: normal, mean_A_per_m: 0.0, std_A_per_m: 28.0e3}  # -7 %
  grid: {n_coercive: 24, n_interaction: 96}   # staircase 0.28 % of p-p (control.md)

coil:
  resistance_ohm: 3.80          # +2.8 %: copper 7 K warmer than at calibration (0.39 %/K)
  bias_field_A_per_m: 39.0e3    # -2.5 %: "~40 kA/m" (Section 2), magnet temperature

force:
  a1_N_per_A_m: 131.0           # +3 %: displacement-scale calibration (probe, fit)

structure:
  rod:
    youngs_modulus_Pa: 29.0e9   # -3 %: Delta-E effect with preload and bias
    damping_Pa_s: 2.0e5         # -13 %: modal damping is poorly identified
    modes: null                 # the rig keeps all 40 finite-element states

rig:
  amplifier: {gain_V_per_V: 16.8, bandwidth_Hz: 18000}   # -1.2 % gain setting, -10 % corner
  noise: {displacement_V_rms: 3.9e-4, current_V_rms: 1.0e-3, seed: 1}  # 10 nm, 3 mA rms
