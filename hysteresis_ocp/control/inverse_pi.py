"""Inverse compensation with linear feedback (the paper's Figure 1a): controller
``inverse_pi``.

At every sample a PI on the measured error asks for a displacement correction, added to
the reference one sample ahead; the design model's inverse compensator
(``Plant.inverse_compensator``), which tracks the model's hysteresis state online, turns
the wanted displacement into the DAC voltage:

    e_k = r_k - y_meas,k,   y_want = r_k+1 + K_P e_k + I_k,   I_k+1 = I_k + K_I dt e_k,
    u_k = compensator(y_want + the design's remnant).

It needs no optimal solve and no knowledge of the reference beyond the next sample, so
it serves references revealed online. The compensator runs on the design model only: it
never reads the rig's state. Gains from ``control.inverse_pi`` (K_P in m/m, K_I in 1/s).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..plant.protocol import prepare
from .controllers import Controller, register
from ..hem.inverse import STATUS
from .pi import PIGains, pi_update


@dataclass(frozen=True)
class CompensatorModel:
    """What inverse_pi runs of the design model: its compensator, the compensator's state
    after the design's protocol and the design's remnant displacement (m)."""

    compensator: object
    state0: np.ndarray
    y_remnant: float


class InversePI(Controller):
    """The inverse compensator of the design model with a PI around it."""

    needs_model = True

    def model_of(self, design) -> CompensatorModel:
        comp = design.inverse_compensator()
        prep = prepare(design)
        return CompensatorModel(comp, comp.state_of(prep.state), prep.y_remnant)

    def model_key(self, model: CompensatorModel) -> str:
        c = model.compensator
        data = np.concatenate([model.state0, [model.y_remnant, *c.field_bounds, c.xtol]])
        return hashlib.sha256(data.tobytes()).hexdigest()

    def state_size(self, model: CompensatorModel) -> int:
        return 1 + model.compensator.n_state

    def initial_state(self, model: CompensatorModel) -> np.ndarray:
        return np.concatenate([[0.0], model.state0])

    def command(self, y_star, y_next, y_meas, u_ff, state, gains: PIGains, dt: float,
                model: CompensatorModel):
        e = y_star - y_meas
        correction, integral_next = pi_update(e, state[0], gains, dt)
        y_want = y_next + correction + model.y_remnant
        u, c_next, status = model.compensator.step_function(state[1:], y_want)
        flag = ca.if_else(status == STATUS.index("converged"), 0, 1)   # a bound, a jump
        return u_ff + u, e, ca.vertcat(integral_next, c_next), flag

    def config_gains(self, cfg) -> PIGains:
        """``control.inverse_pi``'s gains (m/m and 1/s, in PIGains' two numbers)."""
        p = cfg.control.inverse_pi
        return PIGains(p.K_P, p.K_I_per_s)

    def describe_gains(self, gains: PIGains, length_m: float, model=None) -> dict:
        return {"K_P_m_per_m": gains.K_P_V_per_m, "K_I_per_s": gains.K_I_V_per_m_s}


INVERSE_PI = register(InversePI("inverse_pi", "inverse compensator + PI", feedforward=False,
                                feedback=True))
