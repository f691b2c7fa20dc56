# Table 3 (experiments/table3.yaml) calibrated per case by hocp fit's least squares of a1,
# driven by the recorded current, instead of the closed-form force scale: the `method: fit`
# rows of docs/experiments.md, "Calibrated in the operating regime" (on the matched plant
# too: add --plant configs/oty77-rod.yaml).
# Run:  hocp run experiments/table3_calibrated_fit.yaml
name: table3_calibrated_fit
description: >
  PI, open-loop optimal and hybrid control of the mismatched virtual rig (oty77-rig.yaml:
  distributed rod, sharp Table-1 kernel on a 24x96 grid, calibration offsets, sensor
  noise); the optimal input is solved on the design model oty77-rod.yaml (smoothed kernel,
  8x32 grid) to track the measured displacement, on which the errors are taken, as the
  paper's were; per case the design's force scale is then calibrated on the rig's
  open-loop response to that input, and the input solved again.
design: ../configs/oty77-rod.yaml
plant: ../configs/oty77-rig.yaml
design_overrides:
  ocp: {output: measurement}
  # the paper's design rule (push the ~4 kHz resonance below 0 dB, gain margin 2) applied
  # to the rig: `hocp pi-design` gives K_P = 0.0108 V/ppm (docs/control.md); the paper's
  # own 0.02 V/ppm leaves this rig a gain margin of 1.08
  control: {pi: {K_P_V_per_ppm: 0.0108, integral_time_s: 30.0}}
controllers: [pi, open_loop, hybrid]
# the design's displacement scale identified on the rig in each case's operating regime,
# as the paper identified its parameters "for operating regimes used in the control
# design" (Section 3.4): the force coefficients scaled to the rig's open-loop response to
# the uncalibrated optimal input, then the input is solved again (docs/experiments.md,
# "Calibrated in the operating regime"); the tables give the uncalibrated errors beside
# the calibrated ones
calibration: {method: fit, params: [force.a1_N_per_A_m]}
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
