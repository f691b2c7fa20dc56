"""Receding-horizon control on the design model with an observer: controller ``mpc``.

Every ``update_interval_samples`` = M samples the controller solves the condensed
tracking problem over the next N = ``horizon_samples`` samples: the inputs are the only
decision variables, the predicted measurements follow from the design model run from
the observer's estimate (``control.observer``). One Gauss-Newton step per update (a
real-time iteration): the predicted outputs along the previous plan, shifted, are

    y = y_free + Phi (x_hat - x_prep) + d_hat + G (u - u_plan),

with G (N x N, lower triangular) and Phi (N x n) the design model's sensitivities of
the predicted measurement to the inputs and to the start state, at the operating point
(a Jacobian computed once and reused: the model's free response is exact, so repeated
updates converge to the nonlinear plan where that Jacobian is close enough). The QP

    min  sum_j Q e_j^2 + R u_j^2 + Rd (u_j - u_j-1)^2,   |u_j| <= the DAC range,

e = y - r over r_k+1..r_k+N (the loop's preview), goes to a conic solver inside the
loop's CasADi graph (``solver``). The expensive part, the free response, is prepared
for the next update right after this one, from the estimate predicted M samples ahead
along the plan (``x_prep``): on a real board it runs during the M samples in between,
and at the update only the observer's correction (Phi) and the QP remain, so the
command is applied at its sample like the PI's. The compute per update is
``benchmarks/mpc.py``'s figure.

The observer and the prediction run the design model's own step with
``control.mpc.substeps`` plant steps per sample (the same equations as the design
model, a cheaper discretization than its ``numerics.substeps``), unquantized. The
controller never reads the rig's state.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..plant.base import Plant, build_plant
from ..plant.protocol import prepare
from .controllers import Controller, register
from .design import operating_point, step_jacobians
from .observer import kalman_gain
from .pi import PIGains

SOLVER_OPTIONS = {
    "daqp": {},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polish": True,
                      "max_iter": 10000}},
    "qpoases": {"printLevel": "none"},
}


@dataclass(frozen=True)
class MPCModel:
    """What mpc runs of the design model (SI): the prediction model's step and
    measurement, its state after the protocol, the design's remnant measurement, the
    observer gain K ([x; d]), the sensitivities G and Phi, the QP's Hessian and the
    settings (``control.mpc``)."""

    settings: object
    plant: Plant = field(repr=False)
    measure: ca.Function = field(repr=False)
    x0: np.ndarray = field(repr=False)
    y_remnant: float
    gain: np.ndarray = field(repr=False)
    G: np.ndarray = field(repr=False)
    Phi: np.ndarray = field(repr=False)
    hessian: np.ndarray = field(repr=False)
    u_bound: float

    @property
    def n(self) -> int:
        return self.x0.size

    @property
    def N(self) -> int:
        return self.settings.horizon_samples

    @property
    def M(self) -> int:
        return self.settings.update_interval_samples


def prediction_plant(design: Plant, substeps: int) -> Plant:
    """The design model with ``substeps`` plant steps per sample, unquantized."""
    cfg = design.cfg
    cfg = cfg.model_copy(update={"numerics": cfg.numerics.model_copy(update={"substeps": substeps})})
    return build_plant(cfg, quantize=False, compiled=design.compiled)


def measurement_function(act: Plant) -> ca.Function:
    """h(s): the noise-free measured displacement of a state (m, raw), from the plant's
    own sample outputs."""
    s = ca.MX.sym("s", act.layout.size)
    out = act.sample_outputs(s, 0.0, 0.0, ca.DM.zeros(2))
    return ca.Function("measured_displacement", [s], [out[act.outputs.index("y_meas")]])


def sensitivities(A: np.ndarray, B: np.ndarray, C: np.ndarray, N: int):
    """(G, Phi) of the predicted measurements y_k+1..y_k+N = C x_k+1..C x_k+N of
    x_j+1 = A x_j + B u_j: G[i, j] = C A^(i-j) B (i >= j), Phi[i] = C A^(i+1)."""
    c = np.ravel(C)[None, :]
    rows, markov = [], []
    for _ in range(N):
        markov.append((c @ B).item())
        c = c @ A
        rows.append(c.ravel())
    G = np.zeros((N, N))
    for i in range(N):
        G[i, :i + 1] = markov[i::-1]
    return G, np.array(rows)


def qp_hessian(G: np.ndarray, w, dt: float) -> np.ndarray:
    """H of the cost (1/2 delta' H delta + ...) over the plan's increments: Q, R, Rd
    (``control.mpc.weights``) times dt, the first difference starting from the last
    command."""
    N = G.shape[0]
    D = np.eye(N) - np.eye(N, k=-1)
    return 2 * dt * (w.Q_per_m2_s * G.T @ G + w.R_per_V2_s * np.eye(N)
                     + w.Rd_per_V2_s * D.T @ D)


def build_model(design: Plant, settings) -> MPCModel:
    """The :class:`MPCModel` of ``design`` with the ``control.mpc`` section ``settings``."""
    act = prediction_plant(design, settings.substeps)
    prep = prepare(act)
    measure = measurement_function(act)
    A, B, _, _ = step_jacobians(build_plant(act.cfg, quantize=False, compiled=False),
                                operating_point(act))
    s = ca.MX.sym("s", act.layout.size)
    C = np.array(ca.Function("h_jacobian", [s], [ca.jacobian(measure(s), s)])(prep.state))
    ob = settings.observer
    K, _ = kalman_gain(A, B, C, ob.input_noise_V_rms, ob.disturbance_step_m_rms,
                       ob.measurement_noise_m_rms)
    G, Phi = sensitivities(A, B, C, settings.horizon_samples)
    return MPCModel(settings, act, measure, np.array(prep.state, float),
                    float(prep.y_meas_remnant), K, G, Phi,
                    qp_hessian(G, settings.weights, act.dt), float(act.cfg.rig.dac.range_V))


def rollout(model: MPCModel, x, plan, n: int):
    """(state after n samples of ``plan`` from x, the measurements relative to the
    design's remnant after each), CasADi."""
    y = []
    for j in range(n):
        x = model.plant.step_function(x, plan[j], ca.DM.zeros(2))[0]
        y.append(model.measure(x) - model.y_remnant)
    return x, ca.vertcat(*y)


def free_response(model: MPCModel) -> ca.Function:
    """free_response(x, plan) -> the N measurements after x along the plan (m)."""
    x, plan = ca.MX.sym("x", model.n), ca.MX.sym("plan", model.N)
    return ca.Function("free_response", [x, plan], [rollout(model, x, plan, model.N)[1]])


def qp_solver(model: MPCModel) -> ca.Function:
    """The box-constrained QP over the plan's N increments, by ``settings.solver``."""
    name = model.settings.solver
    opts = {**SOLVER_OPTIONS[name], "error_on_fail": False}
    return ca.conic("mpc_qp", name, {"h": ca.Sparsity.dense(model.N, model.N),
                                     "a": ca.Sparsity(0, model.N)}, opts)


def update_function(model: MPCModel) -> ca.Function:
    """mpc_update(x, d, plan, x_prep, y_free, r, u_prev) -> (plan, x_prep, y_free, flag):
    one update at the corrected estimate (x, d): the QP step on the plan (warm: the
    previous one shifted) about the prepared free response, then the preparation of the
    next update (the estimate M samples ahead along the new plan and the free response
    from there along the plan shifted by M). flag: the first command at the DAC bound."""
    n, N, M, w = model.n, model.N, model.M, model.settings.weights
    x, xp = ca.MX.sym("x", n), ca.MX.sym("x_prep", n)
    d, u_prev = ca.MX.sym("d"), ca.MX.sym("u_prev")
    plan, y_free, r = ca.MX.sym("plan", N), ca.MX.sym("y_free", N), ca.MX.sym("r", N)
    y_pred = y_free + ca.mtimes(ca.DM(model.Phi), x - xp) + d
    D = np.eye(N) - np.eye(N, k=-1)
    first = ca.vertcat(u_prev, ca.DM.zeros(N - 1))
    dt = model.plant.dt
    g = 2 * dt * (w.Q_per_m2_s * ca.mtimes(ca.DM(model.G.T), y_pred - r) + w.R_per_V2_s * plan
                  + w.Rd_per_V2_s * ca.mtimes(ca.DM(D.T), ca.mtimes(ca.DM(D), plan) - first))
    ub = model.u_bound
    delta = qp_solver(model)(h=ca.DM(model.hessian), g=g, lbx=-ub - plan, ubx=ub - plan)["x"]
    new = ca.fmin(ca.fmax(plan + delta, -ub), ub)     # the solver's tolerance, not a change
    x_m, _ = rollout(model, x, new, M)
    warm = ca.vertcat(new[M:], ca.repmat(new[N - 1], M, 1))
    flag = ca.fabs(new[0]) >= ub * (1 - 1e-9)
    args = [x, d, plan, xp, y_free, r, u_prev]
    names = ["x", "d", "plan", "x_prep", "y_free", "r", "u_prev"]
    outs = ["plan_next", "x_prep_next", "y_free_next", "flag"]
    update = ca.Function("mpc_update", args, [new, x_m, rollout(model, x_m, warm, N)[1], flag],
                         names, outs)
    keep = ca.Function("mpc_keep", args, [plan, xp, y_free, 0], names, outs)
    return update, keep


class MPC(Controller):
    """Receding-horizon control with an observer on the design model (see the module)."""

    needs_model = True

    def model_of(self, design: Plant) -> MPCModel:
        return build_model(design, design.cfg.control.mpc)

    def model_key(self, model: MPCModel) -> str:
        text = json.dumps(model.settings.model_dump(), sort_keys=True) + model.plant.model_digest
        data = np.concatenate([model.x0, [model.y_remnant], model.gain, model.G.ravel()])
        return hashlib.sha256(text.encode() + data.tobytes()).hexdigest()

    def preview(self, model: MPCModel) -> int:
        return model.N

    def update_interval(self, model: MPCModel) -> int:
        return model.M

    def state_size(self, model: MPCModel) -> int:
        return 2 * model.n + 2 * model.N + 3

    def initial_state(self, model: MPCModel) -> np.ndarray:
        """[x_hat; d_hat; plan; x_prep; y_free; counter; last command]: the design's
        state after the protocol, no disturbance, a zero plan and its free response."""
        y_free = np.array(free_response(model)(model.x0, np.zeros(model.N))).ravel()
        return np.concatenate([model.x0, [0.0], np.zeros(model.N), model.x0, y_free, [0.0, 0.0]])

    def command(self, y_star, y_next, y_meas, u_ff, state, gains: PIGains, dt: float,
                model: MPCModel):
        n, N, M = model.n, model.N, model.M
        cut = np.cumsum([0, n, 1, N, n, N, 1, 1])
        x, d, plan, xp, y_free, count, u_prev = (state[a:b] for a, b in zip(cut[:-1], cut[1:]))
        # the observer's correction by this sample's measurement
        nu = y_meas - (model.measure(x) - model.y_remnant) - d
        x, d = x + ca.DM(model.gain[:n]) * nu, d + model.gain[n] * nu
        update, keep = update_function(model)
        branch = ca.Function.conditional("mpc_branch", [update], keep)
        plan, xp, y_free, flag = branch(count, x, d, plan, xp, y_free, y_next, u_prev)
        u = plan[0]
        # the observer's prediction with the command applied
        x_next = model.plant.step_function(x, u, ca.DM.zeros(2))[0]
        count_next = ca.if_else(count + 1 >= M, 0, count + 1)
        state_next = ca.vertcat(x_next, d, plan[1:], plan[N - 1], xp, y_free, count_next, u)
        return u_ff + u, y_star - y_meas, state_next, flag

    def config_gains(self, cfg) -> PIGains:
        """No PI gains: the law's settings are ``control.mpc`` (the loop's gains input
        is unused)."""
        return PIGains(0.0, 0.0)

    def describe_gains(self, gains: PIGains, length_m: float) -> dict:
        return {}


MPC_CONTROLLER = register(MPC("mpc", "receding-horizon (MPC)", feedforward=False, feedback=True))
