# experiments/pzt_table_fit.yaml designed for and judged on the true (stack) displacement,
# as experiments/table3_true.yaml is for the rod: the same identified design, rig, cases
# and gains (the hybrid's loop by the Ms 1.4 rule); the optimal input makes the true
# displacement track the reference, and the hybrid's PI acts on the measured output minus
# the design's predicted measurement along it. The sensor chain (the 10 kHz probe) lags
# the stack, so the measurement-based table's true errors grow with frequency.
# Run:  hocp run experiments/pzt_table_fit_true.yaml   (docs/actuators.md)
name: pzt_table_fit_true
description: >
  PI, open-loop optimal and hybrid control of the mismatched virtual piezo-stack rig; the
  optimal input solved on the design model identified on the rig's multisine recording
  (pzt-stack-identified.yaml) to make the true displacement track the reference, on which
  the errors are taken.
design: ../configs/pzt-stack-identified.yaml
plant: ../configs/pzt-stack-rig.yaml
design_overrides:
  ocp: {output: displacement}
  control:
    # the hybrid's perturbation loop by the rule docs/control.md states for it (issue 25):
    # the largest K_P (K_P/K_I kept) whose loop on the rig keeps max |1/(1 + L)| <= 1.4:
    #   hocp pi-design --config configs/pzt-stack.yaml --plant configs/pzt-stack-rig.yaml
    #       --integral-time 5e-5 --max-sensitivity 1.4   (design.json: max_sensitivity)
    hybrid: {K_P_V_per_ppm: 0.004186, integral_time_s: 5.0e-5}
controllers: [pi, open_loop, hybrid]
reference: {amplitude_m: 5.0e-6, periods: 4.25}
cases:
  - {frequency_Hz: 100}
  - {frequency_Hz: 200}
  - {frequency_Hz: 500}
  - {frequency_Hz: 1000, periods: 10}
  - {frequency_Hz: 2000, periods: 10}
error_on: displacement
noise_seed: 0
