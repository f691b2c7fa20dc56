# PI control (26) on the virtual rig with the paper's gains and with the gains designed on
# the rig by the paper's rule (docs/control.md, "PI tracking on the rig").
# Run:  hocp run experiments/pi_gains.yaml      (format: docs/experiments.md)
name: pi_gains
description: >
  PI alone on the mismatched rig (oty77-rig.yaml) at the Table 3 frequencies, K_P = 0.02
  V/ppm (the paper's) and 0.0108 V/ppm (gain margin 2 on the rig), K_P/K_I = 30 s.
design: ../configs/oty77-rod.yaml
plant: ../configs/oty77-rig.yaml
controllers: [pi]
reference: {amplitude_m: 30.0e-6, periods: 4.25}
cases:
  - {frequency_Hz: 100}
  - {frequency_Hz: 200}
  - {frequency_Hz: 300}
  - {frequency_Hz: 500}
  - {frequency_Hz: 700}
  - {frequency_Hz: 1000, periods: 10}
sweep:
  design.control.pi.K_P_V_per_ppm: [0.02, 0.0108]
error_on: measurement
noise_seed: 0
paper:
  pi: {100: 0.7, 200: 2.3, 300: 4.8, 500: 15, 700: 29, 1000: 94}
