# What the design kernel's smoothing costs on the plant side (issue 3, item 4): the
# optimal open-loop input of the smoothed design model (1 kA/m switching width, 8x32
# grid) run on the same actuator with the sharp Table 1 kernel on the 24x96 grid that
# resolves it (docs/control.md), nothing else changed, no sensor noise.
# Run:  hocp run experiments/smoothing_effect.yaml
name: smoothing_effect
description: >
  Open-loop optimal input of the smoothed rod design model, on the same rod model with
  the sharp Table-1 kernel (24x96 grid); errors on the measured displacement.
design: ../configs/oty77-rod.yaml
plant: ../configs/oty77-rod.yaml
design_overrides:
  ocp: {output: measurement}
plant_overrides:
  material:
    smoothing_width_A_per_m: null
    grid: {n_coercive: 24, n_interaction: 96}
controllers: [open_loop]
reference: {amplitude_m: 30.0e-6, periods: 4.25}
cases:
  - {frequency_Hz: 300}
  - {frequency_Hz: 1000, periods: 10}
