# The stack's Table 3 (experiments/pzt_table.yaml) with the design's dynamics identified
# on the rig first, as a user identifies a model on recordings of their own stack: an odd
# multisine (experiments/pzt_multisine.py: 50 Hz to 3 kHz, no line at a reference's
# frequency) played open loop on the rig, and hocp fit --params of the design's dynamic
# parameters on that recording (displacement and measured current):
#   python experiments/pzt_multisine.py results/pzt-multisine.csv
#   hocp simulate --config configs/pzt-stack.yaml --plant configs/pzt-stack-rig.yaml \
#       --input results/pzt-multisine.csv --out results/pzt-ident
#   hocp fit results/pzt-ident/simulate.csv --config configs/pzt-stack.yaml \
#       --params stack.d33_m_per_V,electrical.output_resistance_ohm,material.relative_permittivity,mechanics.load_mass_kg,mechanics.damping_ratio,rig.amplifier.bandwidth_Hz \
#       --out configs/pzt-stack-identified.yaml --report results/pzt-ident/fit
# The parameters, chosen before the fit: the RC corner (output resistance, permittivity),
# the amplifier's bandwidth, the stack's resonance (load mass, damping ratio; Young's
# modulus moves the resonance as the mass does, and below Nyquist the two are not
# separable) and d33 (the scale). Then the table as pzt_table.yaml runs it (the same
# rig, cases, PI gains), on the identified design, without pzt_table.yaml's per-case
# output-scale calibration: the identification is the calibration (with it the
# per-case d33 moved by 0.12 % at most up to 1 kHz, and at 2 kHz it was refused, the
# scaled design explaining 75.6 % of the rig's response: docs/actuators.md).
# Run:  hocp run experiments/pzt_table_fit.yaml   (docs/actuators.md, "Calibrated dynamics")
name: pzt_table_fit
description: >
  PI, open-loop optimal and hybrid control of the mismatched virtual piezo-stack rig; the
  optimal input solved on the design model identified on the rig's multisine recording
  (pzt-stack-identified.yaml).
design: ../configs/pzt-stack-identified.yaml
plant: ../configs/pzt-stack-rig.yaml
design_overrides:
  ocp: {output: measurement}
  control:
    # the hybrid's perturbation loop by the rule docs/control.md states for it (issue 25):
    # the largest K_P (K_P/K_I kept) whose loop on the rig keeps max |1/(1 + L)| <= 1.4:
    #   hocp pi-design --config configs/pzt-stack.yaml --plant configs/pzt-stack-rig.yaml
    #       --integral-time 5e-5 --max-sensitivity 1.4   (design.json: max_sensitivity)
    # the sweep below runs the hybrid with the PI's gains (gain margin 2) beside it
    hybrid: {K_P_V_per_ppm: 0.004186, integral_time_s: 5.0e-5}
controllers: [pi, open_loop, hybrid]
reference: {amplitude_m: 5.0e-6, periods: 4.25}
cases:
  - {frequency_Hz: 100}
  - {frequency_Hz: 200}
  - {frequency_Hz: 500}
  - {frequency_Hz: 1000, periods: 10}
  - {frequency_Hz: 2000, periods: 10}
sweep:
  design.control.hybrid.K_P_V_per_ppm: [0.004186, 0.009282]
error_on: measurement
noise_seed: 0
