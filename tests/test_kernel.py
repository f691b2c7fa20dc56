"""Tests of the rate-dependent 180-degree HEM kernel (hysteresis_ocp.hem.kernel) and of
the quadrature of the macroscopic model (hysteresis_ocp.hem.model).

The closed forms of the kernel are checked against direct numerical quadrature of their
definitions for the piecewise-quadratic Helmholtz energy (2), in the absorbed-permeability
convention (G(M) = psi(M) - He M, Hc = eta (M_R - M_I)):

    p(+-) = (1/tau) exp(-gamma G(M_I)) / int_{M_I}^inf exp(-gamma G) dM
    <M+>  = int_{M_I}^inf M exp(-gamma G) dM / int_{M_I}^inf exp(-gamma G) dM      (7)

and the mirror images over (-inf, -M_I] for p(-+) and <M->. All quadratures work on the
exponent shifted by its minimum over the integration interval, so nothing overflows, and
return logarithms, so nothing underflows.

Run with ``-s`` to see the measured quadrature-convergence table of test (f).
"""
import math
import warnings
from dataclasses import replace
from functools import lru_cache

import casadi as ca
import numpy as np
import pytest
import scipy.special as sc
from scipy.integrate import IntegrationWarning, quad
from scipy.linalg import expm

from hysteresis_ocp.hem import HEM, KernelParameters, LogNormal, Normal, Tabulated
from hysteresis_ocp.hem.kernel import (fraction_step, kernel_update, kernel_update_with_slope,
                                       local_magnetization, log_inverse_erfcx_args,
                                       switching_rates)

ETA_PAPER = 1 / 3.3
M_R = 190e3


def gamma_for(a, eta):
    """gamma such that the erfcx argument scale sqrt(gamma / (2 eta)) equals a (1/(A/m))."""
    return 2 * eta * a * a


# moderately sharp: switching width 1/a = 100 A/m
SHARP = KernelParameters(eta=0.3, M_R=M_R, gamma=gamma_for(1e-2, 0.3), tau=1e-4)
# smooth: switching width 10 kA/m
SMOOTH = KernelParameters(eta=ETA_PAPER, M_R=M_R, gamma=gamma_for(1e-4, ETA_PAPER), tau=1e-3)
# the paper's Table 1 values (gamma = mu0 gamma_SI): a = 16 per A/m
PAPER = KernelParameters(eta=ETA_PAPER, M_R=M_R, gamma=4e-7 * math.pi * 1.23e8, tau=1.15e-4)
# design kernel for the macroscopic tests: switching width ~1 kA/m, overdrive rate
# (gamma/tau)(He - Hc) = 1e4 1/s at 1 kA/m past the threshold (0.1 ms switching)
DESIGN_GAMMA = gamma_for(1e-3, ETA_PAPER)
DESIGN = KernelParameters(eta=ETA_PAPER, M_R=M_R, gamma=DESIGN_GAMMA, tau=DESIGN_GAMMA / 10)
# the calibrated densities of configs/oty77.yaml
COERCIVE = LogNormal(median=4.0e3, sigma=0.6)
INTERACTION = Normal(mean=0.0, std=30.0e3)


# =========================================================================================
# reference: quadrature of the Boltzmann integrals of the piecewise-quadratic energy (2)
# =========================================================================================
def helmholtz(M, p: KernelParameters, M_I: float) -> float:
    """Piecewise-quadratic Helmholtz energy (2), absorbed-permeability convention."""
    if M >= M_I:
        return 0.5 * p.eta * (M - p.M_R) ** 2
    if M <= -M_I:
        return 0.5 * p.eta * (M + p.M_R) ** 2
    return 0.5 * p.eta * (M_I - p.M_R) * (M * M / M_I - p.M_R)


def _integrate(f, lo, hi, points=()):
    pts = [t for t in points if lo < t < hi]
    with warnings.catch_warnings():   # "roundoff detected" at epsrel 1e-13: ~1e-14 reached
        warnings.simplefilter("ignore", IntegrationWarning)
        value, _ = quad(f, lo, hi, points=pts or None, epsabs=0.0, epsrel=1e-13, limit=500)
    return value


def boltzmann_well(He, Hc, p: KernelParameters, well: int):
    """(log rate, log deviation) of the + (well=+1) or - (well=-1) well, by quadrature.

    rate: p(+-) for the + well, p(-+) for the - well, 1/s.
    deviation: |<M> - M_vertex|, the distance of the Boltzmann average (7) from the well
    minimum of the parabola, M_vertex = He/eta +- M_R.
    The well is written in the coordinate u = well (M - well M_I) >= 0.
    """
    M_I = p.M_R - Hc / p.eta
    assert M_I > 0, "Hc must stay below eta M_R"
    edge = well * M_I

    def g(u):                      # gamma * Gibbs energy along the well
        M = edge + well * u
        return p.gamma * (helmholtz(M, p, M_I) - He * M)

    u_v = well * (He / p.eta + well * p.M_R - edge)      # vertex in u
    width = 1 / math.sqrt(p.gamma * p.eta)               # Gaussian width in M

    def span(lo):
        """Upper limit beyond which exp(-(g - g(lo))) < exp(-800) on [lo, inf)."""
        slope = p.gamma * p.eta * max(lo - u_v, 0.0)     # d g / du at lo (g is convex)
        return lo + (min(40 * width, 800 / slope) if slope > 0 else 40 * width)

    u_min = max(u_v, 0.0)
    g0 = g(u_min)
    Z = _integrate(lambda u: math.exp(-(g(u) - g0)), 0.0, span(u_min), [u_min])
    log_rate = -(g(0.0) - g0) - math.log(Z) - math.log(p.tau)

    # numerator of <u> - u_v; when the vertex is inside the interval the part over
    # [0, 2 u_v] vanishes by symmetry of the parabola, so integrate the positive rest only
    lo = 2 * u_v if u_v > 0 else 0.0
    g_lo = g(lo)
    J = _integrate(lambda u: (u - u_v) * math.exp(-(g(u) - g_lo)), lo, span(lo),
                   [lo + width])
    log_dev = -(g_lo - g0) + math.log(J) - math.log(Z)
    return log_rate, log_dev


# =========================================================================================
# numeric wrappers of the CasADi kernel expressions
# =========================================================================================
@lru_cache(maxsize=None)
def kernel_function(p: KernelParameters) -> ca.Function:
    """(He, Hc, x, dt) -> (p(+-), p(-+), lg1, lg2, M_local(x), x_next, dx_next/dHe,
    dx_next/dx)."""
    He, Hc, x, dt = (ca.SX.sym(n) for n in ("He", "Hc", "x", "dt"))
    r1, r2 = switching_rates(He, Hc, p)
    lg1, lg2 = log_inverse_erfcx_args(He, Hc, p)
    x_next = fraction_step(x, He, Hc, dt, p)
    return ca.Function("kernel", [He, Hc, x, dt],
                       [r1, r2, lg1, lg2, local_magnetization(x, He, Hc, p), x_next,
                        ca.jacobian(x_next, He), ca.jacobian(x_next, x)])


def evaluate(p, He, Hc, x=0.5, dt=0.0):
    return [float(v) for v in kernel_function(p)(He, Hc, x, dt)]


def field_cases(p: KernelParameters, Hcs):
    """(He, Hc) pairs around both thresholds, deep inside and far outside the band."""
    w = 1 / p.a
    cases = []
    for Hc in Hcs:
        for He in (-40e3, -Hc - 8 * w, -Hc - 2 * w, -Hc - 0.3 * w, -Hc, -Hc + 0.5 * w,
                   -Hc + 3 * w, 0.0, Hc - 1.5 * w, Hc, Hc + 0.2 * w, Hc + 5 * w, 40e3):
            cases.append((He, Hc))
    return cases


PARAMETER_SETS = {"sharp": (SHARP, (300.0, 5e3, 30e3)),
                  "smooth": (SMOOTH, (1e3, 10e3, 40e3))}
RATE_CASES = [pytest.param(p, He, Hc, id=f"{name}-He{He:.0f}-Hc{Hc:.0f}")
              for name, (p, Hcs) in PARAMETER_SETS.items() for He, Hc in field_cases(p, Hcs)]


# =========================================================================================
# (a) switching likelihoods against quadrature
# =========================================================================================
@pytest.mark.parametrize("p, He, Hc", RATE_CASES)
def test_switching_rates_match_quadrature(p, He, Hc):
    r1, r2, lg1, lg2 = evaluate(p, He, Hc)[:4]
    log_r1, _ = boltzmann_well(He, Hc, p, +1)
    log_r2, _ = boltzmann_well(He, Hc, p, -1)
    # the rates themselves, where representable
    for got, log_ref in ((r1, log_r1), (r2, log_r2)):
        if log_ref > math.log(1e-300):
            assert got == pytest.approx(math.exp(log_ref), rel=1e-7)
        else:
            assert got < 1e-290
    # and the log-likelihoods everywhere (the step works with these)
    log_pref = math.log(p.rate_prefactor)
    for got, log_ref in ((lg1 + log_pref, log_r1), (lg2 + log_pref, log_r2)):
        assert got == pytest.approx(log_ref, rel=1e-13, abs=1e-7)


def test_switching_rates_mirror_symmetry():
    for He, Hc in field_cases(SHARP, (300.0, 5e3)):
        r1, r2 = evaluate(SHARP, He, Hc)[:2]
        m1, m2 = evaluate(SHARP, -He, Hc)[:2]
        assert (r1, r2) == (pytest.approx(m2, rel=1e-15), pytest.approx(m1, rel=1e-15))


def test_switching_rate_derivative_matches_finite_differences():
    He, Hc = ca.SX.sym("He"), ca.SX.sym("Hc")
    lg1, lg2 = log_inverse_erfcx_args(He, Hc, SHARP)
    f = ca.Function("f", [He, Hc], [lg1, lg2, ca.jacobian(ca.vertcat(lg1, lg2), He)])
    Hc0, h = 5e3, 1e-3
    for He0 in (-5.5e3, -5.02e3, -4.99e3, -4.9e3, 0.0, 4.95e3, 5.01e3, 7e3):
        d = np.array(f(He0, Hc0)[2]).ravel()
        up, dn = np.array(f(He0 + h, Hc0)[:2]).ravel(), np.array(f(He0 - h, Hc0)[:2]).ravel()
        assert d == pytest.approx((up - dn) / (2 * h), rel=1e-6, abs=1e-9)


def test_switching_rate_derivative_at_the_threshold():
    He, Hc = ca.SX.sym("He"), ca.SX.sym("Hc")
    lg1, _ = log_inverse_erfcx_args(He, Hc, SHARP)
    f = ca.Function("f", [He, Hc], [ca.jacobian(lg1, He)])
    expected = -2 * SHARP.a / math.sqrt(math.pi)     # d/dHe of -log erfcx(-a (He + Hc))
    assert float(f(-5e3, 5e3)) == pytest.approx(expected, rel=1e-10)


# =========================================================================================
# (b) Boltzmann well averages (7) against quadrature
# =========================================================================================
@pytest.mark.parametrize("p, He, Hc", RATE_CASES)
@pytest.mark.parametrize("well", [+1, -1], ids=["x=1", "x=0"])
def test_local_magnetization_matches_boltzmann_average(p, He, Hc, well):
    x = 1.0 if well > 0 else 0.0
    M = evaluate(p, He, Hc, x=x)[4]
    vertex = He / p.eta + well * p.M_R
    got = well * (M - vertex)          # distance of <M> from the well minimum, >= 0
    _, log_dev = boltzmann_well(He, Hc, p, well)
    ref = math.exp(log_dev)
    # M - vertex cancels: allow the rounding of M itself on top of the 1e-8
    assert abs(got - ref) <= 1e-8 * ref + 4e-16 * (abs(M) + abs(vertex))


def test_local_magnetization_deviation_is_resolved_where_it_matters():
    """The comparison above is not vacuous: near and beyond the threshold the deviation
    is a sizable fraction of the thermal width s and is checked to 1e-8."""
    p, Hc = SHARP, 5e3
    for He in (-Hc - 2 / p.a, -Hc, -Hc + 0.5 / p.a):
        _, log_dev = boltzmann_well(He, Hc, p, +1)
        assert math.exp(log_dev) > 0.05 * p.thermal_scale


def test_local_magnetization_without_thermal_average_is_the_well_minimum():
    p = KernelParameters(SHARP.eta, SHARP.M_R, SHARP.gamma, SHARP.tau, thermal_average=False)
    for x in (0.0, 0.3, 1.0):
        M = evaluate(p, -4.9e3, 5e3, x=x)[4]
        assert M == pytest.approx(-4.9e3 / p.eta + p.M_R * (2 * x - 1), rel=1e-15)


# =========================================================================================
# (c) fraction step: exact ODE solution, limits, underflow
# =========================================================================================
STEP_CASES = [(-5.3e3, 5e3), (-5.1e3, 5e3), (-5e3, 5e3), (-4.95e3, 5e3), (4.9e3, 5e3),
              (5.05e3, 5e3), (-30.0, 50.0), (0.0, 50.0), (70.0, 50.0)]


@pytest.mark.parametrize("He, Hc", STEP_CASES)
@pytest.mark.parametrize("dt", [1e-4, 3e-3, 5e-2])
@pytest.mark.parametrize("x", [0.0, 0.25, 1.0])
def test_fraction_step_is_exact_solution_for_constant_rates(He, Hc, dt, x):
    r1, r2, *_, x_next, _, _ = evaluate(SHARP, He, Hc, x=x, dt=dt)
    generator = np.array([[-r1, r2], [r1, -r2]])      # d/dt (x+, x-) for frozen rates
    exact = (expm(generator * dt) @ np.array([x, 1 - x]))[0]
    assert x_next == pytest.approx(exact, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("He, Hc", STEP_CASES)
def test_fraction_step_limits(He, Hc):
    x = 0.3
    r1, r2 = evaluate(SHARP, He, Hc)[:2]
    assert evaluate(SHARP, He, Hc, x=x, dt=0.0)[5] == pytest.approx(x, abs=1e-16)
    tiny = evaluate(SHARP, He, Hc, x=x, dt=1e-9)[5]
    assert tiny - x == pytest.approx(1e-9 * (-r1 * x + r2 * (1 - x)), rel=1e-5, abs=1e-20)
    x_eq = r2 / (r1 + r2)
    for x0 in (0.0, x, 1.0):
        assert evaluate(SHARP, He, Hc, x=x0, dt=1e6)[5] == pytest.approx(x_eq, rel=1e-12,
                                                                         abs=1e-300)


@pytest.mark.parametrize("He", [0.0, 2e3, -2e3, 4.9e3, -4.9e3, 4.99e3])
@pytest.mark.parametrize("x", [0.0, 0.4, 1.0])
def test_fraction_step_frozen_when_both_rates_underflow(He, x):
    """Paper kernel (a = 16 per A/m), He inside the band: both rates are exp(-1e6..1e10)."""
    r1, r2, lg1, lg2, _, x_next, d_He, d_x = evaluate(PAPER, He, 5e3, x=x, dt=1e-4)
    assert r1 == 0.0 and r2 == 0.0
    assert np.isfinite(lg1) and np.isfinite(lg2)
    assert np.all(np.isfinite([x_next, d_He, d_x]))
    assert x_next == pytest.approx(x, abs=1e-16)
    assert d_x == pytest.approx(1.0, abs=1e-15)
    assert d_He == 0.0


@pytest.mark.parametrize("He, x_final", [(5.01e3, 1.0), (-5.01e3, 0.0)])
def test_fraction_step_overdrive_switches_completely_with_finite_derivative(He, x_final):
    _, _, _, _, _, x_next, d_He, d_x = evaluate(PAPER, He, 5e3, x=1 - x_final, dt=1e-4)
    assert x_next == pytest.approx(x_final, abs=1e-15)
    assert np.isfinite(d_He) and np.isfinite(d_x)


def test_fraction_step_derivative_matches_finite_differences():
    f = kernel_function(SHARP)
    Hc, dt, x, h = 5e3, 1e-3, 0.3, 1e-3
    for He in (-5.3e3, -5.02e3, -4.97e3, 4.98e3, 5.1e3):
        d_He = float(f(He, Hc, x, dt)[6])
        fd = (float(f(He + h, Hc, x, dt)[5]) - float(f(He - h, Hc, x, dt)[5])) / (2 * h)
        assert d_He == pytest.approx(fd, rel=1e-6, abs=1e-12)


@pytest.mark.parametrize("p", [PAPER, SHARP, DESIGN, SMOOTH,
                               replace(DESIGN, thermal_average=False),
                               replace(DESIGN, mode="rate_independent"),
                               replace(DESIGN, mode="reversible")],
                         ids=["paper", "sharp", "design", "smooth", "no-thermal", "relay",
                              "reversible"])
def test_closed_form_slope_of_the_update_equals_automatic_differentiation(p):
    """kernel_update_with_slope (the simulator's Newton slope) against CasADi's derivative
    of kernel_update, over coercive fields 100 A/m-30 kA/m, effective fields within 20 % of
    them or far off, every fraction and step lengths of a substep to a second."""
    He, Hc, x, dt = (ca.SX.sym(n) for n in ("He", "Hc", "x", "dt"))
    x1, M1 = kernel_update(x, He, Hc, dt, p)
    x2, M2, dM = kernel_update_with_slope(x, He, Hc, dt, p)
    M_check = local_magnetization(x2, He, Hc, p)          # built by another path
    f = ca.Function("both", [x, He, Hc, dt], [x1, M1, x2, M_check, ca.jacobian(M1, He), dM])
    rng = np.random.default_rng(3)
    n = 50000
    hc = np.exp(rng.uniform(np.log(100.0), np.log(3e4), n))
    he = hc * rng.uniform(-1.2, 1.2, n) + rng.normal(0, 1, n) * rng.choice([0.01, 1, 1e2, 3e3], n)
    he[:100] = rng.uniform(-2e5, 2e5, 100)
    xs, dts = rng.uniform(0, 1, n), rng.choice([5e-5, 1e-4, 1.0], n)
    out = [np.array(v).ravel() for v in f.map(n)(xs[None], he[None], hc[None], dts[None])]
    assert np.array_equal(out[0], out[2])
    assert np.allclose(out[1], out[3], rtol=1e-14, atol=1e-9)
    assert np.all(np.isfinite(out[5]))
    # relative to the reversible slope 1/eta where the switching part is small
    err = np.abs(out[5] - out[4]) / np.maximum(np.abs(out[4]), 1 / p.eta)
    assert err.max() <= 1e-11, f"worst He = {he[err.argmax()]}, Hc = {hc[err.argmax()]}"


# =========================================================================================
# (d) rate-independent limit of a single kernel
# =========================================================================================
RELAY_HC = 1000.0


def triangle_wave(amplitude, frequency, samples_per_period, periods=1.5):
    n = int(periods * samples_per_period)
    t = np.arange(n + 1) / (frequency * samples_per_period)
    return amplitude * (2 / np.pi) * np.arcsin(np.sin(2 * np.pi * frequency * t)), t[1]


@pytest.fixture(scope="module")
def triangle():
    """+-3 Hc at 10 Hz, 1 A/m per sample."""
    return triangle_wave(3 * RELAY_HC, 10.0, 12000)


def run_single_kernel(p: KernelParameters, H, dt, x0=0.0):
    """Fractions and magnetization of one kernel (Hc = RELAY_HC, HI = 0) along H[1:]."""
    x, h = ca.SX.sym("x"), ca.SX.sym("h")
    x_next = fraction_step(x, h, RELAY_HC, dt, p)
    step = ca.Function("step", [x, h], [x_next, local_magnetization(x_next, h, RELAY_HC, p)])
    X, M = step.mapaccum(H.size - 1)(x0, H[1:].reshape(1, -1))
    return np.array(X).ravel(), np.array(M).ravel()


def switching_fields(H, X):
    """Fields at which x crosses 1/2 upwards and downwards."""
    up = np.nonzero((X[:-1] < 0.5) & (X[1:] >= 0.5))[0] + 1
    down = np.nonzero((X[:-1] > 0.5) & (X[1:] <= 0.5))[0] + 1
    return H[up], H[down]


@pytest.fixture(scope="module")
def relay_runs(triangle):
    H, dt = triangle
    eta = 0.3
    relay = run_single_kernel(KernelParameters(eta, M_R, 1.0, 1.0, mode="rate_independent"),
                              H, dt)
    runs = []
    # gamma up by 10 per run, tau scaled with it: the overdrive rate (gamma/tau)(He - Hc)
    # stays fixed at 1.2e8 1/s per A/m, so the overdrive lag stays below 0.1 A/m
    for k in range(5):
        gamma = gamma_for(1e-2, eta) * 10.0**k
        runs.append(run_single_kernel(KernelParameters(eta, M_R, gamma, gamma / 1.2e8), H, dt))
    return H[1:], relay, runs


def test_rate_independent_mode_is_a_relay_with_thresholds_hc(relay_runs):
    H, (X, M), _ = relay_runs
    up, down = switching_fields(H, X)
    assert up.size == 2 and down.size == 1
    assert np.all(np.abs(up - RELAY_HC) <= 1.0 + 1e-9)        # first sample beyond +Hc
    assert np.all(np.abs(down + RELAY_HC) <= 1.0 + 1e-9)
    assert M == pytest.approx(H / 0.3 + M_R * (2 * X - 1), rel=1e-14)


def test_rate_dependent_kernel_converges_to_the_relay(relay_runs):
    H, (X_ri, M_ri), runs = relay_runs
    thr_err, m_err = [], []
    for X, M in runs:
        up, down = switching_fields(H, X)
        assert up.size == 2 and down.size == 1                 # one switch per crossing
        thr_err.append(max(np.max(np.abs(up - RELAY_HC)), np.max(np.abs(down + RELAY_HC))))
        m_err.append(np.mean(np.abs(M - M_ri)) / (2 * M_R))
    # thermal activation switches early by ~ sqrt(log(...))/a: 360, 105, 30, 8, 2 A/m
    assert np.all(np.diff(thr_err) < 0) and np.all(np.diff(m_err) < 0)
    assert thr_err[-1] <= 0.005 * RELAY_HC
    assert m_err[-1] <= 1e-3
    assert thr_err[0] / thr_err[-1] > 50


def test_rate_dependent_kernel_reversible_slope_is_one_over_eta(relay_runs):
    H, _, runs = relay_runs
    X, M = runs[0]                                   # the smoothest kernel
    far = np.abs(H) > 2 * RELAY_HC                   # saturated, |z| >= 30
    seg = far[1:] & far[:-1] & (np.diff(H) != 0)
    slope = np.diff(M)[seg] / np.diff(H)[seg]
    assert np.max(np.abs(slope * 0.3 - 1)) <= 1e-9
    assert np.all((X[far] < 1e-12) | (X[far] > 1 - 1e-12))


# =========================================================================================
# macroscopic model: numpy re-implementation used as the 96 x 96 reference
# =========================================================================================
def np_log_erfcx(z):
    z = np.asarray(z, float)
    out = np.empty_like(z)
    deep = z < -20
    out[~deep] = np.log(sc.erfcx(z[~deep]))
    zd = z[deep]
    out[deep] = zd**2 + np.log(2 - np.exp(-zd**2) * sc.erfcx(-zd))
    return out


def np_hem_simulate(p: KernelParameters, coercive, interaction, nc, ni, H, dt):
    """Same equations as HEM.simulate, written with numpy and scipy.special.erfcx."""
    hc, wc = coercive.rule(nc)
    hi, wi = interaction.rule(ni)
    Hc, HI, w = np.repeat(hc, ni), np.tile(hi, nc), np.outer(wc, wi).ravel()
    s = p.thermal_scale

    def logs(He):
        return -np_log_erfcx(-p.a * (He + Hc)), -np_log_erfcx(-p.a * (Hc - He))

    def magnetization(x, He):
        lg1, lg2 = logs(He)
        return w @ (He / p.eta + x * (p.M_R + s * np.exp(lg1))
                    - (1 - x) * (p.M_R + s * np.exp(lg2)))

    He = H[0] + HI
    x = np.where(He > Hc, 1.0, np.where(He < -Hc, 0.0, 0.5))
    M = [magnetization(x, He)]
    for h in H[1:]:
        He = h + HI
        lg1, lg2 = logs(He)
        x_eq = sc.expit(lg2 - lg1)
        x = x_eq + (x - x_eq) * np.exp(-p.rate_prefactor * dt * (np.exp(lg1) + np.exp(lg2)))
        M.append(magnetization(x, He))
    return np.array(M)


def loop_area(H, M):
    """Area enclosed by the closed (M, H) loop, |closed-loop integral of M dH|."""
    return abs(np.sum(0.5 * (M[1:] + M[:-1]) * np.diff(H)))


def sine_periods(amplitude, frequency, samples_per_period, periods, offset=0.0):
    dt = 1 / (frequency * samples_per_period)
    t = np.arange(int(periods * samples_per_period) + 1) * dt
    return offset + amplitude * np.sin(2 * np.pi * frequency * t), dt


def test_numpy_reference_reproduces_hem_simulate():
    H, dt = sine_periods(60e3, 100.0, 200, 1.25)
    hem = HEM(DESIGN, COERCIVE, INTERACTION, 8, 6)
    got = hem.simulate(H, dt).M
    ref = np_hem_simulate(DESIGN, COERCIVE, INTERACTION, 8, 6, H, dt)
    assert np.max(np.abs(got - ref)) <= 1e-12 * np.ptp(ref)


# =========================================================================================
# (e) relaxation widens the loop as the frequency rises
# =========================================================================================
def test_loop_area_increases_with_frequency():
    areas = {}
    for mode in ("rate_dependent", "rate_independent"):
        kp = KernelParameters(DESIGN.eta, DESIGN.M_R, DESIGN.gamma, DESIGN.tau, mode=mode)
        hem = HEM(kp, COERCIVE, INTERACTION, 8, 8)
        areas[mode] = []
        for f in (10.0, 100.0, 1000.0):
            H, dt = sine_periods(60e3, f, 400, 2.0)
            M = hem.simulate(H, dt).M
            areas[mode].append(loop_area(H[400:], M[400:]))     # last period
    rd, ri = np.array(areas["rate_dependent"]), np.array(areas["rate_independent"])
    # measured: 2.8e9, 4.2e9, 7.9e9 (A/m)^2
    assert np.all(np.diff(rd) > 0.2 * rd[:-1])
    assert rd[-1] > 2 * rd[0]
    # without relaxation the loop does not depend on frequency
    assert ri == pytest.approx(ri[0], rel=1e-12)


# =========================================================================================
# (f) convergence of the HEM quadrature
# =========================================================================================
GRIDS = (4, 8, 16, 32)
REFERENCE_GRID = 96


@pytest.fixture(scope="module")
def loops():
    """Major loop (+-120 kA/m, 1.25 periods from a virgin state) and a minor loop
    (40 +- 14 kA/m, after a magnetizing excursion to 120 kA/m), both at 100 Hz.
    Returns {name: (H, slice over which the error is measured)}."""
    major, dt = sine_periods(120e3, 100.0, 200, 1.25)
    excursion = np.concatenate([np.linspace(0.0, 120e3, 50), np.linspace(120e3, 40e3, 30)[1:]])
    minor, _ = sine_periods(14e3, 100.0, 200, 2.0, offset=40e3)
    minor = np.concatenate([excursion, minor[1:]])
    return dt, {"major": (major, slice(0, None)),
                "minor": (minor, slice(minor.size - 201, None))}     # last period


def rms_error(M, ref, sl):
    return np.sqrt(np.mean((M[sl] - ref[sl]) ** 2)) / np.ptp(ref[sl])


@pytest.fixture(scope="module")
def convergence(loops):
    dt, histories = loops
    table = {}
    for name, (H, sl) in histories.items():
        ref = np_hem_simulate(DESIGN, COERCIVE, INTERACTION, REFERENCE_GRID, REFERENCE_GRID,
                              H, dt)
        row = {}
        for n in GRIDS:
            M = HEM(DESIGN, COERCIVE, INTERACTION, n, n).simulate(H, dt).M
            row[(n, n)] = rms_error(M, ref, sl)
        M = HEM(DESIGN, COERCIVE, INTERACTION, 8, 32).simulate(H, dt).M
        row[(8, 32)] = rms_error(M, ref, sl)
        table[name] = row
    print(f"\nHEM quadrature: RMS error of M / range of M, against {REFERENCE_GRID}x"
          f"{REFERENCE_GRID} (design kernel, oty77 densities, 100 Hz)")
    print("grid (Hc x HI)   major loop   minor loop")
    for key in table["major"]:
        print(f"{key[0]:>6} x {key[1]:<6}  {table['major'][key]:10.2e}   "
              f"{table['minor'][key]:10.2e}")
    return table


@pytest.mark.parametrize("loop", ["major", "minor"])
def test_hem_quadrature_error_decreases_with_refinement(convergence, loop):
    errors = [convergence[loop][(n, n)] for n in GRIDS]
    assert np.all(np.diff(errors) < 0), errors
    assert errors[-1] <= 0.03                     # 32 x 32: measured 0.14 % / 2.0 %


def test_hem_quadrature_major_loop_8x8_within_few_percent(convergence):
    assert convergence["major"][(8, 8)] <= 0.03   # measured 1.6 %


def test_hem_quadrature_minor_loop_8x8_is_too_coarse(convergence):
    # why the default grid is 8 x 32: with 8 interaction nodes the minor loop around the
    # 40 kA/m bias is missed (measured 17 % RMS of the loop's M range)
    assert convergence["minor"][(8, 8)] > 0.05 > convergence["minor"][(8, 32)]


def test_hem_quadrature_minor_loop_is_limited_by_the_interaction_grid(convergence):
    assert convergence["minor"][(8, 32)] <= 0.03  # measured 2.3 %
    assert convergence["major"][(8, 32)] <= 0.005


@pytest.mark.parametrize("kw, name", [({"tau": 0.0}, "tau is 0"), ({"gamma": -1.0}, "gamma is -1"),
                                      ({"eta": float("inf")}, "eta is inf")])
def test_kernel_parameters_that_would_divide_by_zero_are_refused(kw, name):
    with pytest.raises(ValueError, match=f"kernel parameter {name}"):
        KernelParameters(**{"eta": 0.3, "M_R": 1.0, "gamma": 1.0, "tau": 1.0, **kw})


def test_densities_that_are_not_densities_of_coercive_fields_are_refused():
    with pytest.raises(ValueError, match="coercive fields must be > 0"):
        HEM(DESIGN, Normal(mean=4e3, std=3e3), INTERACTION, 8, 8)   # nodes below 0
    with pytest.raises(ValueError, match="strictly increasing"):
        HEM(DESIGN, Tabulated((8e3, 1e3), (1.0, 1.0)), INTERACTION, 4, 8)
    with pytest.raises(ValueError, match="values must be finite and >= 0"):
        HEM(DESIGN, Tabulated((1e3, 8e3), (1.0, -1.0)), INTERACTION, 4, 8)
    HEM(DESIGN, Tabulated((1e3, 8e3), (1.0, 0.5)), INTERACTION, 4, 8)   # a proper one builds


def test_hem_simulate_continues_exactly_from_x_final():
    """docs/hem.md: a history that starts with the last sample of the previous one,
    from its x_final, continues it exactly; an x0 of the wrong size is named."""
    hem = HEM(DESIGN, LogNormal(median=4e3, sigma=0.6), INTERACTION, 4, 8)
    H = 40e3 + 14e3 * np.sin(np.linspace(0, 2 * np.pi, 41))
    whole = hem.simulate(H, 1e-4)
    second = hem.simulate(H[20:], 1e-4, x0=hem.simulate(H[:21], 1e-4).x_final)
    np.testing.assert_array_equal(second.M, whole.M[20:])
    with pytest.raises(ValueError, match="x0 has 3 fractions, this HEM 32 kernels"):
        hem.simulate(H, 1e-4, x0=np.ones(3))


def test_switching_rates_are_the_kernels_in_every_mode():
    """The likelihoods do not depend on the mode, which only says whether the update uses
    them: every mode's equal the rate-dependent kernel's (no mode leaves them undefined)."""
    import dataclasses
    import casadi as ca
    He, Hc = ca.DM(1500.0), ca.DM(5e3)
    ref = [float(r) for r in switching_rates(He, Hc, SHARP)]
    for mode in ("rate_independent", "reversible"):
        got = [float(r) for r in switching_rates(He, Hc, dataclasses.replace(SHARP, mode=mode))]
        assert got == ref
