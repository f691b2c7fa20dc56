# Table 3 with one calibration for all frequencies, as the paper's single parameter set:
# a1 = 129.274 from the six open-loop recordings of `hocp run experiments/table3.yaml`,
#   hocp fit results/table3/runs/*/calibration.csv --config design.yaml \
#       --params force.a1_N_per_A_m --no-voltage --out single.yaml
# (design.yaml: oty77-rod.yaml with ocp.output measurement; docs/experiments.md).
# Run:  hocp run experiments/table3_single_set.yaml
name: table3_single_set
description: >
  PI, open-loop optimal and hybrid control of the mismatched virtual rig (oty77-rig.yaml:
  distributed rod, sharp Table-1 kernel on a 24x96 grid, calibration offsets, sensor
  noise); the optimal input is solved on the design model oty77-rod.yaml (smoothed kernel,
  8x32 grid) to track the measured displacement, on which the errors are taken, as the
  paper's were.
design: ../configs/oty77-rod.yaml
plant: ../configs/oty77-rig.yaml
design_overrides:
  ocp: {output: measurement}
  force: {a1_N_per_A_m: 129.274}   # one value for every case, see the top
  # the paper's design rule (push the ~4 kHz resonance below 0 dB, gain margin 2) applied
  # to the rig: `hocp pi-design` gives K_P = 0.0108 V/ppm (docs/control.md); the paper's
  # own 0.02 V/ppm leaves this rig a gain margin of 1.08
  control: {pi: {K_P_V_per_ppm: 0.0108, integral_time_s: 30.0}}
controllers: [pi, open_loop, hybrid]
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
paper:                          # Table 3 of the paper, percent RMS error
  pi: {100: 0.7, 200: 2.3, 300: 4.8, 500: 15, 700: 29, 1000: 94}
  open_loop: {100: 1.4, 200: 2.2, 300: 1.7, 500: 0.73, 700: 1.2, 1000: 2.2}
  hybrid: {100: 0.02, 200: 0.08, 300: 0.2, 500: 0.8, 700: 2.4, 1000: 1.3}
