"""Experiment sweeps: controllers x cases x config-key combinations, run on the virtual rig.

An experiment file (YAML, see docs/experiments.md) names a design config (what the
optimizer and the PI design know) and a plant config (the rig the controllers run on),
the controllers, the cases (frequency, optionally periods and amplitude; or a
band-limited random reference), optionally a cartesian sweep over any config keys
(``design.<key path>`` or ``plant.<key path>``), and optionally settings: more cases run
with the reference revealed online or a load on the rig, each with its own tables.

A unit is one case with one key combination: the optimal open-loop input on the design
model (if any controller needs it), then every controller on the plant, all with the same
seeded noise. Units whose solve would be the same (they differ only in the PI gains,
``design.control``, or in plant keys) form a group that solves once, in one process;
groups run in parallel processes (``executors``). With ``draws`` (``draws.py``) every
case runs on each drawn plant, a job per plant, the solves kept in each worker. With
``calibration`` the solve is followed by the plant's open-loop recording of its input, a
calibration of the design on it and a second solve on the calibrated design
(``calibration.py``). Each unit writes its files and, last, ``unit.json``. A unit whose ``unit.json`` says done is skipped when the sweep is started again; a unit that
fails records its reason there and is tried again.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
import time
import traceback
from collections import OrderedDict
from contextlib import nullcontext
from pathlib import Path
from typing import Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ..config.loader import (ConfigError, at_key_path, deep_merge, format_validation_error,
                             import_plant_type, override_config, read_config_data, read_yaml,
                             resolve_config_path, validate_config)
from ..config.schema import PlantConfig
from ..control.closed_loop import ClosedLoop
from ..control.controllers import CONTROLLERS
from ..control.controllers import controller as find_controller
from ..errors import InputError, check_amplitude, check_frequency, sample_count
from ..fit import Parameters
from ..ocp import tracking_problem
from ..ocp.continuation import solve_with_continuation, stage_configs
from ..ocp.methods import transcribe
from ..ocp.windows import solve_tracking
from ..plant import build_plant
from ..plant.base import PLANTS, sensor_noise
from ..control.references import band_limited_reference
from ..control.timing import time_command
from ..plugins import load_plugins
from .. import io
from . import executors
from .draws import MAX_DRAWS, DrawsSpec, centers, draw
from .executors import OpenGate
from .tables import read_record, write_atomically
from .calibration import (DEFAULT_PARAMS, calibrate, output_scale, recording_columns,
                          recording_of)

NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


def _checked_name(v: str, names: str) -> str:
    if not NAME.match(v):
        raise ValueError(f"letters, digits, '_', '-', '.' only (it names {names})")
    return v


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class RandomReference(_Spec):
    """A band-limited random reference (``control.references.band_limited_reference``)."""

    band_Hz: list[float] = Field([50.0, 1000.0], min_length=2, max_length=2,
                                 description="[low, high], 0 < low < high < Nyquist")
    rms_m: float = Field(30e-6, gt=0, le=1e-3, description="RMS over the record, m")
    duration_s: float = Field(0.1, gt=0, le=10, description="the record's length, s")
    fade_in_s: float = Field(0.005, ge=0, description="raised-cosine fade-in, s "
                             "(within duration_s)")
    seed: int = Field(0, ge=0, description="seeds the phases")

    @field_validator("band_Hz")
    @classmethod
    def _band(cls, v):
        if not 0 < v[0] < v[1]:
            raise ValueError(f"[{v[0]:g}, {v[1]:g}]: needs 0 < low < high")
        return v

    def label(self) -> str:
        return (f"random{self.band_Hz[0]:g}-{self.band_Hz[1]:g}Hz-{self.rms_m * 1e6:g}um"
                f"-{self.duration_s * 1e3:g}ms-seed{self.seed}")


class Case(_Spec):
    frequency_Hz: Optional[float] = Field(None, gt=0, description="a sine reference; or random")
    periods: Optional[float] = Field(None, gt=0, description="default: reference.periods")
    amplitude_m: Optional[float] = Field(None, gt=0, description="default: reference.amplitude_m")
    random: Optional[RandomReference] = Field(
        None, description="a band-limited random reference instead of a sine")

    @model_validator(mode="after")
    def _one_reference(self):
        if (self.frequency_Hz is None) == (self.random is None):
            raise ValueError("each case needs one of frequency_Hz (a sine) and random (a "
                             "band-limited random reference)")
        if self.random is not None and (self.periods or self.amplitude_m):
            raise ValueError("periods and amplitude_m: only with frequency_Hz (a random "
                             "reference has duration_s and rms_m)")
        return self


class DisturbanceSpec(_Spec):
    """A load on the plant's disturbance input (``Plant.disturbances``; the package's
    plants: the tip force F_load_N, N, along the displacement), unknown to the design."""

    kind: Literal["step", "sine"]
    amplitude_N: float = Field(description="the step's size or the sine's amplitude, N; "
                               "|value| at most 1e4")
    start_s: float = Field(0.0, ge=0, description="when it starts, s after the reference's "
                           "start (zero before, the lead-in included)")
    frequency_Hz: Optional[float] = Field(None, gt=0, description="kind sine: its frequency "
                                          "(below the rig's Nyquist frequency)")
    input: Optional[str] = Field(None, description="the plant's disturbance input (default "
                                 "its first)")

    @model_validator(mode="after")
    def _kind(self):
        if not 0 < abs(self.amplitude_N) <= 1e4:
            raise ValueError(f"amplitude_N {self.amplitude_N:g}: must be nonzero and at most "
                             "1e4 N in size")
        if (self.kind == "sine") != (self.frequency_Hz is not None):
            raise ValueError("frequency_Hz: needed with kind sine, only with it")
        return self

    def samples(self, lead: int, n: int, dt: float) -> np.ndarray:
        """The load at the drive's samples (lead-in first, then the reference's n), N,
        held over each sample."""
        t = dt * (np.arange(lead + n) - lead) - self.start_s
        on = t >= -1e-12
        if self.kind == "step":
            return np.where(on, self.amplitude_N, 0.0)
        return np.where(on, self.amplitude_N * np.sin(2 * np.pi * self.frequency_Hz * t), 0.0)


class SettingSpec(_Spec):
    """Cases run under other conditions, with tables and figures of their own."""

    name: str
    description: str = ""
    cases: list[Case] = Field(min_length=1)
    online: bool = Field(False, description="the reference revealed one sample ahead only "
                         "(ClosedLoop.run(online=True))")
    disturbance: Optional[DisturbanceSpec] = None

    @field_validator("name")
    @classmethod
    def _name(cls, v):
        return _checked_name(v, "tables and runs")


class RealTimeSpec(_Spec):
    """Time each controller's command on its run's inputs (``control.timing``)."""

    repeats: int = Field(3, ge=1, le=100, description="passes over each run's samples")


class ReferenceSpec(_Spec):
    amplitude_m: float = Field(30e-6, gt=0)
    periods: float = Field(4.25, gt=0)


class CalibrationSpec(_Spec):
    """Calibrate the design on the plant in each case's operating regime before the final
    solve (``experiment.calibration``; docs/experiments.md)."""

    method: Literal["output_scale", "fit"] = Field(
        "output_scale", description="output_scale: the force coefficients scaled to the "
        "recorded displacement, the model driven by the recorded DAC command (closed "
        "form); fit: hocp fit's least squares of `params` (the magnetostrictive actuator's model "
        "driven by the recorded current; another plant type's own plant driven by the "
        "recorded DAC command)")
    params: Optional[list[str]] = Field(
        None, min_length=1, description="method fit: config key paths to fit (hocp fit "
        "--params; default its displacement scale, as hocp fit's)")
    voltage: bool = Field(False, description="method fit: also fit the current-voltage "
                          "relation (hocp fit without --no-voltage)")
    max_evaluations: int = Field(60, ge=1, le=10000, description="method fit: per "
                                 "least-squares pass")
    hessian: Literal["gauss-newton", "exact"] = Field(
        "exact", description="Hessian of the solve on the fitted design, warm from the "
        "uncalibrated optimum: exact (Newton near a solution: 3-6 iterations on Table 3's "
        "cases, fewer and steadier than Gauss-Newton's) or gauss-newton")

    @model_validator(mode="after")
    def _fit_options(self):
        if self.method != "fit":       # (compared with the defaults: dumps carry them all)
            for key in ("params", "voltage", "max_evaluations"):
                if getattr(self, key) != type(self).model_fields[key].default:
                    raise ValueError(f"{key}: only with method: fit")
        return self

    @property
    def fit_params(self) -> list[str]:
        return list(self.params or DEFAULT_PARAMS)


class ExperimentSpec(_Spec):
    """An experiment file, validated."""

    name: str
    description: str = ""
    design: str = Field(description="design config: a path (relative to the experiment "
                        "file) or a packaged name")
    plant: str = Field(description="plant (rig) config, likewise")
    design_overrides: dict = Field(default_factory=dict)
    plant_overrides: dict = Field(default_factory=dict)
    controllers: list[str] = Field(min_length=1, description="controllers by name "
                                   "(control.controllers: pi, open_loop, hybrid, ...)")
    reference: ReferenceSpec = ReferenceSpec()
    cases: list[Case] = Field(min_length=1)
    sweep: dict[str, list] = Field(default_factory=dict, description="config key path "
                                   "(design.* or plant.*) -> values; cartesian product")
    calibration: Optional[CalibrationSpec] = Field(
        None, description="identify the design on the plant per case, then solve again")
    draws: Optional[DrawsSpec] = Field(
        None, description="run every case on plants drawn from parameter uncertainties")
    settings: list[SettingSpec] = Field(
        default_factory=list, description="more cases under other conditions (an online "
        "reference, a load), a table each")
    real_time: Optional[RealTimeSpec] = Field(
        None, description="measure each controller's compute per update against its period")
    error_on: Literal["measurement", "displacement"] = "measurement"
    noise_seed: int = Field(0, ge=0, description="seed of the per-unit ADC noise streams")
    paper: dict[str, dict[float, float]] = Field(
        default_factory=dict, description="controller -> frequency -> published percent "
        "RMS error, shown beside the results")

    @field_validator("name")
    @classmethod
    def _name(cls, v):
        return _checked_name(v, "the results folder")

    @field_validator("paper")
    @classmethod
    def _paper(cls, v):
        for k in v:
            if k not in CONTROLLERS:
                raise ValueError(f"{k!r}: not a controller (allowed: {', '.join(CONTROLLERS)})")
        return v

    @field_validator("controllers")
    @classmethod
    def _unique(cls, v):
        if len(set(v)) != len(v):
            raise ValueError("each controller once")
        for k in v:
            if k not in CONTROLLERS:
                raise ValueError(f"{k!r}: not a controller (allowed: {', '.join(CONTROLLERS)})")
        return v

    @field_validator("sweep")
    @classmethod
    def _keys(cls, v):
        for k, vals in v.items():
            if not re.match(r"^(design|plant)\.[A-Za-z0-9_]+(\.[A-Za-z0-9_]+)*$", k):
                raise ValueError(f"{k!r}: keys are design.<key path> or plant.<key path>")
            if not vals:
                raise ValueError(f"{k!r}: needs at least one value")
            if ".ocp.reference." in k or k.startswith("plant.ocp.") or k.startswith("plant.control."):
                raise ValueError(f"{k!r}: has no effect here (the cases set the reference; the "
                                 "optimizer and the PI gains use the design config)")
        return v

    @model_validator(mode="after")
    def _drawn_not_swept(self):
        both = sorted(set(self.sweep) & set(self.draws.keys if self.draws else ()))
        if both:
            raise ValueError(f"draws.keys: {both[0]!r} is swept too; draw or sweep it")
        names = [s.name for s in self.settings]
        if len(set(names)) != len(names):
            raise ValueError("settings: each name once")
        if self.settings and self.draws is not None:
            raise ValueError("settings: not with draws")
        if self.draws is not None and any(c.random for c in self.cases):
            raise ValueError("cases: random: not with draws")
        return self


def _check_case(u: dict, design: PlantConfig, plant: PlantConfig, where: str) -> None:
    """A unit's reference and load, refused with the key that is out of range."""
    rate = design.rig.sample_rate_Hz
    if u.get("reference") is None:
        check_frequency(u["frequency_Hz"], rate, f"{where}: frequency_Hz")
        sample_count(u["periods"], u["frequency_Hz"], 1.0 / rate, f"{where}: periods")
        check_amplitude(u["amplitude_m"], 1.0, plant.geometry.length_m,
                        f"{where}: amplitude_m", "m")
    else:
        if len(stage_configs(design)) > 1:
            raise ConfigError(f"{where}: random: a design with continuation stages (ocp."
                              "continuation_widths_A_per_m) solves sine references only")
        try:
            r = case_reference(u, 1.0 / rate)
        except InputError as exc:
            raise ConfigError(f"{where}: random: {exc}") from None
        check_amplitude(float(np.max(np.abs(r))), 1.0, plant.geometry.length_m,
                        f"{where}: random: its peak (m)", "m")
    d = u.get("disturbance")
    if d is None:
        return
    inputs = PLANTS[plant.type].disturbances if plant.type in PLANTS else ()
    if not inputs:
        raise ConfigError(f"{where}: disturbance: plant type {plant.type!r} has no "
                          "disturbance input")
    if d["input"] is not None and d["input"] not in inputs:
        raise ConfigError(f"{where}: disturbance.input {d['input']!r}: must be one of "
                          f"{', '.join(inputs)}")
    if d["kind"] == "sine":
        check_frequency(d["frequency_Hz"], rate, f"{where}: disturbance.frequency_Hz")
    length = case_duration(u, 1.0 / rate)
    if d["start_s"] >= length:
        raise ConfigError(f"{where}: disturbance.start_s {d['start_s']:g}: must be before "
                          f"the reference ends ({length:g} s)")


def case_reference(unit: dict, dt: float) -> np.ndarray:
    """A unit's random reference (``band_limited_reference``; None for a sine case)."""
    c = unit.get("reference")
    if c is None:
        return None
    return band_limited_reference(dt, c["duration_s"], c["band_Hz"], c["rms_m"], c["seed"],
                                  c["fade_in_s"])


def case_duration(unit: dict, dt: float) -> float:
    """How long a unit's reference lasts, s."""
    if unit.get("reference") is not None:
        return dt * round(unit["reference"]["duration_s"] / dt)
    return dt * sample_count(unit["periods"], unit["frequency_Hz"], dt)


def disturbance_of(unit: dict, plant_inputs: tuple, lead: int, n: int, dt: float):
    """A unit's load as ``ClosedLoop.run(disturbance=)`` takes it ((inputs, lead + n),
    N), or None."""
    d = unit.get("disturbance")
    if d is None:
        return None
    out = np.zeros((len(plant_inputs), lead + n))
    out[plant_inputs.index(d["input"] or plant_inputs[0])] = DisturbanceSpec(**d).samples(
        lead, n, dt)
    return out


def _id_value(v) -> str:
    """A swept value as part of a run's folder name: as written, or, if long, its first
    24 characters and a hash of the rest (folder names have a length limit)."""
    text = str(v)
    if len(text) <= 32:
        return text
    return f"{text[:24]}~{hashlib.sha256(text.encode()).hexdigest()[:7]}"


# cases (cases x swept combinations) a file may expand to unless --max-cases lifts it:
# each is a simulation and a solve of seconds to minutes, and every one is validated up
# front, before the first runs
MAX_CASES = 1000


class Experiment:
    """A validated experiment: its spec, where it came from, and its units of work."""

    def __init__(self, spec: ExperimentSpec, source: Path, max_cases: int | None = None):
        self.spec, self.source = spec, source
        self._bases: dict[str, tuple[Path, dict]] = {}
        self.units = self._units(max_cases)

    @classmethod
    def load(cls, path: str | Path, max_cases: int | None = MAX_CASES) -> "Experiment":
        path = Path(path)
        data = read_yaml(path)
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a mapping of experiment keys")
        _import_plant_types(data, path)
        try:
            spec = ExperimentSpec.model_validate(data)
        except ValidationError as err:
            raise ConfigError(format_validation_error(str(path), err, ExperimentSpec)) from None
        return cls.from_spec(spec, path, max_cases)

    @classmethod
    def from_spec(cls, spec: ExperimentSpec, path: Path,
                  max_cases: int | None = MAX_CASES) -> "Experiment":
        exp = cls(spec, path, max_cases)
        dumps = []
        for u in exp.units:                  # every config of every unit is valid, up front
            design, plant = exp.configs(u)
            rates = design.rig.sample_rate_Hz, plant.rig.sample_rate_Hz
            if rates[0] != rates[1]:
                raise ConfigError(f"{path}: design and plant rig.sample_rate_Hz differ "
                                  f"({rates[0]:g} and {rates[1]:g} Hz); they must be equal")
            _check_case(u, design, plant, f"{path}: cases ({u['id']})")
            if any(find_controller(c).feedforward for c in spec.controllers):
                stage_configs(design)        # a design kernel the optimizer can take
            if spec.calibration is not None:
                if not any(find_controller(c).feedforward for c in spec.controllers):
                    raise ConfigError(f"{path}: calibration: fits the rig's response to the "
                                      "optimal input; list open_loop or hybrid in controllers")
                try:
                    if spec.calibration.method == "fit":
                        Parameters(design, spec.calibration.fit_params)
                except InputError as exc:
                    raise ConfigError(f"{path}: calibration.params: "
                                      + str(exc).removeprefix("params").lstrip(": ")) from None
            dumps.append([design.model_dump(), plant.model_dump()])
        exp._dumps = dumps
        # a calibrated solve depends on the plant too (it is fitted to the plant's response)
        exp._solve_keys = {u["id"]: _solve_key(d[0], u, d[1] if spec.calibration else None)
                           for u, d in zip(exp.units, dumps)}
        exp._leaders = {}
        for u in exp.units:
            exp._leaders.setdefault(exp._solve_keys[u["id"]], u["id"])
        return exp

    def group_leader(self, unit_id: str) -> str:
        """The first unit, in the experiment's order, that shares this unit's solve
        (``hocp run`` passes it to the workers as ``unit["leader"]``: a calibration
        records with its noise, whichever unit of the group runs first)."""
        return self._leaders[self._solve_keys[unit_id]]

    def groups(self, units: list[dict]) -> list[list[dict]]:
        """``units`` split into the sweep's jobs, in their order: groups that share one
        optimal solve; with ``draws``, one per drawn plant."""
        out: dict[str, list[dict]] = {}
        for u in units:
            out.setdefault(self._job_key(u), []).append(u)
        return list(out.values())

    def _job_key(self, unit: dict):
        """What puts units in one job: their solve; with ``draws``, their drawn plant
        (each plant is built, and its protocol run, once; the solves are kept per
        process, ``run_units(keep_solves=True)``)."""
        if self.spec.draws is not None:
            return json.dumps({k: v for k, v in unit["values"].items()
                               if not k.startswith("design.")}, sort_keys=True)
        return self._solve_keys[unit["id"]]

    @property
    def digest(self) -> str:
        """Identifies what the experiment computes: its validated content and the full
        design and plant config of every case (an edited config file changes it)."""
        text = json.dumps([self.spec.model_dump(), self._dumps], sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def _units(self, max_cases: int | None = None) -> list[dict]:
        s = self.spec
        keys = list(s.sweep)
        groups = [(None, s.cases)] + [(st, st.cases) for st in s.settings]
        n = sum(len(c) for _, c in groups) * math.prod(len(v) for v in s.sweep.values())
        if max_cases is not None and n > max_cases:
            sizes = " x ".join(str(len(v)) for v in [[c for _, g in groups for c in g],
                                                     *s.sweep.values()])
            raise ConfigError(f"{self.source}: {n} cases ({sizes}); at most {max_cases} "
                              f"unless --max-cases {n} lifts the cap")
        combos = list(itertools.product(*(s.sweep[k] for k in keys))) or [()]
        units = []
        for setting, cases in groups:
            for case in cases:
                for combo in combos:
                    units.append(self._unit(setting, case, dict(zip(keys, combo))))
        if s.draws is not None:
            units = self._drawn(units)
        ids = [u["id"] for u in units]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"{self.source}: cases: two runs would share the name "
                              f"{next(i for i in ids if ids.count(i) > 1)!r}")
        return units

    def _unit(self, setting: SettingSpec | None, case: Case, values: dict) -> dict:
        """One case with one swept combination: its name (a setting's prefixed with the
        setting's name), its reference and, in a setting, its conditions."""
        s = self.spec
        swept = [f"{k.split('.')[-1]}={_id_value(v)}" for k, v in values.items()]
        if case.random is not None:
            parts = [case.random.label()] + swept
            unit = {"frequency_Hz": None, "periods": None, "amplitude_m": None,
                    "reference": case.random.model_dump()}
        else:
            periods = case.periods or s.reference.periods
            amplitude = case.amplitude_m or s.reference.amplitude_m
            parts = [f"{case.frequency_Hz:g}Hz"] + swept
            if case.periods or case.amplitude_m:
                parts.insert(1, f"{periods:g}p-{amplitude * 1e6:g}um")
            unit = {"frequency_Hz": case.frequency_Hz, "periods": periods,
                    "amplitude_m": amplitude}
        if setting is not None:
            parts.insert(0, setting.name)
            unit.update(setting=setting.name, online=setting.online,
                        disturbance=setting.disturbance.model_dump() if setting.disturbance
                        else None)
        return {"id": "_".join(parts).replace("/", "-"), **unit, "values": values}

    def _drawn(self, units: list[dict]) -> list[dict]:
        """Each unit on every drawn plant (``draws``): ``values`` gains ``draw`` (the
        index) and the drawn key values; the id ``_draw<index, 4 digits>``."""
        d = self.spec.draws
        try:
            center = centers(d, self._config("design", {"id": "", "values": {}}).model_dump(),
                             str(self.source))
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        plants = [draw(d, center, i) for i in range(d.count)]
        # one width for any count: a run's name seeds its noise (_unit_noise), so draw i
        # is the same run whatever the count
        width = len(str(MAX_DRAWS - 1))
        return [{**u, "id": f"{u['id']}_draw{i:0{width}d}",
                 "values": {**u["values"], "draw": i, **plants[i]}}
                for u in units for i in range(d.count)]

    def _base(self, which: str) -> tuple[Path, dict]:
        """The design or plant config file and its data with the file's overrides, read
        once per experiment (a sweep's cases differ only in their values)."""
        if which not in self._bases:
            s = self.spec
            name = getattr(s, which)
            path = Path(name) if Path(name).is_absolute() else self.source.parent / name
            path = resolve_config_path(path if path.exists() else name)
            self._bases[which] = path, deep_merge(read_config_data(path),
                                                  getattr(s, f"{which}_overrides"))
        return self._bases[which]

    def _config(self, which: str, unit: dict) -> PlantConfig:
        path, data = self._base(which)
        for key, value in unit["values"].items():
            head, _, rest = key.partition(".")
            if head == which:
                data = deep_merge(data, at_key_path(rest, value))
        return validate_config(data, f"{self.source}: {which} ({path.name}"
                               f"{', ' + unit['id'] if unit['values'] else ''})")

    def configs(self, unit: dict) -> tuple[PlantConfig, PlantConfig]:
        return self._config("design", unit), self._config("plant", unit)


# --- one unit, in a worker process ---------------------------------------------------------
# a worker's actuators by config, and (``run_units(keep_solves=True)``) its groups'
# solves: the most recently used, so that a worker running many plants (draws) keeps a
# few in memory, not all
_CACHE: OrderedDict[str, object] = OrderedDict()
_SOLVES: OrderedDict[tuple, dict] = OrderedDict()
KEPT = 16


def _cached(key: str, build, cache: OrderedDict = _CACHE):
    if key not in cache:
        cache[key] = build()
        while len(cache) > KEPT:
            cache.popitem(last=False)
    cache.move_to_end(key)
    return cache[key]


def _import_plant_types(data: dict, path: Path) -> None:
    """Import the modules of the design's and plant's types if they come from outside
    the package, so that the controllers they register can be named in the file. A
    config that cannot be read here is reported when it is validated."""
    for which in ("design", "plant"):
        name = data.get(which)
        if not isinstance(name, str):
            continue
        try:
            p = Path(name) if Path(name).is_absolute() else path.parent / name
            import_plant_type(read_config_data(resolve_config_path(p if p.exists() else name)))
        except ConfigError:
            pass


def _config_key(cfg: PlantConfig) -> str:
    return json.dumps(cfg.model_dump(), sort_keys=True, default=str)


def _solve_key(design_dump: dict, unit: dict, plant_dump: dict | None = None) -> str:
    """What a unit's tracking problem and optimal solve depend on: the design config
    except its feedback gains (``control``), the case, and, with a calibration, the
    plant config (the calibrated solve is fitted to the plant's recorded response)."""
    design = {k: v for k, v in design_dump.items() if k != "control"}
    key = [design, unit["frequency_Hz"], unit["periods"], unit["amplitude_m"], plant_dump]
    if unit.get("reference") is not None:
        key.append(unit["reference"])
    return json.dumps(key, sort_keys=True, default=str)


def run_cases(exp: Experiment, units: list[dict], runs: Path,
              executor: "str | executors.Executor" = "local", workers: int | None = None,
              scheduler: str | None = None, on_record=None, waiting=nullcontext) -> dict[str, dict]:
    """Run ``units`` (of ``exp.units``) on an executor, each into ``runs/<id>/``.

    One job per group of units sharing a solve, or with ``draws`` per drawn plant
    (:meth:`Experiment.groups`), longest first. The workers are ended before it returns or raises: a KeyboardInterrupt or
    the executor's ``lost`` error (a worker lost for good) leaves the cases that
    finished recorded, and none recorded after it.

    Parameters
    ----------
    exp : Experiment
    units : list of dict
        The units to run (e.g. those not yet recorded as done).
    runs : Path
        The folder of the units' folders.
    executor : str or executors.Executor
        By name (``executors.EXECUTORS``: ``local``, ``dask``), or an executor, which
        this function shuts down.
    workers : int, optional
        With an executor by name: workers to start (default: the machine's cores).
    scheduler : str, optional
        With ``executor="dask"``: the cluster's scheduler address (default: a
        ``LocalCluster`` of ``workers`` workers).
    on_record : callable, optional
        Called with each unit's record as its job returns.
    waiting : callable, optional
        A context manager factory around the wait for the jobs (``hocp run``: where a
        signal interrupts).

    Returns
    -------
    dict
        The records returned, by unit id.
    """
    if isinstance(executor, str):
        executor = executors.executor(executor, workers or os.cpu_count() or 1, scheduler)
    for u in units:         # a calibration's recording noise: the group's, not the runner's
        u["leader"] = exp.group_leader(u["id"])
    # longest first (samples ~ periods / frequency), so that the workers end together
    groups = sorted(exp.groups(units), key=lambda g: -case_duration(g[0], 1.0))
    spec_data, records, completed = exp.spec.model_dump(), {}, False
    try:
        Path(runs).mkdir(parents=True, exist_ok=True)
        executor.check_folder(str(Path(runs).resolve()))
        # absolute paths: a cluster's workers need not share the working folder
        futures = [executor.submit(run_units, spec_data, str(Path(exp.source).resolve()), g,
                                   [str((Path(runs) / u["id"]).resolve()) for u in g],
                                   executor.gate, exp.spec.draws is not None,
                                   name=g[0]["id"])
                   for g in groups]
        with waiting():
            for f in executor.as_completed(futures):
                for rec in f.result():
                    records[rec["id"]] = rec
                    if on_record is not None:
                        on_record(rec)
        completed = True
    finally:
        executor.shutdown(terminate=not completed)
    return records


def run_units(spec_data: dict, source: str, units: list[dict], folders: list[str],
              gate=None, keep_solves: bool = False) -> list[dict]:
    """Run a job of units (``Experiment.groups``): of the units that share a solve (the
    same ``leader``), the first that needs it solves, the others reuse its problem and
    result; with ``keep_solves`` the solves are kept in the process for later jobs too
    (``draws``: a job per plant, each on every case). Returns the records in order;
    never raises. ``gate``: what the records are written through
    (``executors.Executor.gate``; default always open); a unit already recorded as done
    in its folder (by an earlier run of this job whose worker was lost) is not run again.
    In a worker process it first imports the plugins of its parent (HOCP_PLUGINS)."""
    load_plugins()          # a worker process: what HOCP_PLUGINS registers, as its parent
    spec_key = hashlib.sha256(json.dumps(spec_data, sort_keys=True, default=str).encode()).hexdigest()
    job: dict[str, dict] = {}
    out = []
    for u, f in zip(units, folders):
        done = read_record(Path(f), u)
        if done and done["status"] == "done":
            out.append(done)
            continue
        leader = u.get("leader", u["id"])
        if keep_solves:    # solved as the group's first unit, whichever unit solves
            shared = _cached((spec_key, source, leader), lambda: {"solved_in": leader}, _SOLVES)
        else:
            shared = job.setdefault(leader, {})
        out.append(run_unit(spec_data, source, u, f, shared, gate))
    return out


def _once(shared: dict, key: str, build):
    """``build()`` the first time for this group, its value (or its error, raised again)
    after that, so that a failing solve is not tried once per unit."""
    if key not in shared:
        try:
            shared[key] = build()
        except Exception as exc:     # noqa: BLE001 - re-raised for each unit
            shared[key] = exc
    if isinstance(shared[key], Exception):
        raise shared[key]
    return shared[key]


def _unit_noise(plant: PlantConfig, spec, unit_id: str, n: int) -> np.ndarray:
    """A unit's ADC noise (V, (2, n)): seeded by the plant's and the experiment's seeds
    and the unit's name, so that it does not depend on the order units run in."""
    seed = [plant.rig.noise.seed, spec.noise_seed,
            int(hashlib.sha256(unit_id.encode()).hexdigest()[:8], 16)]
    return sensor_noise(plant.rig.noise, n, np.random.default_rng(seed))


def _ocp_record(sol, solved_in: str) -> dict:
    """A solve's row of the tables (``unit.json``'s ``ocp``)."""
    return {"status": sol.status, "success": sol.success,
            "reference_achieved": sol.reference_achieved, "iterations": sol.iterations,
            "build_s": sol.build_s, "solve_s": sol.solve_s,
            "percent_rms_error_predicted": sol.percent_rms_error, "solved_in": solved_in}


def _nominal(problem, sol):
    """The solve's predicted measurement (``TrackingProblem.predicted_measurement``), or
    NaN for a solve that is not used."""
    return problem.predicted_measurement(sol) if sol.usable else np.full(sol.t.size, np.nan)


def _solve_design(design: PlantConfig, problem, unit: dict, warm=None):
    """(result, transcription or None): the optimal solve as the design config says
    (a continuation in the smoothing first, if it has stages), warm from ``warm`` =
    (result, transcription) of a problem of the same shape if given."""
    if len(stage_configs(design)) > 1:          # (sine references only: _check_case)
        return solve_with_continuation(design, unit["frequency_Hz"], unit["amplitude_m"],
                                       unit["periods"]).result, None
    if warm is not None and warm[1] is not None:     # (the transcription checks the shape)
        ms = transcribe(problem, scale_like=warm[1])
        return ms.solve(warm[0]), ms
    return solve_tracking(problem)


def _problem(design: PlantConfig, unit: dict, actuator):
    """A unit's tracking problem on ``design``: its sine, or its random reference (the
    optimizer's initial guess then a sine at the band's geometric centre)."""
    r = case_reference(unit, actuator.dt)
    if r is None:
        return tracking_problem(design, unit["frequency_Hz"], unit["amplitude_m"],
                                unit["periods"], actuator=actuator)
    band = unit["reference"]["band_Hz"]
    return tracking_problem(design, math.sqrt(band[0] * band[1]), actuator=actuator, reference=r)


def _solve(design: PlantConfig, problem, unit: dict, loop: ClosedLoop, spec, noise) -> dict:
    """A group's optimal solve: {"solution", "y_meas_nominal" (its predicted measurement,
    about which the hybrid feeds back), "solved_in"}, and with ``spec.calibration``
    the uncalibrated solve, the rig's open-loop run of it (the recording, with ``noise``:
    the group's first unit's, so that it is that unit's uncalibrated open-loop run and the
    same whichever unit of the group solves, as on a resumed sweep), the calibration,
    and the solve on the calibrated design ({"calibration": ...})."""
    sol, ms = _solve_design(design, problem, unit)
    out = {"solution": sol, "y_meas_nominal": _nominal(problem, sol), "solved_in": unit["id"]}
    c = spec.calibration
    if c is None or not sol.usable:
        return out
    lead = problem.lead_in
    run = loop.run(np.concatenate([sol.y[:lead], problem.reference]), sol.u,
                   controller="open_loop", noise=noise)
    if c.method == "output_scale":
        cal = output_scale(design, run, problem.actuator, problem.prepared.state)
    else:
        cal = calibrate(design, recording_of(run, f"{unit['id']} open loop"), c.fit_params,
                        use_voltage=c.voltage, max_evaluations=c.max_evaluations)
        if not cal.result.success:
            raise RuntimeError(f"calibration: the fit of {', '.join(c.fit_params)} did not "
                               f"converge ({cal.result.status})")
    if c.method == "output_scale" and ms is not None and not ms.field_route:
        # the design with its force scaled is the design's NLP with the output gain
        # (MultipleShooting.solve): no new transcription, and the first optimum is a
        # feasible start for it; its states are the scaled design's
        sol2 = ms.solve(sol, output_gain=cal.result.scale, hessian=c.hessian)
        problem2 = problem
    else:
        fitted = cal.design
        if c.hessian != fitted.ocp.hessian:
            fitted = override_config(fitted, [f"ocp.hessian={c.hessian}"])
        problem2 = _problem(fitted, unit, build_plant(fitted))
        sol2, _ = _solve_design(fitted, problem2, unit, warm=(sol, ms))
    summary = cal.summary()
    summary["uncalibrated_open_loop"] = run.percent_rms_error(spec.error_on == "measurement", lead)
    return {**out, "solution": sol2, "y_meas_nominal": _nominal(problem2, sol2), "calibration": {
        "nominal": sol, "nominal_y_meas": out["y_meas_nominal"], "summary": summary,
        "recording": recording_columns(run)}}


def run_unit(spec_data: dict, source: str, unit: dict, folder: str,
             shared: Optional[dict] = None, gate=None) -> dict:
    """Solve and run one unit; write its files into ``folder`` and return its record.
    ``shared``: the group's problem and solve, filled by the first unit that needs them.
    ``gate``: see :func:`record_unit`.

    Never raises: a failure is recorded (with its reason) in the returned record."""
    t0 = time.perf_counter()
    shared = {} if shared is None else shared
    out = Path(folder)
    record = {"id": unit["id"], "frequency_Hz": unit["frequency_Hz"], "periods": unit["periods"],
              "amplitude_m": unit["amplitude_m"], "values": unit["values"], "runs": {}}
    try:
        out.mkdir(parents=True, exist_ok=True)
        _import_plant_types(spec_data, Path(source))
        exp = Experiment(ExperimentSpec.model_validate(spec_data), Path(source))
        design, plant = exp.configs(unit)
        spec = exp.spec
        loop = _cached("plant" + _config_key(plant), lambda: ClosedLoop(build_plant(plant)))
        problem = _once(shared, "problem", lambda: _problem(
            design, unit, _cached("design" + _config_key(design), lambda: build_plant(design))))
        lead, r = problem.lead_in, problem.reference
        n = problem.N
        noise = _unit_noise(plant, spec, unit["id"], n)
        needs_ocp = any(find_controller(c).feedforward for c in spec.controllers)
        u_star = None
        if needs_ocp:
            solved = _once(shared, "solution", lambda: {**_solve(
                design, problem, unit, loop, spec,
                _unit_noise(plant, spec, unit.get("leader", unit["id"]), n)),
                "solved_in": shared.get("solved_in", unit["id"])})
            sol = solved["solution"]
            record["ocp"] = _ocp_record(sol, solved["solved_in"])
            io.write_table(out, "ocp", sol.columns(solved["y_meas_nominal"]))
            if "calibration" in solved:
                cal = solved["calibration"]
                record["calibration"] = {**cal["summary"], "uncalibrated_ocp": _ocp_record(
                    cal["nominal"], solved["solved_in"]), "uncalibrated": {}}
                io.write_table(out, "ocp_uncalibrated",
                               cal["nominal"].columns(cal["nominal_y_meas"]))
                io.write_table(out, "calibration", cal["recording"])
            if sol.usable:
                u_star = sol.u
            else:
                why = (f"IPOPT: {sol.status}" if not sol.success else
                       f"predicted error {sol.delivered_percent_rms_error:.3g} % above "
                       "ocp.acceptable_error_percent")
                if "calibration" in solved:
                    why = "after the calibration: " + why
                record["ocp"]["reason"] = why
        # the rig's protocol after the solve: the process whose solve ends first runs it
        # and leaves it in the cache for the others (it costs as much as a solve)
        loop.prepared()
        # the rod rests over the lead-in under PI; the hybrid feeds back about the optimal
        # solution's predicted measurement throughout (the perturbation (33) about the
        # nominal trajectory: the reference only where the design tracks the measurement)
        ref = np.concatenate([np.zeros(lead), r])
        # a setting's conditions: the load (unknown to the design and to the calibration,
        # which recorded the rig without it), the reference revealed online
        online = bool(unit.get("online"))
        conditions = {"online": online,
                      "disturbance": disturbance_of(unit, loop.act.disturbances, lead, n - lead,
                                                     loop.dt)}
        if unit.get("setting") is not None:
            record.update({k: unit[k] for k in ("setting", "online", "disturbance")})
        if unit.get("reference") is not None:
            record["reference"] = unit["reference"]
        for ctl in spec.controllers:
            law = find_controller(ctl)
            if law.feedforward and u_star is None:
                record["runs"][ctl] = {"status": "failed",
                                       "reason": "no optimal open-loop input: " + record["ocp"]["reason"]}
                continue
            ff = {"u_ff": u_star, "y_nominal": solved["y_meas_nominal"]} if law.feedforward else {}
            if law.needs_model:        # the design model inside the controller
                ff["design"] = _cached("design" + _config_key(design), lambda: build_plant(design))
            res = loop.run(ref, gains=law.config_gains(design), controller=ctl, noise=noise,
                           **conditions, **ff)
            io.write_table(out, ctl, res.columns(lead))
            model = loop.model_for(law, ff["design"])[0] if law.needs_model else None
            record["runs"][ctl] = {
                "status": "done",
                "percent_rms_error": res.percent_rms_error(spec.error_on == "measurement", lead),
                "percent_rms_error_true": res.percent_rms_error(False, lead),
                "percent_rms_error_measured": res.percent_rms_error(True, lead),
                f"max_abs_{loop.act.column(loop.act.drive_output)}":
                    float(np.max(np.abs(res[loop.act.drive_output]))),
                "max_abs_u_V": float(np.nanmax(np.abs(res["u"]))),
                "gains": law.describe_gains(res.gains, design.geometry.length_m, model),
                "controller_flagged_samples": res.flagged_samples}
            if unit.get("setting") is not None:
                # what the controller knew of the reference: a replayed input was solved
                # for all of it in advance, whether or not the loop reveals it online; a
                # feedback law sees y*_k+1 online, its preview window otherwise
                ahead = 1 if online else law.preview(model)
                record["runs"][ctl]["reference_known"] = (
                    "in advance" if law.feedforward else
                    "online" if ahead == 1 else f"{ahead} samples ahead")
            if spec.real_time is not None:
                record["runs"][ctl]["timing"] = time_command(
                    law, model, res, loop.dt, online, spec.real_time.repeats).as_record()
            record["drive_column"] = loop.act.column(loop.act.drive_output)
            if law.feedback_about(True) == "y_meas_nominal_m":   # (a record without it fed
                record["runs"][ctl]["feedback_about"] = "y_meas_nominal"   # back about r)
        if "calibration" in record and u_star is not None:
            # what the calibration changed: the uncalibrated input's open-loop run (the
            # recording, with the noise of the unit that solved) and its hybrid run
            cal = record["calibration"]
            nominal = solved["calibration"]["nominal"]
            if "open_loop" in spec.controllers and conditions["disturbance"] is None:
                cal["uncalibrated"]["open_loop"] = cal["uncalibrated_open_loop"]
            elif "open_loop" in spec.controllers:     # the recording had no load: run it
                cal["uncalibrated"]["open_loop"] = loop.run(
                    ref, nominal.u, controller="open_loop", noise=noise,
                    **conditions).percent_rms_error(spec.error_on == "measurement", lead)
            for ctl in spec.controllers:     # the hybrid and every other perturbation loop
                law = find_controller(ctl)
                if not law.perturbation:
                    continue
                inside = ({"design": _cached("design" + _config_key(design),
                                             lambda: build_plant(design))}
                          if law.needs_model else {})
                res = loop.run(ref, nominal.u, gains=law.config_gains(design), controller=ctl,
                               noise=noise, y_nominal=solved["calibration"]["nominal_y_meas"],
                               **conditions, **inside)
                cal["uncalibrated"][ctl] = res.percent_rms_error(
                    spec.error_on == "measurement", lead)
        failed = [c for c, v in record["runs"].items() if v["status"] != "done"]
        record["status"] = "failed" if failed else "done"
        if failed:
            record["reason"] = "; ".join(f"{c}: {record['runs'][c]['reason']}" for c in failed)
    except Exception as exc:   # recorded, never stops the sweep
        record["status"] = "failed"
        record["reason"] = f"{type(exc).__name__}: {str(exc).strip().splitlines()[-1] if str(exc).strip() else ''}"
        record["traceback"] = traceback.format_exc()
    record["wall_s"] = time.perf_counter() - t0
    return record_unit(out, unit, record, gate)


def record_unit(folder: Path, unit: dict, record: dict, gate=None) -> dict:
    """Write ``record`` as ``folder/unit.json``, last and atomically (the mark of a
    finished unit), through ``gate`` (``executors.Executor.gate``: held while writing;
    closed, nothing is written). A unit another process has recorded as done meanwhile
    is not recorded again: its record is returned instead. Returns the unit's record."""
    with gate or OpenGate():
        if not gate or gate.open():
            done = read_record(folder, unit)
            if done and done["status"] == "done":
                return done
            try:        # (a name of this process's: two writers never share a partial)
                write_atomically(folder / "unit.json", lambda p: io.write_json(p, record))
            except OSError as exc:        # the sweep's tables still get the record
                record.update(status="failed",
                              reason=f"cannot write {folder}: {exc.strerror or exc}")
    return record


__all__ = ["CONTROLLERS", "Experiment", "ExperimentSpec", "record_unit", "run_cases", "run_unit",
           "run_units"]
