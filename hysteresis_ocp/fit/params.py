"""Fitted parameters: config key paths, how each is scaled, and how values go back into
a config.

A parameter is named by its key path in the config (``force.a1_N_per_A_m``). Which keys
a config may fit is its plant type's ``Plant.fittable`` (``plant.fittable.Fittable``:
scaling, bounds, the condition under which the key exists). Positive quantities are
fitted in log(value / start): positivity holds by construction, and a relative change
means the same in every parameter, so parameters of very different magnitude (1e-4 s
next to 2e7 N/m) are fitted together. Signed quantities are fitted as (value - start) /
scale with the scale the plant type gives. Bounds: the type's (by default a log
parameter may move by a factor of at most 100 from its start, a signed one by 100 scales).
"""
from __future__ import annotations

import math

from ..config.loader import validate_config
from ..config.schema import PlantConfig
from ..errors import InputError
from ..plant import PLANTS
from ..plant.actuator import FITTABLE as CATALOGUE   # the magnetostrictive actuator's
from ..plant.fittable import Fittable as Spec

# what a calibration fits by default: the displacement scale (eq. 11's force coefficient)
SCALE_PARAMS = ("force.a1_N_per_A_m",)


def catalogue_of(cfg: PlantConfig) -> dict[str, Spec]:
    """The fittable keys of the config's plant type (``Plant.fittable``)."""
    plant = PLANTS.get(getattr(cfg, "type", None))
    return dict(plant.fittable) if plant is not None else {}


def _lookup(cfg: PlantConfig, path: str):
    obj = cfg
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def get_value(cfg: PlantConfig, path: str) -> float:
    return float(_lookup(cfg, path))


def with_values(cfg: PlantConfig, values: dict[str, float], source: str = "<fit>") -> PlantConfig:
    """cfg with the given key paths set, validated like any config."""
    data = cfg.model_dump()
    for path, v in values.items():
        d = data
        *head, last = path.split(".")
        for part in head:
            d = d[part]
        d[last] = float(v)
    return validate_config(data, source)


def _condition_holds(cfg: PlantConfig, cond: str) -> bool:
    """'' (always), 'key.path=value' or 'key.path=set' (not null)."""
    if not cond:
        return True
    path, val = cond.split("=")
    obj = _lookup(cfg, path)
    return obj is not None if val == "set" else str(obj) == val


class Parameters:
    """The chosen parameters of a start config: names, specs, start values, and the map
    between fit coordinates p (log or scaled, 0 at the start) and config values."""

    def __init__(self, cfg: PlantConfig, names: list[str]):
        catalogue = catalogue_of(cfg)
        if not catalogue:
            raise InputError(f"params: plant type {cfg.type!r} declares no fittable "
                             "parameters (Plant.fittable)")
        allowed = f"allowed: {', '.join(catalogue)} (plant type {cfg.type})"
        if not names:
            raise InputError(f"params: name at least one parameter; {allowed}")
        seen = set()
        for name in names:
            if name not in catalogue:
                raise InputError(f"params: unknown parameter '{name}'; {allowed}")
            if name in seen:
                raise InputError(f"params: '{name}' is named twice")
            seen.add(name)
            spec = catalogue[name]
            if not _condition_holds(cfg, spec.needs):
                need = spec.needs.replace("=set", " set, not null")
                raise InputError(f"params {name}: not in this config (needs {need})")
            if spec.kind == "log" and not get_value(cfg, name) > 0:
                raise InputError(f"params {name}: start value {get_value(cfg, name):g} must "
                                 "be > 0 (fitted as a logarithm)")
        self.cfg = cfg
        self.names = list(names)
        self.specs = [catalogue[n] for n in names]
        self.start = [get_value(cfg, n) for n in names]
        self.scales = [s.scale(cfg) if s.kind == "lin" else None for s in self.specs]

    def __len__(self) -> int:
        return len(self.names)

    def value(self, j: int, p: float) -> float:
        if self.specs[j].kind == "log":
            return self.start[j] * math.exp(p)
        return self.start[j] + self.scales[j] * p

    def coordinate(self, j: int, value: float) -> float:
        if self.specs[j].kind == "log":
            return math.log(value / self.start[j])
        return (value - self.start[j]) / self.scales[j]

    def values(self, p) -> dict[str, float]:
        return {n: self.value(j, float(pj)) for j, (n, pj) in enumerate(zip(self.names, p))}

    def config(self, p, source: str = "<fit>") -> PlantConfig:
        return with_values(self.cfg, self.values(p), source)

    @property
    def bounds(self):
        hi = [s.coordinate_bound for s in self.specs]
        return [-b for b in hi], hi
