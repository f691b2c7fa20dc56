"""Receding-horizon control on the design model with an observer: controller ``mpc``.

At every sample the controller takes one Gauss-Newton step (a real-time iteration) on
the condensed tracking problem over the next N = ``horizon_samples`` samples: the inputs
are the only decision variables, the predicted measurements follow from the design model
run from the observer's estimate (``control.observer``), linearized about a base:

    y = s (y_b + Phi (x_hat - x_b) + G (u - u_b)) + d_hat,

where (x_b, u_b, y_b) is the nonlinear model run from an earlier estimate along the
plan of then, s the observer's output scale (``correct``), and G (N x N, lower triangular) and Phi (N x n) are the model's
sensitivities of the predicted measurement to the inputs and to the start state at the
operating point (a Jacobian computed once and reused: the base is the nonlinear model's,
so the steps of successive samples converge where that Jacobian is close enough). The QP

    min  sum_j dt (Q e_j^2 + R u_j^2 + Rd (u_j - u_j-1)^2),   |u_j| <= the DAC range,

e = y - r over r_k+1..r_k+N (the loop's preview), goes to a conic solver inside the
loop's CasADi graph (``solver``), warm from the previous plan shifted.

The expensive part, the base (2M + N model steps), is prepared every M =
``update_interval_samples`` samples from the estimate of that sample, for the M samples
that start M samples later: on a board it runs during the M samples in between. At each
sample only the observer and the QP remain, so the command is applied at its sample
like the PI's. The compute per sample and per update: ``benchmarks/mpc.py``.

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
from .observer import augmented, disturbance_model, kalman_gain
from .pi import PIGains

SOLVER_OPTIONS = {
    "daqp": {},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polish": True,
                      "max_iter": 10000}},
    "qpoases": {"printLevel": "none"},
}
#: how far (V) one projected gradient step may move a QP step that counts as optimal
KKT_TOLERANCE_V = 1e-6


@dataclass(frozen=True)
class MPCModel:
    """What mpc runs of the design model (SI): the prediction model's step and
    measurement, its state after the protocol, the design's remnant measurement, the
    observer gain K ([x; d]), the sensitivities G and Phi, the QP's Hessian (output
    scale 1), the DAC range, the steady filter's innovation variance (m^2) and the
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
    innovation_variance: float = 0.0
    # the one-sample Jacobians G and Phi are built from (x_k+1 = A x_k + B u_k at the
    # operating point, y = C x): the perturbation controller (``hybrid_mpc``) runs them
    A: np.ndarray = field(default=None, repr=False)
    B: np.ndarray = field(default=None, repr=False)
    C: np.ndarray = field(default=None, repr=False)

    @property
    def n(self) -> int:
        return self.x0.size

    @property
    def no_load(self) -> ca.DM:
        """The prediction model's disturbance inputs: none known, so zero."""
        return ca.DM.zeros(len(self.plant.disturbances))

    @property
    def p(self) -> int:
        """The disturbance's order (its states: d and, for 2, its slope)."""
        return self.settings.observer.disturbance_order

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


def first_difference(N: int) -> np.ndarray:
    """D with (D u)_j = u_j - u_j-1 (u_-1 taken apart: the last command)."""
    return np.eye(N) - np.eye(N, k=-1)


def qp_hessian(G: np.ndarray, w, dt: float) -> np.ndarray:
    """H of the cost (1/2 delta' H delta + ...) over the plan's increments: Q, R, Rd
    (``control.mpc.weights``) times dt, the first difference starting from the last
    command."""
    N = G.shape[0]
    D = first_difference(N)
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
    K, P = kalman_gain(A, B, C, ob.input_noise_V_rms, ob.disturbance_step_m_rms,
                       ob.measurement_noise_m_rms, ob.disturbance_order)
    _, Ca = augmented(A, C, ob.disturbance_order)
    S = float((Ca @ P @ Ca.T).item()) + ob.measurement_noise_m_rms ** 2
    G, Phi = sensitivities(A, B, C, settings.horizon_samples)
    return MPCModel(settings, act, measure, np.array(prep.state, float),
                    float(prep.y_meas_remnant), K, G, Phi,
                    qp_hessian(G, settings.weights, act.dt), float(act.cfg.rig.dac.range_V), S,
                    np.asarray(A, float), np.ravel(np.asarray(B, float)), np.ravel(C))


def advance(model: MPCModel, x, plan, n: int):
    """The model's state after n samples of ``plan`` from x (CasADi)."""
    for j in range(n):
        x = model.plant.step_function(x, plan[j], ca.DM.zeros(2), model.no_load)[0]
    return x


def correct(model: MPCModel, x, d, y_meas, scale=None):
    """The observer's correction by a measurement (m, relative to the remnant): [x; d] +=
    K nu, nu = y_meas - s h(x) - d[0] (``control.observer``); d: the disturbance's p
    states. ``scale``: (s, its variance) or None (s = 1); estimated by a scalar Kalman
    filter on the same innovation, s a random walk (``output_scale_step_rms``), the
    innovation's variance that of the steady filter. Returns (x, d[, scale])."""
    h = model.measure(x) - model.y_remnant
    s, var = (1.0, 0.0) if scale is None else (scale[0], scale[1])
    nu = y_meas - s * h - d[0]
    x, d = inject(model, x, d, nu)
    if scale is None:
        return x, d
    var = var + model.settings.observer.output_scale_step_rms ** 2
    k = var * h / (h * h * var + model.innovation_variance)
    return x, d, ca.vertcat(s + k * nu, (1 - k * h) * var)


def inject(model: MPCModel, x, d, nu):
    """The output-error injection of an innovation nu (m): [x; d] += K nu."""
    return x + ca.DM(model.gain[:model.n]) * nu, d + ca.DM(model.gain[model.n:]) * nu


def predict(model: MPCModel, x, d, u):
    """The observer's prediction of the next sample: the model's step with the command
    u applied, the disturbance advanced by ``observer.disturbance_model``."""
    return (model.plant.step_function(x, u, ca.DM.zeros(2), model.no_load)[0],
            ca.mtimes(ca.DM(disturbance_model(model.p)), d))


def observer_function(model: MPCModel) -> ca.Function:
    """mpc_observer(x, d, y_meas, u) -> (x_next, d_next, x_corrected): one sample of the
    observer, its correction by y_meas and the model's prediction with u applied (the
    disturbance's p states advanced by ``observer.disturbance_model``)."""
    x, d = ca.MX.sym("x", model.n), ca.MX.sym("d", model.p)
    y, u = ca.MX.sym("y_meas"), ca.MX.sym("u")
    xc, dc = correct(model, x, d, y)
    return ca.Function("mpc_observer", [x, d, y, u], [*predict(model, xc, dc, u), xc],
                       ["x", "d", "y_meas", "u"], ["x_next", "d_next", "x_corrected"])


def qp_solver(model: MPCModel) -> ca.Function:
    """The box-constrained QP over the plan's N increments, by ``settings.solver``."""
    name = model.settings.solver
    opts = {**SOLVER_OPTIONS[name], "error_on_fail": False}
    return ca.conic("mpc_qp", name, {"h": ca.Sparsity.dense(model.N, model.N),
                                     "a": ca.Sparsity(0, model.N)}, opts)


def base_size(model: MPCModel) -> int:
    """Values of one prepared base: M states, N + M inputs, N + M measurements."""
    return model.M * model.n + 2 * (model.N + model.M)


def base_expr(model: MPCModel, x, u):
    """A base (CasADi) from the state x along the N + M inputs u: the states at its first
    M samples, the inputs, and the measurements after each of the N + M samples."""
    states, ys = [], []
    for j in range(model.N + model.M):
        if j < model.M:
            states.append(x)
        x = model.plant.step_function(x, u[j], ca.DM.zeros(2), model.no_load)[0]
        ys.append(model.measure(x) - model.y_remnant)
    return ca.vertcat(*states, u, *ys)


def preparation_function(model: MPCModel) -> ca.Function:
    """mpc_prepare(x, plan) -> base: the design model run from the estimate x at sample
    k along the plan (held at its last value beyond it) to sample k + M, and on over
    N + M samples (``base_expr``): the linearization base of the M samples from k + M.
    The expensive part of the update: 2M + N model steps."""
    n, N, M = model.n, model.N, model.M
    x, plan = ca.MX.sym("x", n), ca.MX.sym("plan", N)
    u = ca.vertcat(plan, ca.repmat(plan[N - 1], 2 * M, 1))
    x_m = advance(model, x, u, M)
    return ca.Function("mpc_prepare", [x, plan], [base_expr(model, x_m, u[M:2 * M + N])],
                       ["x", "plan"], ["base"])


def window_function(model: MPCModel) -> ca.Function:
    """mpc_window(j, base) -> (x_b, u_b, y_b): the base's state at its j-th sample and
    its N inputs and measurements from there (j = 0..M-1)."""
    n, N, M = model.n, model.N, model.M
    base = ca.MX.sym("base", base_size(model))
    cases = []
    for j in range(M):
        u0, y0 = M * n, M * n + N + M
        cases.append(ca.Function(f"mpc_window_{j}", [base],
                                 [base[j * n:(j + 1) * n], base[u0 + j:u0 + j + N],
                                  base[y0 + j:y0 + j + N]]))
    return ca.Function.conditional("mpc_window", cases, cases[-1])


def feedback_function(model: MPCModel, nominal: bool = False) -> ca.Function:
    """mpc_feedback(x, d, plan, x_b, u_b, y_b, r, u_prev, s[, u_nom]) -> (plan, flag): the
    QP step on the plan at the corrected estimate (x, d), the predicted measurements
    linearized about the base (x_b, u_b, y_b) by Phi and G and scaled by the output scale
    s. flag: the first command at the DAC bound, or a QP step that is not the QP's
    optimum to ``KKT_TOLERANCE_V`` (a non-finite one: the shifted plan kept). ``nominal``: the plan is a deviation
    from a nominal input u_nom (held over the horizon for the DAC bounds: u_nom + plan
    within the range), which then is a further input."""
    n, N, w = model.n, model.N, model.settings.weights
    x, x_b = ca.MX.sym("x", n), ca.MX.sym("x_b", n)
    d, u_prev, s = ca.MX.sym("d", model.p), ca.MX.sym("u_prev"), ca.MX.sym("s")
    u_nom = ca.MX.sym("u_nom")
    plan, u_b, y_b, r = (ca.MX.sym(k, N) for k in ("plan", "u_b", "y_b", "r"))
    G = ca.DM(model.G)
    # the disturbance over the horizon: held (order 1) or extrapolated along its slope
    ahead = np.vander(np.arange(1, N + 1), model.p, increasing=True)
    y_pred = (s * (y_b + ca.mtimes(ca.DM(model.Phi), x - x_b) + ca.mtimes(G, plan - u_b))
              + ca.mtimes(ca.DM(ahead), d))
    D = first_difference(N)
    first = ca.vertcat(u_prev, ca.DM.zeros(N - 1))
    g = 2 * model.plant.dt * (
        w.Q_per_m2_s * s * ca.mtimes(G.T, y_pred - r) + w.R_per_V2_s * plan
        + w.Rd_per_V2_s * ca.mtimes(ca.DM(D.T), ca.mtimes(ca.DM(D), plan) - first))
    lo, hi = -model.u_bound - u_nom, model.u_bound - u_nom
    tracking = 2 * model.plant.dt * w.Q_per_m2_s * model.G.T @ model.G
    H = ca.DM(model.hessian - tracking) + s ** 2 * ca.DM(tracking)
    delta = qp_solver(model)(h=H, g=g, lbx=lo - plan, ubx=hi - plan)["x"]
    # the solver raises no error inside the loop's graph: its step is checked here. A
    # non-finite one keeps the shifted plan (NaN - NaN is not 0); a finite one must be
    # the box QP's optimum, a fixed point of the projected gradient step
    finite = ca.sum1(delta - delta) == 0
    lb, ub = lo - plan, hi - plan
    alpha = 1 / float(np.max(np.diag(model.hessian)))
    moved = delta - ca.fmin(ca.fmax(delta - alpha * (ca.mtimes(H, delta) + g), lb), ub)
    optimal = ca.logic_and(finite, ca.mmax(ca.fabs(moved)) <= KKT_TOLERANCE_V)
    new = ca.if_else(finite, ca.fmin(ca.fmax(plan + delta, lo), hi), plan)  # clip: the
    flag = ca.logic_or(ca.logic_not(optimal),                               # tolerance
                       ca.fabs(u_nom + new[0]) >= model.u_bound * (1 - 1e-9))
    names = ["x", "d", "plan", "x_b", "u_b", "y_b", "r", "u_prev", "s", "u_nom"]
    args = [x, d, plan, x_b, u_b, y_b, r, u_prev, s, u_nom]
    step = ca.Function("mpc_feedback", args, [new, flag], names, ["plan_next", "flag"])
    if nominal:
        return step
    return ca.Function("mpc_feedback", args[:-1], step(*args[:-1], 0.0), names[:-1],
                       ["plan_next", "flag"])


def describe(model: MPCModel, update_interval: int) -> dict:
    """The settings a run of ``model`` ran with, with units (summaries and records)."""
    st, dt = model.settings, model.plant.dt
    return {"horizon_samples": st.horizon_samples, "horizon_s": st.horizon_samples * dt,
            "update_interval_samples": update_interval,
            "update_rate_Hz": 1.0 / (update_interval * dt), "solver": st.solver,
            "substeps": st.substeps, **st.weights.model_dump(),
            **{f"observer_{k}": v for k, v in st.observer.model_dump().items()}}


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
        return model.n + model.p + model.N + 2 * base_size(model) + 4

    def initial_state(self, model: MPCModel) -> np.ndarray:
        """[x_hat; d_hat; plan; base in use; base prepared; counter; last command; output
        scale, its variance]: the design's state after the protocol, no disturbance, a
        zero plan, as the prepared base the model's rest from sample 0 (taken into use at
        sample 0), and the scale 1 with a variance of 0.1^2 if it is estimated."""
        x0, N, M = model.x0, model.N, model.M
        x, u = ca.MX.sym("x", model.n), ca.MX.sym("u", N + M)
        base0 = np.array(ca.Function("rest", [x, u], [base_expr(model, x, u)])(
            x0, np.zeros(N + M))).ravel()
        var0 = 0.01 if model.settings.observer.output_scale_step_rms > 0 else 0.0
        return np.concatenate([x0, np.zeros(model.p), np.zeros(N), base0, base0,
                               [0.0, 0.0, 1.0, var0]])

    def command(self, y_star, y_next, y_meas, u_ff, state, gains: PIGains, dt: float,
                model: MPCModel):
        n, N, M, nb = model.n, model.N, model.M, base_size(model)
        cut = np.cumsum([0, n, model.p, N, nb, nb, 1, 1, 2])
        x, d, plan, base, prepared, count, u_prev, scale = (
            state[a:b] for a, b in zip(cut[:-1], cut[1:]))
        x, d, scale = correct(model, x, d, y_meas, scale)
        # every M samples the base prepared over the last M samples comes into use
        start = count == 0
        base = ca.if_else(start, prepared, base)
        x_b, u_b, y_b = window_function(model)(count, base)
        plan, flag = feedback_function(model)(x, d, plan, x_b, u_b, y_b, y_next, u_prev,
                                              scale[0])
        u = plan[0]
        # and the next base is prepared from here along the new plan (on a board: over
        # the next M samples, beside the feedback)
        prepare_or_keep = ca.Function.conditional(
            "mpc_prepare_now", [preparation_function(model)],
            ca.Function("mpc_keep", [ca.MX.sym("x", n), ca.MX.sym("plan", N)],
                        [ca.MX.zeros(nb)]))
        prepared = ca.if_else(start, prepare_or_keep(count, x, plan), prepared)
        # the observer's prediction with the command applied
        x_next, d = predict(model, x, d, u)
        count_next = ca.if_else(count + 1 >= M, 0, count + 1)
        state_next = ca.vertcat(x_next, d, plan[1:], plan[N - 1], base, prepared, count_next, u,
                                scale)
        return u_ff + u, y_star - y_meas, state_next, flag

    def config_gains(self, cfg) -> PIGains:
        """No PI gains: the law's settings are ``control.mpc`` (the loop's gains input
        is unused)."""
        return PIGains(0.0, 0.0)

    def describe_gains(self, gains: PIGains, length_m: float, model=None) -> dict:
        """``control.mpc``'s settings as run (horizon, update interval, weights,
        observer; units in the keys); {} without the model."""
        return {} if model is None else describe(model, model.M)


MPC_CONTROLLER = register(MPC("mpc", "receding-horizon (MPC)", feedforward=False, feedback=True))
