"""The HEM's history derivatives (closed-form kernel partials chained in numpy) equal
CasADi's automatic derivatives of the same run unrolled, and finite differences."""
import casadi as ca
import numpy as np
import pytest

from hysteresis_ocp.hem import HEM, KernelParameters, LogNormal, Normal
from hysteresis_ocp.hem.kernel import kernel_partials, kernel_update, kernel_update_with_slope
from hysteresis_ocp.hem.sensitivity import HistorySensitivity

KERNEL = KernelParameters(eta=1 / 3.3, M_R=190e3, gamma=2 * (1 / 3.3) / 3000.0**2,
                          tau=2e-5)
DT = 5e-5


def small_hem():
    return HEM(KERNEL, LogNormal(4e3, 0.6), Normal(0.0, 8e3), 3, 4)


def history(L, rng):
    """A field history through the switching fields of the small grid, A/m."""
    t = np.arange(1, L + 1) / L
    return 12e3 * np.sin(2 * np.pi * 1.3 * t) + 1e3 * rng.standard_normal(L)


def unrolled(hem, L):
    """(X, H) -> (M, x_L) by the model's own step, unrolled in SX."""
    X, H = ca.SX.sym("X", hem.n), ca.SX.sym("H", L)
    x, Ms = X, []
    for t in range(L):
        x, M = hem.step_function(x, H[t], DT)
        Ms.append(M)
    return X, H, ca.vertcat(*Ms), x


@pytest.mark.parametrize("thermal", [True, False])
def test_kernel_partials_match_automatic_and_finite_differences(thermal):
    p = KernelParameters(**{**KERNEL.__dict__, "thermal_average": thermal})
    x, He = ca.SX.sym("x"), ca.SX.sym("He")
    x1, M1, a, b, mx, mh = kernel_partials(x, He, 4e3, DT, p)
    ref = kernel_update(x, He, 4e3, DT, p)
    f = ca.Function("f", [x, He], [x1, M1, a, b, mx, mh, ca.jacobian(ref[0], x),
                                   ca.jacobian(ref[0], He), kernel_update_with_slope(x, He, 4e3, DT, p)[2],
                                   ref[0], ref[1]])
    for xv in (0.03, 0.4, 0.97):
        for Hv in np.linspace(-9e3, 9e3, 13):
            o = [float(v) for v in f(xv, Hv)]
            assert o[0] == o[9] and o[1] == o[10]          # the same update
            assert o[2] == pytest.approx(o[6], rel=1e-12, abs=1e-300)
            assert o[3] == pytest.approx(o[7], rel=1e-10, abs=1e-14)
            # total slope = partial by H + partial by x' times dx'/dH
            assert o[5] + o[4] * o[3] == pytest.approx(o[8], rel=1e-10)
            # dM'/dx' by a finite difference of the magnetization at fixed x'
            h = 1e-6
            Mp = ca.Function("m", [x, He], [kernel_partials(x, He, 4e3, 0.0, p)[1]])
            # with dt = 0 the fraction is unchanged, so M(x) is the magnetization at x
            fd = (float(Mp(xv + h, Hv)) - float(Mp(xv - h, Hv))) / (2 * h)
            o0 = [float(v) for v in ca.Function("g", [x, He], list(kernel_partials(x, He, 4e3, 0.0, p)))(xv, Hv)]
            assert o0[4] == pytest.approx(fd, rel=1e-6)


def test_history_jacobian_and_hessian_equal_automatic_ones():
    hem, rng = small_hem(), np.random.default_rng(3)
    L = 14
    sens = HistorySensitivity(hem, DT, compiled=False)
    X, H, M, xL = unrolled(hem, L)
    lam, mu = rng.standard_normal(L), rng.standard_normal(hem.n)
    z = ca.vertcat(X, H)
    auto = ca.Function("a", [X, H], [ca.jacobian(M, H), ca.jacobian(M, X), ca.jacobian(xL, H),
                                     ca.jacobian(xL, X),
                                     ca.hessian(ca.dot(lam, M) + ca.dot(mu, xL), z)[0], M, xL])
    x0 = rng.uniform(0.05, 0.95, hem.n)
    Hs = history(L, rng)
    JH_a, JX_a, QH_a, QX_a, Hess_a, M_a, xL_a = (np.array(ca.densify(v)) for v in auto(x0, Hs))
    r = sens.run(x0, Hs)
    assert np.allclose(r.M, M_a.ravel(), rtol=1e-13, atol=0)
    assert np.allclose(r.x[:, -1], xL_a.ravel(), rtol=1e-13, atol=1e-16)
    JH, JX, QH, qX = sens.jacobian(r)
    scale = np.abs(JH_a).max()
    assert np.abs(JH - JH_a).max() <= 1e-10 * scale
    assert np.abs(JX - JX_a).max() <= 1e-10 * np.abs(JX_a).max()
    assert np.abs(QH - QH_a).max() <= 1e-10 * np.abs(QH_a).max()
    assert np.allclose(np.diag(qX), QX_a, rtol=1e-10, atol=1e-14)
    assert np.count_nonzero(np.abs(np.triu(JH_a, 1)) > 0) == 0     # causal
    HH, HX, hXX = sens.hessian(r, lam, mu)
    n = hem.n
    assert np.abs(HH - Hess_a[n:, n:]).max() <= 1e-9 * np.abs(Hess_a[n:, n:]).max()
    assert np.abs(HX - Hess_a[:n, n:]).max() <= 1e-9 * np.abs(Hess_a[:n, n:]).max()
    assert np.allclose(hXX, np.diag(Hess_a[:n, :n]), rtol=1e-9, atol=1e-9 * np.abs(hXX).max())
    assert np.abs(Hess_a[:n, :n] - np.diag(np.diag(Hess_a[:n, :n]))).max() == 0


def test_history_jacobian_against_finite_differences_compiled():
    """The compiled path, and an independent check: central differences of the run."""
    hem, rng = small_hem(), np.random.default_rng(5)
    L = 10
    sens = HistorySensitivity(hem, DT)
    x0, Hs = rng.uniform(0.05, 0.95, hem.n), history(L, rng)
    JH, *_ = sens.jacobian(sens.run(x0, Hs))
    h = 0.5
    for s in (0, 4, 9):
        Hp, Hm = Hs.copy(), Hs.copy()
        Hp[s] += h
        Hm[s] -= h
        fd = (sens.run(x0, Hp).M - sens.run(x0, Hm).M) / (2 * h)
        assert np.allclose(JH[:, s], fd, rtol=1e-5, atol=1e-7 * np.abs(JH).max())
