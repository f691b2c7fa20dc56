"""Shared fixtures: the packaged configs and quick variants for tests that simulate."""
from pathlib import Path

import pytest

from hysteresis_ocp.config import validate_config
from hysteresis_ocp.config.loader import deep_merge, read_config_data, resolve_config_path

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def config_data(name="oty77.yaml") -> dict:
    return read_config_data(resolve_config_path(CONFIGS / name))


def variant(name="oty77.yaml", **sections):
    """A packaged config with some sections merged over it (validated)."""
    return validate_config(deep_merge(config_data(name), sections), f"{name}+test")


@pytest.fixture(scope="session")
def default_cfg():
    return variant()


@pytest.fixture(scope="session")
def linear_cfg():
    """Hysteresis off (reversible kernel), no magnetization protocol."""
    return variant(material={"kernel": "reversible"}, protocol={"magnetization": None})


@pytest.fixture(scope="module")
def quick_config(tmp_path_factory):
    """A config file: the default actuator with a small grid and no magnetization."""
    d = tmp_path_factory.mktemp("cfg")
    (d / "quick.yaml").write_text(
        f"extends: {CONFIGS / 'oty77.yaml'}\nname: quick\n"
        "material: {grid: {n_coercive: 4, n_interaction: 8}}\n"
        "protocol: {magnetization: null}\n")
    return d / "quick.yaml"
