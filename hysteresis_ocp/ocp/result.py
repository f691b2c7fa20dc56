"""What a solve returns: arrays, status and statistics."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class OCPResult:
    """Solution of a tracking problem (SI units; u[k] is held over (t[k], t[k+1]]).

    ``success`` is IPOPT's own verdict; ``status`` its return status. A result whose
    success is False must not be used as a control."""

    t: np.ndarray
    u: np.ndarray              # DAC volts, N values
    i: np.ndarray              # coil current at t[k], A (N + 1)
    H: np.ndarray              # field at t[k], A/m
    y: np.ndarray              # predicted displacement relative to the remnant, m
    reference: np.ndarray      # m
    status: str
    success: bool
    iterations: int
    cost: float
    build_s: float
    solve_s: float
    percent_rms_error: float
    method: str = "direct multiple shooting (IPOPT)"
    stats: dict = field(default_factory=dict, repr=False)
    warm: dict = field(default_factory=dict, repr=False)   # primal/dual for warm starts
