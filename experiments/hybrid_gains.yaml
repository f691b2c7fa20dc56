# The hybrid controller (33)-(34) with both PI gain sets on the virtual rig, at the
# frequencies where Table 3's hybrid misses 1 %: the gains designed on the rig by the
# paper's rule (K_P = 0.0108 V/ppm, gain margin 2) and the paper's own (0.02 V/ppm,
# gain margin 1.08 on this rig). Runs that differ only in the gains share one optimal
# solve.   Run:  hocp run experiments/hybrid_gains.yaml      (format: docs/experiments.md)
name: hybrid_gains
description: >
  PI, open-loop optimal and hybrid control of the mismatched rig (oty77-rig.yaml) with
  K_P = 0.0108 and 0.02 V/ppm (K_P/K_I = 30 s); optimal input solved on oty77-rod.yaml
  tracking the measured displacement, as in table3.yaml.
design: ../configs/oty77-rod.yaml
plant: ../configs/oty77-rig.yaml
design_overrides:
  ocp: {output: measurement}
controllers: [pi, open_loop, hybrid]
reference: {amplitude_m: 30.0e-6, periods: 4.25}
cases:
  - {frequency_Hz: 500}
  - {frequency_Hz: 700}
  - {frequency_Hz: 1000, periods: 10}
sweep:
  design.control.pi.K_P_V_per_ppm: [0.0108, 0.02]
error_on: measurement
noise_seed: 0
paper:
  pi: {500: 15, 700: 29, 1000: 94}
  open_loop: {500: 0.73, 700: 1.2, 1000: 2.2}
  hybrid: {500: 0.8, 700: 2.4, 1000: 1.3}
