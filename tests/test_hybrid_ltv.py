"""The LTV LQG design of controller hybrid_ltv (control.ltv, control.hybrid_ltv): the
recursions against independent steady-state solutions, the linearization against finite
differences of the design step, and the loop on the design model with a small
perturbation."""
import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from hysteresis_ocp.control import ClosedLoop, ltv
from hysteresis_ocp.control.hybrid_ltv import disturbance_dynamics, fundamental_Hz
from hysteresis_ocp.plant import build_plant
from hysteresis_ocp.plant.protocol import prepare

from conftest import variant


def _lti(seed=0, nx=4):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((nx, nx))
    A *= 1.05 / max(abs(np.linalg.eigvals(A)))       # one unstable mode at least
    return A, rng.standard_normal((nx, 1)), rng.standard_normal((1, nx))


def test_lqr_gains_converge_to_the_steady_state_gain_of_the_dare():
    A, B, C = _lti()
    Q, R = C.T @ C + 1e-3 * np.eye(4), np.array([[0.3]])
    n = 400
    K = ltv.lqr_gains(np.broadcast_to(A, (n, 4, 4)), np.broadcast_to(B, (n, 4, 1)), Q, R)
    P = solve_discrete_are(A, B, Q, R)
    K_inf = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    assert np.max(np.abs(K[0] - K_inf)) < 1e-9 * np.max(np.abs(K_inf))
    # the last gain is the one-step problem's, far from the steady state
    assert np.max(np.abs(K[-1] - K_inf)) > 1e-3 * np.max(np.abs(K_inf))


def test_kalman_gains_converge_to_the_steady_state_filter_of_the_dare():
    A, B, C = _lti(1)
    W, V = B @ B.T * 0.5 + 1e-2 * np.eye(4), np.array([[0.2]])
    n = 400
    M, P = ltv.kalman_gains(np.broadcast_to(A, (n, 4, 4)), C, W, V, np.eye(4))
    P_inf = solve_discrete_are(A.T, C.T, W, V)        # the predicted covariance
    M_inf = P_inf @ C.T @ np.linalg.inv(C @ P_inf @ C.T + V)
    assert np.max(np.abs(P[-1] - P_inf)) < 1e-9 * np.max(np.abs(P_inf))
    assert np.max(np.abs(M[-1] - M_inf)) < 1e-9 * np.max(np.abs(M_inf))


def test_disturbance_model_and_fundamental():
    dt = 1e-4
    r = np.concatenate([np.zeros(5), 3e-5 * np.sin(2 * np.pi * 300 * dt * np.arange(142))])
    assert fundamental_Hz(r, dt) == pytest.approx(300, rel=1e-8)
    # about one period on the record: the periodogram's peak in its first bin, the search
    # kept at positive frequencies
    one = 3e-5 * np.sin(2 * np.pi * 70 * dt * np.arange(150))
    assert fundamental_Hz(one, dt) == pytest.approx(70, rel=1e-6)
    Ad = disturbance_dynamics(3, 300.0, dt, up_to_Hz=700.0)
    assert Ad[0, 0] == 1 and not Ad[5:].any()           # the third harmonic is above 700 Hz
    assert np.linalg.eigvals(Ad[1:3, 1:3]) == pytest.approx(
        np.exp([2j * np.pi * 300 * dt, -2j * np.pi * 300 * dt]))


@pytest.fixture(scope="module")
def small():
    cfg = variant("oty77-rod.yaml", material={"grid": {"n_coercive": 2, "n_interaction": 8}},
                  protocol={"magnetization": None})
    return cfg, build_plant(cfg)


def test_linearization_matches_finite_differences_of_the_design_step(small):
    """A_k v + B_k w is the step's response to a small move (v, w) in a random direction
    (every state at once, not the coordinate moves the Jacobians are built from), to the
    second order of the move: where the step is curved, a ten times smaller move leaves a
    hundred times smaller difference, down to the Jacobians' own rounding."""
    cfg, act = small
    n = 30
    u = 0.8 * np.sin(2 * np.pi * 400 * act.dt * np.arange(n))
    traj = ltv.linearize_along(act, u, prepare(act).state)
    f = ltv.smooth_step(act)
    step = lambda s, v: np.array(f(s, v, np.zeros(2), np.zeros(len(act.disturbances)))[0]).ravel()  # noqa: E731
    rng = np.random.default_rng(3)
    scale = np.where(np.abs(traj.S).max(axis=1) > 0, np.abs(traj.S).max(axis=1), 1.0)
    misses = []
    for k in range(n):
        s = traj.S[:, k]
        v, w = rng.standard_normal(s.size) * scale, rng.standard_normal()
        linear = (traj.A[k] @ v + traj.B[k][:, 0] * w) / scale
        miss = []
        for eps in (1e-4, 1e-5):
            secant = (step(s + eps * v, u[k] + eps * w) - step(s - eps * v, u[k] - eps * w)) / (2 * eps)
            miss.append(np.linalg.norm(secant / scale - linear) / np.linalg.norm(linear))
        misses.append(miss)
    coarse, fine = np.array(misses).T
    # every state in its own scale: at each sample the secants converge to the Jacobians,
    # at second order where the step is curved (a ten times smaller move, a hundred times
    # smaller miss) or already within 1e-5; a move of 1e-4 may cross one of the step's
    # kinks (the HEM's active set, the field iteration's branches), the smaller one less
    assert np.all((fine < 1e-5) | (coarse / fine > 50)), np.c_[coarse, fine]
    assert np.median(fine) < 1e-7
    assert np.allclose(traj.S[:, 1:], act.simulate(u, s0=traj.S[:, 0], noise=np.zeros((2, n)),
                                                   keep_states=True).states[:, 1:])


def test_the_ltv_loop_rejects_a_small_perturbation_of_the_design_model(small):
    """The rig: the design model with its force coefficient 3 % high (no noise); the
    nominal: the design's own measurement along the feedforward. The open loop keeps the
    3 % gain error; the LTV loop removes most of it, by the last period more than 90 %."""
    cfg, design = small
    rig_cfg = variant("oty77-rod.yaml", material={"grid": {"n_coercive": 2, "n_interaction": 8}},
                      protocol={"magnetization": None},
                      force={"a1_N_per_A_m": 1.03 * cfg.force.a1_N_per_A_m})
    loop = ClosedLoop(build_plant(rig_cfg))
    n = 400
    u = 1.0 * np.sin(2 * np.pi * 250 * design.dt * np.arange(n))
    s0 = prepare(design).state
    sim = design.simulate(u, s0=s0, noise=np.zeros((2, n)), keep_states=True)
    y = (design.C_meas @ sim.states[design.layout.z]).ravel()
    y_nom = y - y[0]
    runs = {c: loop.run(y_nom, u, controller=c, y_nominal=y_nom, noise=np.zeros((2, n)),
                        design=design if c == "hybrid_ltv" else None)
            for c in ("open_loop", "hybrid_ltv")}
    err = {c: r["y_meas"] - y_nom for c, r in runs.items()}
    last = slice(n - 40, n + 1)                 # the last period
    rms = {c: np.sqrt(np.mean(e[last] ** 2)) for c, e in err.items()}
    assert rms["open_loop"] > 0.01 * np.sqrt(np.mean(y_nom[last] ** 2))   # the 3 % shows
    assert rms["hybrid_ltv"] < 0.1 * rms["open_loop"]          # 0.046 measured
    whole = {c: np.sqrt(np.mean(e ** 2)) for c, e in err.items()}
    assert whole["hybrid_ltv"] < 0.2 * whole["open_loop"]      # 0.087


def test_a_harmonic_at_the_limit_is_modelled_whichever_side_the_fit_lands():
    """f0 comes from a fit: 200 Hz to within 1e-9 either way keeps the 10th harmonic of a
    2 kHz limit (the model does not jump with the fit's last digits)."""
    dt = 1e-4
    for f0 in (200.0 * (1 - 1e-9), 200.0, 200.0 * (1 + 1e-9)):
        Ad = disturbance_dynamics(12, f0, dt, up_to_Hz=2000.0)
        assert Ad[19:21, 19:21].any() and not Ad[21:].any()     # 10th in, 11th out
