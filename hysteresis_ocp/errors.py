"""Errors that reach a user as one line (no traceback) and a non-zero exit code."""
from __future__ import annotations

from .config.loader import ConfigError
from .plant.actuator import ModelRangeError


class InputError(ValueError):
    """A bad argument or data file; the message names it and what is allowed."""


USER_ERRORS = (ConfigError, InputError, ModelRangeError)
