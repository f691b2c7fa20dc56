"""Validated actuator/rig configuration (YAML)."""
from .loader import (ConfigError, load_config, override_config, resolve_config_path,
                     validate_config)
from .schema import ActuatorConfig

__all__ = ["ActuatorConfig", "ConfigError", "load_config", "override_config",
           "resolve_config_path", "validate_config"]
