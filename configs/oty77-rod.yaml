# The OTY77 with the distributed rod (eqs. 10-13) instead of the lumped oscillator:
# its first longitudinal mode, near 4 kHz, is the resonance of the paper's Figure 6.
# Parameters and their sources: docs/model.md ("Distributed rod").
extends: oty77.yaml
name: oty77-rod
description: OTY77 with the finite-element rod; first longitudinal mode near 4.1 kHz.

force:
  a1_N_per_A_m: 127.1           # 65.4 * (E A / l) / k_lumped: same static stroke per A/m

structure:
  model: rod
  rod:
    youngs_modulus_Pa: 30.0e9   # Terfenol-D at bias (model-notes section 3)
    density_kg_per_m3: 9250     # Terfenol-D
    damping_Pa_s: 2.3e5         # Kelvin-Voigt: first-mode damping ratio about 0.1
    tip_stiffness_N_per_m: 0.0
    tip_damping_N_s_per_m: 0.0
    tip_mass_kg: 0.013          # Table 2's effective mass as the load at the tip
    n_elements: 20
    modes: 2                    # the 2 lowest modes + static shape: 6 states, not 40 (docs/model.md)
