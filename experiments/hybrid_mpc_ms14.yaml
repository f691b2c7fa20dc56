# The MPC perturbation loop (hybrid_mpc) with its input-change weight by the
# maximum-sensitivity rule of the hybrid's perturbation PI (Ms = 1.4, docs/control.md),
# beside the hybrid, on Table 3's references and the loads of experiments/controllers.yaml.
# Rd from: python experiments/mpc_sensitivity.py --max-sensitivity 1.4
# Run:  hocp run experiments/hybrid_mpc_ms14.yaml
name: hybrid_mpc_ms14
description: >
  Hybrid and the MPC perturbation loop on the mismatched virtual rig (oty77-rig.yaml), as
  experiments/controllers.yaml, the MPC perturbation loop's input-change weight Rd = 426
  1/(V^2 s) (control.hybrid_mpc), for a peak sensitivity of 1.4 on its linearized design
  model; the rest of its settings control.mpc's defaults.
design: ../configs/oty77-rod.yaml
plant: ../configs/oty77-rig.yaml
design_overrides:
  ocp: {output: measurement}
  control:
    pi: {K_P_V_per_ppm: 0.0108, integral_time_s: 30.0}   # as table3.yaml
    hybrid_mpc: {weights: {Q_per_m2_s: 1.0e12, R_per_V2_s: 0.0, Rd_per_V2_s: 426.0}}
controllers: [hybrid, hybrid_mpc]
calibration: {method: output_scale}
reference: {amplitude_m: 30.0e-6, periods: 4.25}
cases:
  - {frequency_Hz: 100}
  - {frequency_Hz: 200}
  - {frequency_Hz: 300}
  - {frequency_Hz: 500}
  - {frequency_Hz: 700}
  - {frequency_Hz: 1000, periods: 10}
error_on: measurement
noise_seed: 0
settings:
  - name: load_step
    description: A 110.5 N step at the tip, 10 ms into Table 3's 100 Hz reference.
    disturbance: {kind: step, amplitude_N: 110.5, start_s: 0.01}
    cases:
      - {frequency_Hz: 100}
  - name: load_sine
    description: A 110.5 N, 200 Hz sine at the tip during Table 3's 100 Hz reference.
    disturbance: {kind: sine, amplitude_N: 110.5, frequency_Hz: 200, start_s: 0.0}
    cases:
      - {frequency_Hz: 100}
