"""Tracking-error measures shared by the optimizer, the controllers and the experiments."""
from __future__ import annotations

import numpy as np


def percent_rms_error(y: np.ndarray, r: np.ndarray) -> float:
    """Eq. (35) with the square root: 100 sqrt(mean(e^2)) / (max y - min y), e = y - r."""
    e = np.asarray(y) - np.asarray(r)
    return float(100 * np.sqrt(np.mean(e**2)) / np.ptp(y))
