"""The distributed rod (configs/oty77-rod.yaml) against the lumped Table 2 oscillator.

Run:  python experiments/rod_vs_lumped.py

Prints the rod's first mode, its compliance peak and height above the static
compliance, and the ratio of the two compliances (each normalized by its static value).
"""
import numpy as np

from hysteresis_ocp.config import load_config
from hysteresis_ocp.plant.structure import first_mode_Hz, static_compliance, structure_state_space

rod = structure_state_space(load_config("oty77-rod.yaml"))
lumped = structure_state_space(load_config("oty77.yaml"))
f = np.linspace(100, 8000, 7901)
G = np.abs(rod.frequency_response(f))
print(f"first mode {first_mode_Hz(rod):.1f} Hz; peak {f[np.argmax(G)]:.0f} Hz, "
      f"{20 * np.log10(G.max() / static_compliance(rod)):.1f} dB above static")
print("f (Hz)   |rod/lumped|   phase (deg)")
for fk in (100, 300, 500, 1000, 2000, 4000):
    ratio = (rod.frequency_response(fk)[0] / static_compliance(rod)) / (
        lumped.frequency_response(fk)[0] / static_compliance(lumped))
    print(f"{fk:6d}   {abs(ratio):12.3f}   {np.degrees(np.angle(ratio)):11.1f}")
