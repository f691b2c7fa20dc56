"""Reading configs: YAML with YAML-1.2 floats, validation to one-line errors, packaged files."""
from __future__ import annotations

import re
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from .schema import ActuatorConfig


class ConfigError(ValueError):
    """A config or input file that cannot be used; the message is one line naming the
    file, the key path and what is allowed."""


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads 1e-4 and 190e3 as floats (PyYAML's YAML 1.1 would not)."""


# at least one digit, optional fraction and exponent: 1e-4, 190e3, 2.5E+3, .5, 5.
_FLOAT = re.compile(r"^[-+]?(?=\.?\d)\d*(?:\.\d*)?(?:[eE][-+]?\d+)?$")
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))

_INT = re.compile(r"^[-+]?\d+$")


def _construct_number(loader, node):
    text = loader.construct_scalar(node)
    if not _FLOAT.match(text):          # YAML 1.1 forms: 1_000.5, .inf, .nan, 1:30
        return yaml.SafeLoader.construct_yaml_float(loader, node)
    return int(text) if _INT.match(text) else float(text)


_Loader.add_constructor("tag:yaml.org,2002:float", _construct_number)


def _construct_mapping(loader, node):
    """A mapping whose keys are each given once: YAML would keep the last of two, and a
    key written twice is a slip whose first value would be silently lost."""
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"key {key!r} given twice in one mapping", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=True)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_yaml(path: str | Path) -> Any:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file (a YAML config is text)") from None
    return parse_yaml(text, str(path))


def parse_yaml(text: str, source: str = "<text>") -> Any:
    """YAML text read as config files are: numbers such as 1e-4 are numbers (YAML 1.2;
    PyYAML's 1.1 rules make them strings), a key twice in a mapping is an error."""
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark else ""
        raise ConfigError(f"{source}:{where} not valid YAML ({getattr(exc, 'problem', exc)})") from None


def format_validation_error(source: str, err: ValidationError) -> str:
    """The first error of a pydantic validation as one line: file: key.path: what is wrong.
    An unknown key comes first: a misspelt key is also a missing one, and the misspelling
    is the cause."""
    errors = err.errors()
    e = next((x for x in errors if x["type"] == "extra_forbidden"), errors[0])
    loc = ".".join(str(p) for p in e["loc"] if not _is_union_tag(p))
    kind, msg = e["type"], e["msg"]
    if kind == "extra_forbidden":
        msg = "unknown key"
    elif kind == "missing":
        msg = "missing key"
    elif "input" in e and kind not in ("model_type", "union_tag_invalid"):
        msg = f"{msg} (got {e['input']!r})"
    if e.get("ctx", {}).get("error"):
        msg = str(e["ctx"]["error"])
    n = err.error_count()
    more = f" (+{n - 1} more)" if n > 1 else ""
    if not loc and e.get("ctx", {}).get("error"):     # a whole-config check names its keys
        return f"{source}: {msg}{more}"
    return f"{source}: {loc or '<top>'}: {msg}{more}"


def _is_union_tag(p) -> bool:
    return p in ("lognormal", "normal", "tabulated")


def validate_config(data: Any, source: str = "<config>") -> ActuatorConfig:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping of sections at the top level")
    try:
        return ActuatorConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(source, err)) from None


def load_config(path: str | Path | None) -> ActuatorConfig:
    """Load and validate an actuator config; ``path`` may name a packaged config.

    A config may start with ``extends: BASE.yaml`` (relative to its own folder, or a
    packaged name): its keys are then merged over the base's, section by section."""
    path = resolve_config_path(path)
    return validate_config(read_config_data(path), str(path))


def read_config_data(path: Path, _seen=()) -> dict:
    data = read_yaml(path)
    if not isinstance(data, dict) or "extends" not in data:
        return data
    base_name = data.pop("extends")
    if not isinstance(base_name, str):
        raise ConfigError(f"{path}: extends: must be a file name")
    base = Path(base_name)
    base = base if base.is_absolute() else path.parent / base
    if not base.exists():
        try:
            base = resolve_config_path(base_name)
        except ConfigError as exc:
            raise ConfigError(f"{path}: extends: {exc}") from None
    if base.is_dir():
        raise ConfigError(f"{path}: extends: {base_name} is a folder, not a config file")
    if base.resolve() in _seen:
        raise ConfigError(f"{path}: extends: {base_name} forms a cycle")
    base_data = read_config_data(base, (*_seen, path.resolve()))
    if not isinstance(base_data, dict):
        raise ConfigError(f"{path}: extends: {base_name} is not a mapping of sections")
    return deep_merge(base_data, data)


def override_config(cfg: ActuatorConfig, items: list[str], option: str = "--set") -> ActuatorConfig:
    """``cfg`` with ``KEY=VALUE`` items applied in order (KEY a dotted key path, VALUE
    read as YAML: ``ocp.output=measurement``, ``ocp.weights.R_per_V2_s=1e-9``), each
    validated as a config."""
    for item in items:
        key, eq, value = item.partition("=")
        if not (eq and key.strip()):
            raise ConfigError(f"{option} {item}: expected KEY=VALUE, e.g. ocp.output=measurement")
        source = f"{option} {item}"
        cfg = validate_config(deep_merge(cfg.model_dump(), at_key_path(key.strip(),
                                                                        parse_yaml(value, source))),
                              source)
    return cfg


def at_key_path(path: str, value: Any) -> dict:
    """``value`` at a dotted key path, as an override: "ocp.ipopt.tol" -> {ocp: {ipopt:
    {tol: value}}}."""
    for part in reversed(path.split(".")):
        value = {part: value}
    return value


def deep_merge(base: dict, over: dict) -> dict:
    """base with over's keys replacing or (for mappings) merging into base's. A mapping
    whose ``type`` differs from the base's (a density of another kind) replaces it."""
    out = dict(base)
    for k, v in over.items():
        b = out.get(k)
        mergeable = isinstance(v, dict) and isinstance(b, dict) and v.get("type", b.get("type")) == b.get("type")
        out[k] = deep_merge(b, v) if mergeable else v
    return out


def packaged_config_dir() -> Path:
    """The configs shipped with the package (``configs/`` of a source checkout)."""
    installed = resources.files("hysteresis_ocp") / "configs"
    if installed.is_dir():
        return Path(str(installed))
    return Path(__file__).resolve().parents[2] / "configs"


DEFAULT_CONFIG = "oty77.yaml"


def resolve_config_path(path: str | Path | None) -> Path:
    """A config path as given, or the packaged config of that name."""
    if path is None:
        path = DEFAULT_CONFIG
    p = Path(path)
    if p.exists():
        return p
    packaged = packaged_config_dir() / p.name
    if p.parent == Path(".") and packaged.exists():
        return packaged
    raise ConfigError(f"{path}: no such config file (packaged configs: "
                      f"{', '.join(sorted(q.name for q in packaged_config_dir().glob('*.yaml')))})")
