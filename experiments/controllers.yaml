# PI, hybrid, inverse compensation + PI and the LTV hybrid on Table 3's references and
# rig: the first of issue 23's three settings (the online reference and the load
# disturbance need a reference generator and a disturbance input the sweep does not have
# yet).
# Run:  hocp run experiments/controllers.yaml      (format: docs/experiments.md)
name: controllers
description: >
  PI, open-loop optimal, hybrid, inverse compensator + PI and hybrid_ltv on the
  mismatched virtual rig (oty77-rig.yaml), as experiments/table3.yaml: the optimal input solved on the design
  model oty77-rod.yaml for the measured displacement and calibrated per case; the
  inverse compensator runs the (uncalibrated) design model inside the controller, with
  the gains of control.inverse_pi; hybrid_ltv adds to the optimal input an LQG
  perturbation feedback designed along its trajectory on the (uncalibrated) design model
  (control.hybrid_ltv).
design: ../configs/oty77-rod.yaml
plant: ../configs/oty77-rig.yaml
design_overrides:
  ocp: {output: measurement}
  control: {pi: {K_P_V_per_ppm: 0.0108, integral_time_s: 30.0}}   # as table3.yaml
controllers: [pi, open_loop, hybrid, inverse_pi, hybrid_ltv]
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
