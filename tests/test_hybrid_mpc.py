"""Controller hybrid_mpc (control/hybrid_mpc.py): on the linear plant its command is u*
plus the finite-horizon LQ law on the deviation from the nominal (a backward Riccati
recursion in numpy, tests/test_mpc.py's), and without a deviation it plays u* exactly."""
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from hysteresis_ocp.control import ClosedLoop, controller
from hysteresis_ocp.control import mpc
from hysteresis_ocp.plant import build_plant

sys.path.insert(0, str(Path(__file__).parent))
from test_mpc import N, linear_config, lq_first_command, numpy_model  # noqa: E402

LAW = controller("hybrid_mpc")


@pytest.fixture(scope="module")
def linear():
    cfg = linear_config()
    rig, design = build_plant(cfg, quantize=False), build_plant(cfg)
    return rig, design, LAW.model_of(design)


def command_function(model):
    """hybrid_mpc's one sample as a Function of (y*_k, y_meas,k, u*_k, state)."""
    y_star, y_meas, u_ff = ca.MX.sym("y_star"), ca.MX.sym("y_meas"), ca.MX.sym("u_ff")
    state = ca.MX.sym("state", LAW.state_size(model))
    u, e, state_next, flag = LAW.command(y_star, y_star, y_meas, u_ff, state, None, 1e-4, model)
    return ca.Function("sample", [y_star, y_meas, u_ff, state], [u, state_next, flag])


def test_the_command_is_u_star_plus_the_lq_law_on_the_deviation(linear):
    """From random deviation states [dx; d; plan; du_prev] and measurements: the corrected
    estimate (the Kalman filter's update [dx; d] += K nu) and the command against u*_k plus
    the LQ law's first input on z = [dx; du_prev], the reference -d over the horizon (the
    output disturbance held), to 1e-9 of the deviation; the state advances by A, B."""
    rig, _, model = linear
    # the model's Jacobians (state of the plant's layout) against the plant's equations
    # written out (three states): the same Markov parameters C A^j B
    An, Bn, Cn = numpy_model(rig)
    A, B, C = model.A, model.B, model.C
    markov = [C @ np.linalg.matrix_power(A, j) @ B for j in range(N)]
    assert np.allclose(markov, [Cn @ np.linalg.matrix_power(An, j) @ Bn for j in range(N)],
                       rtol=1e-10, atol=0)
    n = model.n
    f = command_function(model)
    rng = np.random.default_rng(7)
    for _ in range(5):
        dx = 1e-9 * rng.standard_normal(n)
        d, du_prev, u_star = 1e-7 * rng.standard_normal(), 0.05 * rng.standard_normal(), \
            rng.uniform(-2, 2)
        y_star = 1e-5 * rng.standard_normal()
        y_meas = y_star + C @ dx + d + 2e-7 * rng.standard_normal()
        state = np.concatenate([dx, [d], 0.01 * rng.standard_normal(N), [du_prev]])
        u, state_next, flag = (np.array(v).ravel() for v in f(y_star, y_meas, u_star, state))
        nu = y_meas - y_star - C @ dx - d
        xc, dc = dx + model.gain[:n] * nu, d + model.gain[n] * nu
        du = lq_first_command(A, B, C, xc, du_prev, np.full(N, -dc), rig.dt)
        assert abs(u[0] - (u_star + du)) <= 1e-9 * abs(du) and abs(du) > 1e-3
        assert np.allclose(state_next[:n], A @ xc + B * du, rtol=1e-9, atol=1e-18)
        assert np.isclose(state_next[-1], du) and flag[0] == 0


def test_without_a_deviation_it_plays_u_star(linear):
    """The nominal y* is the rig's own response to u* (the same linear plant, no noise, no
    quantization): every command is u* to 1e-12 V and the measurement follows y*."""
    rig, design, _ = linear
    loop = ClosedLoop(rig)
    n = 200
    t = rig.dt * np.arange(n)
    u_star = 1.5 * np.sin(2 * np.pi * 300 * t) + 0.4 * np.sin(2 * np.pi * 1100 * t)
    r = np.zeros(n + 1)
    ol = loop.run(r, u_star, controller="open_loop", noise=np.zeros((2, n)))
    y_star = ol["y_meas"]
    res = loop.run(r, u_star, controller="hybrid_mpc", y_nominal=y_star, design=design,
                   noise=np.zeros((2, n)))
    assert np.max(np.abs(res["u"][:-1] - u_star)) <= 1e-12
    assert np.max(np.abs(res["y_meas"] - y_star)) <= 1e-12 * np.max(np.abs(y_star))
    assert np.max(np.abs(y_star)) > 1e-7


def test_describe_gains_names_the_settings(linear):
    """The record of a run names the horizon, update interval and weights with units."""
    _, _, model = linear
    described = LAW.describe_gains(LAW.config_gains(None), 0.1, model)
    assert described["horizon_samples"] == N and described["update_interval_samples"] == 1
    assert np.isclose(described["horizon_s"], N * model.plant.dt)
    assert described["Q_per_m2_s"] == model.settings.weights.Q_per_m2_s
    assert controller("mpc").describe_gains(None, 0.1, model)["update_interval_samples"] == model.M


def test_the_sensitivity_script_is_the_controllers_loop(linear):
    """experiments/mpc_sensitivity.py's linear loop (the unconstrained QP's law in closed
    form) against the controller itself on the linearized plant, y = C x + w for a random
    output disturbance w: the same measurements to 1e-10."""
    import importlib.util
    path = Path(__file__).parent.parent / "experiments" / "mpc_sensitivity.py"
    spec = importlib.util.spec_from_file_location("mpc_sensitivity", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    _, _, m = linear
    Acl, Bw, Ccl, Dw = script.loop_matrices(m)
    f = command_function(m)
    w = 1e-7 * np.random.default_rng(0).standard_normal(40)
    z, x, state = np.zeros(Acl.shape[0]), np.zeros(m.n), LAW.initial_state(m)
    for k in range(w.size):
        y = m.C @ x + w[k]
        assert abs(Ccl @ z + Dw * w[k] - y) <= 1e-10 * np.max(np.abs(w))
        u, state, _ = f(0.0, y, 0.0, state)
        state = np.array(state).ravel()
        z, x = Acl @ z + Bw * w[k], m.A @ x + m.B * float(u)
    assert np.max(np.abs(x)) > 0                                   # it did act


def test_control_hybrid_mpc_overrides_control_mpc():
    """hybrid_mpc runs with control.hybrid_mpc where set (its weights in the QP's
    Hessian), control.mpc's otherwise; mpc keeps control.mpc's."""
    from hysteresis_ocp.config.loader import validate_config
    data = linear_config().model_dump()
    own = {**data["control"]["mpc"], "weights": {"Q_per_m2_s": 1e12, "R_per_V2_s": 0.0,
                                                  "Rd_per_V2_s": 426.0}}
    cfg = validate_config({**data, "control": {**data["control"], "hybrid_mpc": own}})
    design = build_plant(cfg)
    m, m_mpc = LAW.model_of(design), controller("mpc").model_of(design)
    assert m.settings.weights.Rd_per_V2_s == 426.0 and m_mpc.settings.weights.Rd_per_V2_s == 2e-3
    D = np.eye(N) - np.eye(N, k=-1)
    assert np.allclose(m.hessian - m_mpc.hessian, 2 * design.dt * (426.0 - 2e-3) * D.T @ D)


def test_a_short_horizon_is_refused_for_mpc_not_for_hybrid_mpc():
    """hybrid_mpc runs every sample: control.mpc's update interval does not bound its
    horizon, while mpc's own section is refused."""
    from hysteresis_ocp.config import load_config, validate_config
    from hysteresis_ocp.errors import ConfigError
    data = load_config("oty77-rod.yaml").model_dump()
    data["control"]["hybrid_mpc"] = {"horizon_samples": 4}
    assert validate_config(data).control.hybrid_mpc.horizon_samples == 4
    data["control"]["mpc"] = {"horizon_samples": 4}
    with pytest.raises(ConfigError, match="update_interval_samples: 5 is beyond horizon_samples 4"):
        validate_config(data)
