"""Tracking-error measures shared by the optimizer, the controllers and the experiments."""
from __future__ import annotations

import numpy as np


def percent_rms_error(y: np.ndarray, r: np.ndarray) -> float:
    """Eq. (35) with the square root: 100 sqrt(mean(e^2)) / (max y - min y), e = y - r."""
    e = np.asarray(y) - np.asarray(r)
    return float(100 * np.sqrt(np.mean(e**2)) / np.ptp(y))


def rms_difference_of_range(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of a - b over the range (max - min) of b: how far one solver's signal is from
    another's, as a fraction of the signal's swing (eq. (35) with b as the output)."""
    return percent_rms_error(b, a) / 100
