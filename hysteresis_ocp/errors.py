"""Errors that reach a user as one line (no traceback) and a non-zero exit code."""
from __future__ import annotations

from .config.loader import ConfigError
from .plant.actuator import CoilSolveError, ModelRangeError


class InputError(ValueError):
    """A bad argument or data file; the message names it and what is allowed."""


USER_ERRORS = (ConfigError, InputError, ModelRangeError, CoilSolveError)


def check_frequency(freq: float, sample_rate: float, option: str = "--freq") -> None:
    """A sine frequency the rig can represent: above 0, below its Nyquist frequency."""
    nyquist = sample_rate / 2
    if not 0 < freq < nyquist:
        raise InputError(f"{option} {freq:g}: must be > 0 and below the Nyquist frequency "
                         f"{nyquist:g} Hz of the {sample_rate:g} Hz rig")
