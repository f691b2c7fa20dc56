"""Controller mpc (control/mpc.py) and its observer (control/observer.py): on a linear
plant without active bounds the commands are the finite-horizon LQ law of the same
horizon and weights (a backward Riccati recursion here, in numpy); with active bounds
the first command is the bounded least-squares solution; the Kalman gain solves its
Riccati equation; the observer converges on the design model from a wrong state."""
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import validate_config
from hysteresis_ocp.config.schema import PlantConfig
from hysteresis_ocp.control import ClosedLoop
from hysteresis_ocp.control import mpc
from hysteresis_ocp.control.closed_loop import preview_window
from hysteresis_ocp.control.observer import augmented, filter_riccati, kalman_gain, noise_covariances
from hysteresis_ocp.plant import build_plant

sys.path.insert(0, str(Path(__file__).parent))
import linear_plant  # noqa: E402  (registers the linear plant)

N = 12
WEIGHTS = {"Q_per_m2_s": 1e12, "R_per_V2_s": 1e-4, "Rd_per_V2_s": 2e-3}


def linear_config(update_interval=3, dac_range_V=10.0) -> PlantConfig:
    base = load_config("oty77.yaml").model_dump()
    rig = {**base["rig"], "noise": {"displacement_V_rms": 0.0, "current_V_rms": 0.0, "seed": 0},
           "dac": {"bits": 16, "range_V": dac_range_V}}
    mpc_section = {"horizon_samples": N, "update_interval_samples": update_interval,
                   "substeps": 2, "weights": WEIGHTS}
    return validate_config({"type": linear_plant.TYPE, "name": "linear", "geometry": base["geometry"],
                        "rig": rig, "protocol": {"magnetization": None, "subtract_remnant": True},
                        "control": {"mpc": mpc_section}})


def numpy_model(p):
    """(A, B, C) per sample of the linear toy in (d, M, y), written from its equations:
    per substep d' = a_d d + (1 - a_d) G u, M' = k d' / eta, y' = a_y y + (1 - a_y) g
    (M + M') / 2, the DAC held over the sample's substeps."""
    t = p.p
    k_eta = t.field_per_drive_A_per_m_per_V / t.eta
    bd, c = (1 - p.a_d) * p.G, (1 - p.a_y) * t.displacement_per_M_m
    As = np.array([[p.a_d, 0, 0], [k_eta * p.a_d, 0, 0], [c / 2 * k_eta * p.a_d, c / 2, p.a_y]])
    Bs = np.array([bd, k_eta * bd, c / 2 * k_eta * bd])
    A, B = np.eye(3), np.zeros(3)
    for _ in range(p.substeps):
        A, B = As @ A, As @ B + Bs
    return A, B, np.array([0.0, 0.0, 1.0])


def lq_first_command(A, B, C, x, u_prev, r, dt, w=WEIGHTS):
    """The first input of min sum_j=1..N dt Q (C x_j - r_j)^2 + sum_j=0..N-1 dt (R u_j^2 +
    Rd (u_j - u_j-1)^2), by the backward Riccati recursion on z = [x; u_prev] with the
    affine term of the reference."""
    n = A.shape[0]
    F = np.zeros((n + 1, n + 1))
    F[:n, :n] = A
    g = np.append(B, 1.0)
    Qx = np.zeros((n + 1, n + 1))
    Qx[:n, :n] = w["Q_per_m2_s"] * dt * np.outer(C, C)
    eu = np.zeros(n + 1)
    eu[n] = 1.0
    Qz, S, Ru = w["Rd_per_V2_s"] * dt * np.outer(eu, eu), -w["Rd_per_V2_s"] * dt * eu, \
        (w["R_per_V2_s"] + w["Rd_per_V2_s"]) * dt
    cz = np.append(C, 0.0)
    P, q = Qx.copy(), -w["Q_per_m2_s"] * dt * r[-1] * cz          # V_N
    for j in range(len(r) - 1, 0, -1):                               # V_j, j = N-1..1
        L = g @ P @ F + S
        s = Ru + g @ P @ g
        P, q = (Qz + Qx + F.T @ P @ F - np.outer(L, L) / s,
                -w["Q_per_m2_s"] * dt * r[j - 1] * cz + F.T @ q - L * (g @ q) / s)
    z = np.append(x, u_prev)
    return -((g @ P @ F + S) @ z + g @ q) / (Ru + g @ P @ g)


@pytest.fixture(scope="module")
def linear():
    cfg = linear_config()
    return cfg, build_plant(cfg, quantize=False), build_plant(cfg)


def test_unconstrained_mpc_is_the_finite_horizon_lq_law(linear):
    """Every command of a run (not only the first: between updates the feedback uses the
    base prepared earlier, exact for a linear plant) against the LQ law from the plant's
    true state, which the observer recovers exactly with no noise and no mismatch."""
    cfg, rig, design = linear
    A, B, C = numpy_model(rig)
    loop = ClosedLoop(rig)
    n = 60
    r = 3e-6 * np.sin(2 * np.pi * 400 * rig.dt * np.arange(n + 1)) * (np.arange(n + 1) > 2)
    res = loop.run(r, controller="mpc", design=design)
    u = res["u"][:-1]
    assert np.max(np.abs(u)) < 0.5 * cfg.rig.dac.range_V          # no bound active
    x, R = np.zeros(3), preview_window(r, N)
    lq = np.zeros(n)
    for k in range(n):
        lq[k] = lq_first_command(A, B, C, x, u[k - 1] if k else 0.0, R[:, k], rig.dt)
        x = A @ x + B * u[k]
    assert np.max(np.abs(u - lq)) <= 1e-9 * np.max(np.abs(lq))
    assert np.max(np.abs(u)) > 0.05                                 # it did track


def test_active_bounds_give_the_bounded_least_squares_command():
    """A reference beyond the DAC range of 0.2 V: the commands stay within it, the first
    is the bounded least-squares optimum of the horizon (scipy's bounded solver on the
    cost written as a sum of squares), and the run counts the samples at the bound."""
    cfg = linear_config(dac_range_V=0.2)
    rig = build_plant(cfg, quantize=False)
    A, B, C = numpy_model(rig)
    n = 30
    r = np.r_[0.0, np.full(n, 20e-6)]
    res = ClosedLoop(rig).run(r, controller="mpc", design=build_plant(cfg))
    u = res["u"][:-1]
    assert np.max(np.abs(u)) <= 0.2 * (1 + 1e-12)
    assert res.flagged_samples > 0 and np.isclose(u[0], 0.2)
    # the first horizon: y_j = sum_i G[j, i] u_i from rest
    G = np.zeros((N, N))
    for j in range(N):
        for i in range(j + 1):
            G[j, i] = C @ np.linalg.matrix_power(A, j - i) @ B
    D = np.eye(N) - np.eye(N, k=-1)
    w, dt = WEIGHTS, rig.dt
    M = np.vstack([np.sqrt(w["Q_per_m2_s"] * dt) * G, np.sqrt(w["R_per_V2_s"] * dt) * np.eye(N),
                   np.sqrt(w["Rd_per_V2_s"] * dt) * D])
    b = np.concatenate([np.sqrt(w["Q_per_m2_s"] * dt) * r[1:N + 1], np.zeros(2 * N)])
    best = lsq_linear(M, b, bounds=(-0.2, 0.2), method="bvls", tol=1e-14).x
    assert np.sum(np.isclose(np.abs(best), 0.2)) >= 2               # bounds active
    model = mpc.build_model(build_plant(cfg), cfg.control.mpc)
    update = mpc.feedback_function(model)
    plan, _ = update(np.zeros(model.n), 0.0, np.zeros(N), np.zeros(model.n), np.zeros(N),
                     np.zeros(N), r[1:N + 1], 0.0, 1.0)
    assert np.max(np.abs(np.array(plan).ravel() - best)) <= 1e-8
    assert np.isclose(u[0], best[0], atol=1e-8)


def test_kalman_gain_solves_its_riccati_equation():
    rng = np.random.default_rng(3)
    A = np.diag(rng.uniform(-0.9, 0.99, 6)) + 0.05 * rng.standard_normal((6, 6))
    B, C = rng.standard_normal(6), rng.standard_normal(6)
    K, P = kalman_gain(A, B, C, 0.3, 1e-2, 1e-1)
    Aa, Ca = augmented(A, C)
    W, V = noise_covariances(B, 0.3, 1e-2, 1e-1)
    # P against the plain Riccati recursion run long
    Q = W.copy()
    for _ in range(5000):
        Q = Aa @ (Q - Q @ Ca.T @ Ca @ Q / (Ca @ Q @ Ca.T + V)) @ Aa.T + W
    assert np.max(np.abs(P - Q)) <= 1e-10 * np.max(np.abs(Q))
    assert np.allclose(K, (P @ Ca.T / (Ca @ P @ Ca.T + V)).ravel())
    assert np.allclose(filter_riccati(Aa, Ca, W, V), P)


@pytest.fixture(scope="module")
def design_model():
    cfg = load_config("oty77-rod.yaml")
    return mpc.build_model(build_plant(cfg), cfg.control.mpc)


def test_observer_converges_on_the_design_model(design_model):
    """The design model (its prediction discretization) as the plant under a DAC sine, an
    output offset of 1 um the model does not know; the estimate starts at the protocol's
    state with the coil current and every structure state off by 20 % of their swing.
    Within 100 samples (10 ms) the estimated measurement and d are within 1 % of the
    offset's size and the structure states' error is 1e-3 of the initial one; without the
    injection (K = 0) the offset stays unexplained."""
    m = design_model
    act = m.plant
    n_s = 300
    u = 1.5 * np.sin(2 * np.pi * 200 * act.dt * np.arange(n_s))
    sim = act.simulate(u, s0=m.x0, noise=np.zeros((2, n_s)), keep_states=True)
    X = sim.states
    offset = 1e-6
    y_meas = sim["y_meas"] - m.y_remnant + offset
    obs = mpc.observer_function(m)
    lay = act.layout
    idx = np.r_[0:lay.x.start, lay.z]
    swing = np.ptp(X[idx], axis=1)
    x = m.x0.copy()
    x[idx] += 0.2 * swing
    d = 0.0
    err0 = np.abs(x[idx] - X[idx, 0])
    for k in range(n_s):
        x_next, d_next, xc = obs(x, d, y_meas[k], u[k])
        if k == 100:
            est = float(m.measure(xc)) - m.y_remnant + float(d_next)
            assert abs(est - y_meas[k]) <= 1e-2 * offset
            assert abs(float(d_next) - offset) <= 1e-2 * offset
            err = np.abs(np.array(xc).ravel()[idx] - X[idx, k])
            assert np.max(err / np.maximum(err0, 1e-300)) <= 1e-3
        x, d = np.array(x_next).ravel(), float(d_next)
    blind = mpc.MPCModel(**{**m.__dict__, "gain": np.zeros_like(m.gain)})
    obs0 = mpc.observer_function(blind)
    x, d = m.x0.copy(), 0.0
    for k in range(101):
        x, d, xc = obs0(x, d, y_meas[k], u[k])
        x, d = np.array(x).ravel(), float(d)
    assert abs(float(m.measure(xc)) - m.y_remnant - y_meas[100]) > 0.9 * offset


def test_hocp_track_runs_mpc_with_the_outputs_of_the_other_controllers(tmp_path):
    """``hocp track --controller mpc`` writes what ``--controller pi`` does: the same
    table columns and summary keys; its commands stay within the DAC range."""
    import json
    import subprocess

    from hysteresis_ocp import io
    outs = {}
    for name in ("pi", "mpc"):
        out = tmp_path / name
        proc = subprocess.run([sys.executable, "-m", "hysteresis_ocp.cli.main", "track",
                               "--controller", name, "--config", "oty77-rod.yaml",
                               "--freq", "1000", "--periods", "2", "--out", str(out), "--quiet"],
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
        outs[name] = (io.read_table(out / "track.csv"), json.loads((out / "summary.json").read_text()))
    (t_pi, s_pi), (t_mpc, s_mpc) = outs["pi"], outs["mpc"]
    assert set(t_pi) == set(t_mpc) and set(s_pi) == set(s_mpc)
    assert s_mpc["controller"] == "mpc" and s_mpc["percent_rms_error_measured"] < \
        s_pi["percent_rms_error_measured"]
    assert np.nanmax(np.abs(t_mpc["u_V"])) <= 10.0


def test_observer_estimates_the_output_scale(design_model):
    """The design model with its force coefficient a1 3 % up as the plant: its measured
    displacement is 1.03 times the model's (the force law is linear in a1). From s = 1
    the observer's scale estimate (``output_scale_step_rms``) comes within a tenth of the
    3 % in 2000 samples (0.2 s) of a 200 Hz DAC sine, and moves monotonically there."""
    import casadi as ca

    from hysteresis_ocp.config.loader import override_config
    m = design_model
    assert m.settings.observer.output_scale_step_rms > 0
    a1 = m.plant.cfg.force.a1_N_per_A_m
    plant = build_plant(override_config(m.plant.cfg, [f"force.a1_N_per_A_m={1.03 * a1!r}"]),
                        quantize=False)
    n = 2000
    u = 1.5 * np.sin(2 * np.pi * 200 * plant.dt * np.arange(n))
    y = plant.simulate(u, s0=m.x0, noise=np.zeros((2, n)))["y_meas"] - 1.03 * m.y_remnant
    x, d, sc = ca.MX.sym("x", m.n), ca.MX.sym("d", m.p), ca.MX.sym("s", 2)
    yk, uk = ca.MX.sym("y"), ca.MX.sym("u")
    xc, dc, scc = mpc.correct(m, x, d, yk, sc)
    step = ca.Function("observer", [x, d, sc, yk, uk], [*mpc.predict(m, xc, dc, uk), scc])
    xv, dv, sv = m.x0, np.zeros(m.p), np.array([1.0, 0.01])
    s_hist = []
    for k in range(n):
        xv, dv, sv = step(xv, dv, sv, y[k], u[k])
        s_hist.append(float(sv[0]))
    assert abs(s_hist[-1] - 1.03) <= 0.1 * 0.03
    assert np.all(np.diff(s_hist[::100]) > 0)


def test_an_update_interval_beyond_the_horizon_is_refused():
    from hysteresis_ocp.errors import ConfigError
    data = load_config("oty77-rod.yaml").model_dump()
    data["control"]["mpc"] = {"horizon_samples": 8, "update_interval_samples": 9}
    with pytest.raises(ConfigError, match="update_interval_samples: 9 is beyond horizon_samples 8"):
        validate_config(data)


def test_a_qp_step_that_is_not_the_optimum_is_flagged():
    """A reference the QP cannot use (NaN): whatever the solver returns is not the box
    QP's optimum, and the sample is flagged, the plan kept within the DAC range; a
    finite reference's step is the optimum and not flagged."""
    cfg = linear_config()
    model = mpc.build_model(build_plant(cfg), cfg.control.mpc)
    update = mpc.feedback_function(model)
    plan0 = np.linspace(0.01, 0.02, N)
    zeros = (np.zeros(model.n), 0.0)
    plan, flag = update(*zeros, plan0, np.zeros(model.n), np.zeros(N), np.zeros(N),
                        np.full(N, np.nan), 0.0, 1.0)
    plan = np.array(plan).ravel()
    assert float(flag) == 1 and np.all(np.abs(plan) <= model.u_bound)
    plan, flag = update(*zeros, plan0, np.zeros(model.n), np.zeros(N), np.zeros(N),
                        np.full(N, 1e-7), 0.0, 1.0)
    assert np.all(np.isfinite(np.array(plan))) and float(flag) == 0


def test_an_mpc_without_an_input_weight_is_refused():
    from hysteresis_ocp.errors import ConfigError
    data = load_config("oty77-rod.yaml").model_dump()
    data["control"]["mpc"] = {"weights": {"R_per_V2_s": 0.0, "Rd_per_V2_s": 0.0}}
    with pytest.raises(ConfigError, match="R_per_V2_s, Rd_per_V2_s: one of them must be > 0"):
        validate_config(data)
