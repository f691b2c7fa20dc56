"""A linear plant through the plant interface: tests/toy_plant.py's toy with its one
kernel reversible (fractions frozen, M = H / eta + M_R (2 x - 1)), so that the sample
step is linear in the state and the DAC voltage (x stays 1/2, where M_R's term is 0).
Registered as type "linear_plant:linear"."""
from __future__ import annotations

from typing import Literal

from hysteresis_ocp.hem import HEM, KernelParameters
from hysteresis_ocp.plant import register_plant

from toy_plant import ToyConfig, ToyPlant, _Point

TYPE = f"{__name__}:linear"


class LinearConfig(ToyConfig):
    type: Literal[TYPE] = TYPE


class LinearPlant(ToyPlant):
    def __init__(self, cfg, quantize: bool = True, compiled: bool = True, active_set: bool = True):
        super().__init__(cfg, quantize, compiled, active_set)
        p = self.p
        self.hem = HEM(KernelParameters(p.eta, p.remanence_A_per_m, p.gamma, p.tau_s,
                                        mode="reversible"),
                       _Point(p.coercive_field_A_per_m), _Point(0.0), 1, 1)


register_plant(TYPE, LinearPlant, LinearConfig)
