"""Direct multiple shooting in the linear limit equals the independently computed
discrete-time LQ tracking solution (lifted least squares of simulated impulse responses)."""
import numpy as np
import pytest

from conftest import variant
from hysteresis_ocp.ocp import MultipleShooting, tracking_problem
from hysteresis_ocp.plant import Actuator


@pytest.fixture(scope="module", params=[0.0, 5e-4], ids=["no-lead-in", "lead-in"])
def linear_solution(request):
    # R = 1e-3, not the default 1e-6: with 1e-6 the inputs next to the lead-in are nearly
    # free, and IPOPT's tolerance there, not the transcription, sets the agreement
    # (2.4e-6 relative with the adaptive barrier update, 5.7e-7 with the monotone one)
    cfg = variant(material={"kernel": "reversible", "grid": {"n_coercive": 1, "n_interaction": 2}},
                  numerics={"substeps": 1}, protocol={"magnetization": None},
                  ocp={"rms_current_bound": False, "weights": {"R_per_V2_s": 1e-3},
                       "ipopt": {"tol": 1e-12},
                       "reference": {"lead_in_s": request.param}})
    act = Actuator(cfg, quantize=False)
    problem = tracking_problem(cfg, 1000, amplitude=10e-6, periods=4, actuator=act)
    return act, problem, MultipleShooting(problem).solve()


def lq_by_least_squares(act, problem):
    """min 1/2 dt sum Q (y - r)^2 + R u^2 with y = y_free + G u, G from an impulse; no
    tracking over the lead-in."""
    N, s0 = problem.N, problem.prepared.state
    free = act.simulate(np.zeros(N), s0=s0)["y"][1:]
    impulse = act.simulate(np.r_[1.0, np.zeros(N - 1)], s0=s0)["y"][1:] - free
    G = np.zeros((N, N))
    for j in range(N):
        G[j:, j] = impulse[:N - j]
    r = np.nan_to_num(problem.reference_full[1:]) + problem.prepared.y_remnant
    q, rho = np.sqrt(problem.Q * problem.dt), np.sqrt(problem.R * problem.dt)
    q = q * problem.tracked[1:]
    A = np.vstack([q[:, None] * G, rho * np.eye(N)])
    b = np.concatenate([q * (r - free), np.zeros(N)])
    return np.linalg.lstsq(A, b, rcond=None)[0]


def test_linear_limit_equals_lq_solution(linear_solution):
    act, problem, res = linear_solution
    assert res.success, res.status
    u_lq = lq_by_least_squares(act, problem)
    assert np.max(np.abs(u_lq)) < problem.u_max          # bounds inactive: a pure LQ problem
    lead, scale = problem.lead_in, np.max(np.abs(u_lq))
    # measured 3.6e-9 after a lead-in
    assert np.max(np.abs(res.u[lead:] - u_lq[lead:])) <= 1e-7 * scale
    # lead-in inputs act on the cost only through later samples: less determined (2.3e-8)
    assert np.max(np.abs(res.u[:lead] - u_lq[:lead]), initial=0) <= 1e-6 * scale


def test_predicted_displacement_is_what_the_simulator_does(linear_solution):
    act, problem, res = linear_solution
    sim = act.simulate(res.u, s0=problem.prepared.state)
    assert np.max(np.abs(sim["y"] - problem.prepared.y_remnant - res.y)) <= 1e-12 * np.ptp(res.y)
