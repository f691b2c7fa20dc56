"""What a plant type lets a parameter fit (``hysteresis_ocp.fit``) estimate: config key
paths, each with how it is scaled in the fit, its bounds and the config condition under
which it exists.

A plant type declares them as its ``Plant.fittable`` (a dict key path -> :class:`Fittable`);
the fit (``hysteresis_ocp.fit``) reads nothing else about the type. Positive quantities
are fitted in log(value / start), so positivity holds and a relative change means the
same in every parameter; signed ones as (value - start) / scale.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

DEFAULT_FACTOR = 100.0      # a log parameter moves by at most this factor from its start
DEFAULT_SCALES = 100.0      # a signed parameter by at most this many scales


@dataclass(frozen=True)
class Fittable:
    """One fittable config key.

    Parameters
    ----------
    kind : 'log' (positive) or 'lin' (signed).
    needs : the config condition under which the key exists: '' (always),
        'key.path=value' or 'key.path=set' (not null).
    scale : 'lin' only: a function of the start config giving the key's scale (its unit).
    voltage_only : the key changes only the current-voltage relation, not the displacement.
    bound : how far the fit may move the key: a factor (log) or a number of scales (lin);
        None: ``DEFAULT_FACTOR`` or ``DEFAULT_SCALES``.
    """

    kind: str
    needs: str = ""
    scale: object = None
    voltage_only: bool = False
    bound: float | None = None

    @property
    def coordinate_bound(self) -> float:
        """The bound in fit coordinates (log of the factor, or scales)."""
        if self.kind == "log":
            return math.log(self.bound or DEFAULT_FACTOR)
        return self.bound or DEFAULT_SCALES


__all__ = ["DEFAULT_FACTOR", "DEFAULT_SCALES", "Fittable"]
