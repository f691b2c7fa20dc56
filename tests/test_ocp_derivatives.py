"""The structured Jacobian and Hessian of the multiple-shooting NLP equal CasADi's own
automatic derivatives of the same NLP, on a small hysteretic problem."""
import casadi as ca
import numpy as np

from conftest import variant
from hysteresis_ocp.ocp import MultipleShooting, tracking_problem


def test_assembled_derivatives_match_automatic_ones():
    cfg = variant(material={"grid": {"n_coercive": 2, "n_interaction": 8},
                            "smoothing_width_A_per_m": 3000.0},
                  protocol={"magnetization": None}, ocp={"ipopt": {"max_iter": 1}})
    ms = MultipleShooting(tracking_problem(cfg, 1000, periods=0.5), rms_in_nlp=True)
    w, g, gain = ms.nlp["x"], ms.nlp["g"], ms.nlp["p"]
    lam_f, lam_g = ca.MX.sym("lf"), ca.MX.sym("lg", g.numel())
    auto_jac = ca.Function("aj", [w], [ca.jacobian(g, w)])
    auto_hess = ca.Function("ah", [w, gain, lam_f, lam_g],
                            [ca.hessian(lam_f * ms.nlp["f"] + ca.dot(lam_g, g), w)[0]])
    k = 1.03                       # an output gain (a calibrated force scale), not 1
    rng = np.random.default_rng(1)
    x = ms.w0 * (1 + 0.01 * rng.standard_normal(ms.w0.size))
    lg = rng.standard_normal(g.numel())
    J_ours = np.array(ca.densify(ms.jac_g(x, k)[1]))
    J_auto = np.array(ca.densify(auto_jac(x)))
    assert np.allclose(J_ours, J_auto, rtol=1e-9, atol=1e-12 * np.abs(J_auto).max())
    H_ours = np.array(ca.densify(ms.hessian_function(exact=True)(x, k, 0.7, lg)))
    H_auto = np.triu(np.array(ca.densify(auto_hess(x, k, 0.7, lg))))
    assert np.allclose(H_ours, H_auto, rtol=1e-8, atol=1e-10 * np.abs(H_auto).max())
    # Gauss-Newton: the same without the dynamics' curvature, i.e. with the stage
    # multipliers zero (only the rms-current bound's, the last constraint, is kept)
    only_rms = np.where(np.arange(g.numel()) == g.numel() - 1, lg, 0.0)
    H_gn = np.array(ca.densify(ms.hessian_function(exact=False)(x, k, 0.7, lg)))
    H_gn_auto = np.triu(np.array(ca.densify(auto_hess(x, k, 0.7, only_rms))))
    assert np.allclose(H_gn, H_gn_auto, rtol=1e-8, atol=1e-10 * np.abs(H_gn_auto).max())
    assert np.abs(H_gn - H_ours).max() > 1e-3 * np.abs(H_ours).max()   # they do differ
    # positive semidefinite for a nonnegative cost factor and bound multiplier
    H_pos = np.array(ca.densify(ms.hessian_function(exact=False)(x, k, 0.7, np.abs(lg))))
    assert np.linalg.eigvalsh(H_pos + np.triu(H_pos, 1).T).min() > -1e-12 * np.abs(H_pos).max()


def test_warm_start_reproduces_the_solution_in_few_iterations():
    cfg = variant(material={"grid": {"n_coercive": 2, "n_interaction": 8},
                            "smoothing_width_A_per_m": 10000.0},
                  protocol={"magnetization": None}, numerics={"substeps": 1},
                  # an input weight that makes the minimizer unique well beyond IPOPT's
                  # tolerance (at the default 1e-6, lead-in inputs are nearly free)
                  ocp={"weights": {"R_per_V2_s": 1e-3}, "ipopt": {"tol": 1e-11}})
    first = MultipleShooting(tracking_problem(cfg, 1000, periods=1))
    cold = first.solve()
    again = MultipleShooting(tracking_problem(cfg, 1000, periods=1), scale_like=first)
    warm = again.solve(warm=cold)
    assert cold.success and warm.success
    assert warm.iterations <= 5 and 4 * warm.iterations < cold.iterations, (warm.iterations, cold.iterations)
    assert np.max(np.abs(warm.u - cold.u)) <= 1e-5 * np.max(np.abs(cold.u))
