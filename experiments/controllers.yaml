# PI, open-loop optimal, hybrid, inverse compensation + PI, MPC, the optimal input with
# an MPC perturbation loop (hybrid_mpc) and hybrid_ltv on the mismatched rig in
# issue 23's three settings: Table 3's references (the file's own cases), a band-limited
# random reference revealed online (setting online_random) and a load at the tip that no
# model knows (settings load_step, load_sine), each with its tables and figures, and the
# real-time column (each controller's compute per update against its period).
# A controller is added by adding its name to `controllers:`.
# Run:  hocp run experiments/controllers.yaml      (format: docs/experiments.md)
name: controllers
description: >
  PI, open-loop optimal, hybrid, inverse compensator + PI, MPC, hybrid_ltv and the MPC
  perturbation loop on the mismatched virtual rig (oty77-rig.yaml), as experiments/table3.yaml: the optimal input solved on the design
  model oty77-rod.yaml for the measured displacement and calibrated per case; the
  inverse compensator runs the (uncalibrated) design model inside the controller, with
  the gains of control.inverse_pi; MPC runs it (uncalibrated) as its observer and
  prediction model, with the settings of control.mpc; hybrid_ltv adds to the optimal
  input an LQG perturbation feedback designed along its trajectory on the (uncalibrated)
  design model (control.hybrid_ltv);
  the MPC perturbation loop (hybrid_mpc) plays the hybrid's calibrated optimal input and
  corrects the deviation from its nominal measurement by control.mpc's QP and observer on
  the design model linearized.
design: ../configs/oty77-rod.yaml
plant: ../configs/oty77-rig.yaml
design_overrides:
  ocp: {output: measurement}
  control: {pi: {K_P_V_per_ppm: 0.0108, integral_time_s: 30.0}}   # as table3.yaml
controllers: [pi, open_loop, hybrid, inverse_pi, mpc, hybrid_mpc, hybrid_ltv]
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
real_time: {repeats: 3}          # compute_us, period_us, real_time in every table
settings:
  # The issue asks for 30 um rms; its peaks (near 110 um, crest factor 3.7) are beyond
  # the actuator within its 4.8 A current peak: the design's own optimal solve over 50 ms
  # predicts 5.1 % at 30 um rms, 2.1 % at 20 um (both with the current at its bound) and
  # 3e-7 % at 10 um rms, whose peaks (about 37 um) are Table 3's 30 um stroke. 0.1 s of
  # signal, 10 Hz between the multisine's lines (96 lines in the band).
  - name: online_random
    description: >
      A band-limited random reference (random-phase multisine, 50-1000 Hz, 10 um rms,
      0.1 s, 5 ms fade-in), revealed to the loop one sample ahead.
    online: true
    cases:
      - random: {band_Hz: [50, 1000], rms_m: 10.0e-6, duration_s: 0.1, fade_in_s: 0.005, seed: 0}
  # The load's size: 110.5 N is 3 um on the rig's static compliance (2.715e-8 m/N,
  # plant.structure.static_compliance of oty77-rig.yaml), 10 % of the reference's 30 um
  # amplitude; at 200 Hz the structure's compliance is within 0.22 % of the static one
  # (first mode near 4 kHz), so the sine's open-loop effect is 3.0 um as well. The
  # reference is Table 3's 100 Hz case (42.5 ms): the step comes at 10 ms, once the loop
  # tracks; the sine starts with the reference. Their solves are the 100 Hz case's.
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
