"""The plant: structure, coil and hardware chain around the HEM."""
from .actuator import Actuator, SimulationResult

__all__ = ["Actuator", "SimulationResult"]
