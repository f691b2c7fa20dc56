"""hysteresis_ocp: model-based optimal control of hysteretic smart-material actuators."""
__version__ = "0.1.0"
