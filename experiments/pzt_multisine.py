"""The identification input of experiments/pzt_table_fit.yaml: an odd multisine DAC
command for the piezo stack's rig, written as a CSV that ``hocp simulate --input``
plays (docs/actuators.md, "Calibrated dynamics").

24 frequencies log-spaced from 50 Hz to 3 kHz, each rounded to an odd multiple of 10 Hz
(the 0.1 s period's odd harmonics: never a multiple of 100 Hz, so none at a frequency of
the table's references; 23 distinct lines, 50 Hz to 3.01 kHz), equal amplitudes, Schroeder phases (a low crest factor), scaled to
a 6 V peak (54 V at the stack about its bias, the range the table's references use);
2 periods at the rig's 10 kHz. Run:  python experiments/pzt_multisine.py OUT.csv
"""
import sys

import numpy as np

RATE_HZ, PERIOD_S, PERIODS, LINES, PEAK_V = 10_000, 0.1, 2, 24, 6.0


def multisine() -> tuple[np.ndarray, np.ndarray]:
    """(t_s, V_dac_V) of the identification input."""
    base = 1 / PERIOD_S
    wanted = np.geomspace(50.0, 3000.0, LINES) / base
    k = np.unique(2 * np.round((wanted - 1) / 2) + 1).astype(int)       # odd harmonics
    phases = -np.pi * np.arange(k.size) * (np.arange(k.size) + 1) / k.size   # Schroeder
    t = np.arange(int(round(PERIODS * PERIOD_S * RATE_HZ))) / RATE_HZ
    V = np.sin(2 * np.pi * base * np.outer(t, k) + phases).sum(axis=1)
    return t, PEAK_V * V / np.abs(V).max()


if __name__ == "__main__":
    t, V = multisine()
    np.savetxt(sys.argv[1], np.column_stack([t, V]), delimiter=",", header="t_s,V_dac_V",
               comments="", fmt="%.10g")
