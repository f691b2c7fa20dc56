"""Model-predictive perturbation control about the optimal solution: controller
``hybrid_mpc``.

Where the reference is known in advance, the optimal open-loop input u* (solved on the
design model, calibrated per case as the hybrid's) and its nominal predicted measurement
y* are the plan: the controller plays u* and corrects the deviation from the nominal
trajectory by receding-horizon control, as the hybrid (33)-(34) does by a PI. On the
deviations du = u - u*, dx = x - x* the design model is linear about the operating point
(``mpc.MPCModel``'s A, B, C), and the measurement's deviation is

    y_meas - y* = C dx + d + v,     dx_k+1 = A dx_k + B du_k,

d the observer's output disturbance about the nominal (``control.observer``: the same
noise model and steady Kalman gain as ``mpc``'s). Each sample the innovation
nu = y_meas,k - y*_k - C dx_k - d_k corrects [dx; d], and the QP of ``mpc``
(``mpc.feedback_function``, on the deviation) chooses du over the horizon:

    min  sum_j dt (Q (dy_j)^2 + R du_j^2 + Rd (du_j - du_j-1)^2),
    dy = Phi dx + G du + d,    |u*_k + du_j| <= the DAC range,

its nominal plan du = 0 (u = u* over the window), warm from the previous plan shifted.
Without a deviation it plays u* exactly; on a linear plant without active bounds its
command is u* plus the finite-horizon LQ law on the deviation. The settings are
``control.hybrid_mpc`` (horizon, weights, observer, solver), by default ``control.mpc``'s:
the online controller's, so that the two differ only by the feedforward. No model run
per sample, so no preparation: it updates every sample.
"""
from __future__ import annotations

import hashlib

import casadi as ca
import numpy as np

from .controllers import register
from .mpc import MPC, MPCModel, build_model, describe, feedback_function, inject
from .observer import disturbance_model
from .pi import PIGains


class HybridMPC(MPC):
    """u* plus receding-horizon control of the deviation from the nominal (the module)."""

    def model_of(self, design) -> MPCModel:
        """The design model linearized, with ``control.hybrid_mpc`` (default
        ``control.mpc``)."""
        control = design.cfg.control
        return build_model(design, control.hybrid_mpc or control.mpc)

    def model_key(self, model: MPCModel) -> str:
        data = np.concatenate([model.A.ravel(), model.B, model.C])
        return "perturbation" + super().model_key(model) + hashlib.sha256(data.tobytes()).hexdigest()

    def preview(self, model: MPCModel) -> int:
        return 1

    def update_interval(self, model: MPCModel) -> int:
        return 1

    def state_size(self, model: MPCModel) -> int:
        return model.n + model.p + model.N + 1

    def initial_state(self, model: MPCModel) -> np.ndarray:
        """[dx; d; the deviation plan; the last deviation]: all zero (on the nominal)."""
        return np.zeros(self.state_size(model))

    def command(self, y_star, y_next, y_meas, u_ff, state, gains: PIGains, dt: float,
                model: MPCModel):
        n, N, p = model.n, model.N, model.p
        dx, d, plan, du_prev = state[:n], state[n:n + p], state[n + p:n + p + N], state[-1]
        e = y_star - y_meas
        dx, d = inject(model, dx, d, -e - ca.dot(ca.DM(model.C), dx) - d[0])
        zeros = ca.DM.zeros(N)
        plan, flag = feedback_function(model, nominal=True)(
            dx, d, plan, ca.DM.zeros(n), zeros, zeros, zeros, du_prev, 1.0, u_ff)
        du = plan[0]
        dx_next = ca.mtimes(ca.DM(model.A), dx) + ca.DM(model.B) * du
        d_next = ca.mtimes(ca.DM(disturbance_model(p)), d)
        return u_ff + du, e, ca.vertcat(dx_next, d_next, plan[1:], plan[N - 1], du), flag

    def describe_gains(self, gains: PIGains, length_m: float, model=None) -> dict:
        """Its settings (``control.hybrid_mpc``, default ``control.mpc``'s) as it runs
        them: every sample, the output scale not estimated (the feedforward is
        calibrated); {} without the model."""
        if model is None:
            return {}
        out = describe(model, 1)
        out.pop("observer_output_scale_step_rms")
        return out


HYBRID_MPC = register(HybridMPC("hybrid_mpc", "optimal + MPC perturbation", feedforward=True,
                                feedback=True))
