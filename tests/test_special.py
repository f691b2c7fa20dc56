"""Tests of hysteresis_ocp.special: log_erfcx, the closed-form slope of log erfcx and
sigmoid as CasADi expressions.

References: erfcx to 40 digits (``decimal``: its Taylor series for |z| <= 6, Laplace's
continued fraction beyond, the reflection for z < 0), scipy.special.erfcx where it is
finite (z > -26.6), the exact identity
log erfcx(z) = z^2 + log(2 - exp(-z^2) erfcx(-z)) = z^2 + log 2 (to double precision)
for z <= -26, the analytic derivative d/dz log erfcx(z) = 2 z - 2 / (sqrt(pi) erfcx(z))
and, for z >= 30 where that formula cancels, its asymptotic series.
"""
import math
from decimal import Decimal, localcontext

import casadi as ca
import numpy as np
import pytest
import scipy.special as sc

from hysteresis_ocp.special import inverse_erfcx_parts, log_erfcx, sigmoid

BRANCH_POINTS = (0.0, 0.46875, -0.46875, 4.0, -4.0)  # Cody's intervals, mirrored for z < 0


# --- helpers --------------------------------------------------------------------------
def value_and_slope(fn):
    """Vectorized numeric evaluation of a CasADi scalar map: z -> (fn(z), fn'(z))."""
    z = ca.SX.sym("z")
    expr = fn(z)
    f = ca.Function(fn.__name__, [z], [expr, ca.jacobian(expr, z)])

    def evaluate(zs):
        zs = np.atleast_1d(np.asarray(zs, float))
        value, slope = f.map(zs.size)(zs.reshape(1, -1))
        return np.array(value).ravel(), np.array(slope).ravel()

    return evaluate


@pytest.fixture(scope="module")
def lerfcx():
    return value_and_slope(log_erfcx)


@pytest.fixture(scope="module")
def closed_slope():
    """z -> d, the closed-form d/dz log erfcx(z) of inverse_erfcx_parts."""
    z = ca.SX.sym("z")
    f = ca.Function("closed_slope", [z], [inverse_erfcx_parts(z)[3]])
    return lambda zs: np.array(f.map(np.size(zs))(np.reshape(zs, (1, -1)))).ravel()


@pytest.fixture(scope="module")
def sig():
    return value_and_slope(sigmoid)


def reference_log_erfcx(z):
    """log erfcx(z) in double precision for z in [-30, 1e6]."""
    z = np.asarray(z, float)
    out = np.empty_like(z)
    deep = z <= -26.0      # scipy's erfcx overflows below about -26.6
    out[~deep] = np.log(sc.erfcx(z[~deep]))
    out[deep] = z[deep] ** 2 + np.log(2.0)   # exp(-z^2) erfcx(-z) < 1e-290 here
    return out


def dense_grid(lo, hi):
    """Linear grid plus log-spaced points on both sides of 0 and the branch points."""
    parts = [np.linspace(lo, min(hi, 30.0), 40001), np.array(BRANCH_POINTS)]
    if hi > 1:
        parts.append(np.logspace(-12, np.log10(hi), 4000))
    if lo < -1:
        parts.append(-np.logspace(-12, np.log10(-lo), 4000))
    for b in BRANCH_POINTS:
        parts.append(b + np.array([-1e-9, -1e-13, 1e-13, 1e-9]) * max(1.0, abs(b)))
    z = np.concatenate(parts)
    return np.unique(z[(z >= lo) & (z <= hi)])


# --- against erfcx to 40 digits -----------------------------------------------------------
PI = Decimal("3.14159265358979323846264338327950288419716939937510582097494459230781640629")


def erfcx_decimal(z: float, digits: int) -> Decimal:
    """erfcx(z) at the double z to about ``digits`` significant digits."""
    with localcontext() as ctx:
        ctx.prec = digits + 30
        x = Decimal(z)
        if z < 0:
            return 2 * (x * x).exp() - erfcx_decimal(-z, digits)
        sqrt_pi = PI.sqrt()
        if z <= 6:   # erf by its Taylor series; 1 - erf cancels by at most 17 digits here
            total, term, n = Decimal(0), x, 0
            while True:
                add = term / (2 * n + 1)
                total += add
                if n > 5 and abs(add) < Decimal(10) ** -(digits + 25):
                    return (x * x).exp() * (1 - 2 * total / sqrt_pi)
                n += 1
                term = -term * x * x / n

        def fraction(depth):        # sqrt(pi) erfcx(z) = 1/(z + (1/2)/(z + 1/(z + ...)))
            t = Decimal(0)
            for k in range(depth, 0, -1):
                t = (Decimal(k) / 2) / (x + t)
            return 1 / (sqrt_pi * (x + t))
        depth, previous = 50, fraction(50)
        while True:
            depth *= 2
            current = fraction(depth)
            if abs(current - previous) <= abs(current) * Decimal(10) ** -(digits + 5):
                return current
            previous = current


def reference_points():
    """-30..30, log-spaced to 1e5 and beyond, the branch points and their neighbours."""
    pts = [np.linspace(-30, 30, 241), np.logspace(-10, 5, 61),
           -np.logspace(-10, np.log10(30), 41), [1e7, 3e12, 1e100, 1e300, -1e3]]
    for b in (0.0, 0.46875, -0.46875, 4.0, -4.0, 1e10):
        pts.append([b, np.nextafter(b, -np.inf), np.nextafter(b, np.inf)])
    return np.unique(np.concatenate(pts))


def test_inverse_erfcx_log_and_slope_match_a_40_digit_reference():
    """1/erfcx, log erfcx and d/dz log erfcx against the decimal reference at the same
    doubles. For z < 0 the bound grows with z^2: exp(-z^2) of the rounded z^2 (its
    rounding is z^2 2^-53) is what any double evaluation sees. The slope 2 z - 2/(sqrt(pi)
    erfcx) cancels up to z = 4 (by 30x at z = 3.9): measured 1.1e-14 there."""
    z = ca.SX.sym("z")
    s, a, h, d = inverse_erfcx_parts(z)
    f = ca.Function("parts", [z], [a * h, s - ca.log(h), d])
    zs = reference_points()
    g, lg, slope = (np.array(v).ravel() for v in f.map(zs.size)(zs[None]))
    for j, zj in enumerate(zs):
        digits = 40 + int(2 * math.log10(abs(zj) + 1))      # the slope cancels for large z
        ex = erfcx_decimal(float(zj), digits)
        log_ex = float(ex.ln())
        assert abs(lg[j] - log_ex) <= 1e-15 * max(1.0, abs(log_ex)), zj
        with localcontext() as ctx:
            ctx.prec = digits + 30
            d_ex = float(2 * Decimal(float(zj)) - 2 / (PI.sqrt() * ex))
        assert abs(slope[j] / d_ex - 1) <= (2e-14 if abs(zj) <= 4 else 1e-14), zj
        if ex < Decimal("1e300"):                           # 1/erfcx not underflowed
            bound = 1e-15 if zj >= 0 else 1e-15 + 2.5e-16 * zj * zj
            assert abs(g[j] / float(1 / ex) - 1) <= bound, zj


def test_inverse_erfcx_matches_scipy_on_minus26_to_1e5():
    z = ca.SX.sym("z")
    s, a, h, _ = inverse_erfcx_parts(z)
    f = ca.Function("inverse", [z], [a * h])
    zs = dense_grid(-26.0, 1e5)
    g = np.array(f.map(zs.size)(zs[None])).ravel()
    err = np.abs(g * sc.erfcx(zs) - 1)
    # as above, plus scipy's own error (1.2e-15 near z = 0 against the decimal reference)
    bound = np.where(zs >= 0, 2e-15, 2e-15 + 2.5e-16 * zs**2)
    assert np.all(err <= bound), f"worst z = {zs[np.argmax(err / bound)]}"


# --- log_erfcx: values ------------------------------------------------------------------
def test_log_erfcx_matches_scipy_on_minus30_to_1e6(lerfcx):
    z = dense_grid(-30.0, 1e6)
    value, _ = lerfcx(z)
    ref = reference_log_erfcx(z)
    # |d log| is the relative error of erfcx; where |log erfcx| > 1, relative error of the log
    err = np.abs(value - ref) / np.maximum(1.0, np.abs(ref))
    assert np.all(np.isfinite(value))
    assert err.max() <= 1e-13, f"worst z = {z[err.argmax()]}, err = {err.max():.2e}"


@pytest.mark.parametrize("z", BRANCH_POINTS + (1e6, 1e3, -30.0))
def test_log_erfcx_exactly_at_branch_points(lerfcx, z):
    value, _ = lerfcx(z)
    ref = reference_log_erfcx(np.array([z]))
    assert abs(value[0] - ref[0]) <= 1e-13 * max(1.0, abs(ref[0]))


# --- log_erfcx: finiteness and derivative -------------------------------------------------
def test_log_erfcx_value_and_derivative_finite_on_minus1e5_to_1e6(lerfcx):
    z = dense_grid(-1e5, 1e6)
    z = np.concatenate([z, [-1e5, 1e6, -1e-300, 1e-300, -5e-324, 5e-324]])
    value, slope = lerfcx(z)
    assert np.all(np.isfinite(value)), z[~np.isfinite(value)]
    assert np.all(np.isfinite(slope)), z[~np.isfinite(slope)]
    # and they are the right size at the ends: z^2 + log 2 and 2 z; -log(sqrt(pi) z) and -1/z
    v, d = lerfcx([-1e5, 1e6])
    assert v[0] == pytest.approx(1e10 + np.log(2.0), rel=1e-15)
    assert d[0] == pytest.approx(-2e5, rel=1e-15)
    assert v[1] == pytest.approx(-np.log(np.sqrt(np.pi) * 1e6), rel=1e-13)
    assert d[1] == pytest.approx(-1e-6, rel=1e-9)


def test_log_erfcx_derivative_matches_analytic_formula(lerfcx):
    z = dense_grid(-30.0, 30.0)
    _, slope = lerfcx(z)
    ref = np.empty_like(z)
    deep = z <= -26.0
    ref[~deep] = 2 * z[~deep] - 2 / (np.sqrt(np.pi) * sc.erfcx(z[~deep]))
    ref[deep] = 2 * z[deep]
    err = np.abs(slope - ref) / np.abs(ref)
    assert err.max() <= 1e-11, f"worst z = {z[err.argmax()]}, err = {err.max():.2e}"


def test_log_erfcx_derivative_matches_asymptotic_series_for_large_z(lerfcx):
    z = np.logspace(np.log10(30.0), 6, 500)
    _, slope = lerfcx(z)
    ref = -1 / z + 1 / z**3 - 2.5 / z**5 + 9.25 / z**7   # truncation < 1e-9 relative at z = 30
    assert np.max(np.abs(slope / ref - 1)) <= 1e-9


@pytest.mark.parametrize("b", BRANCH_POINTS)
def test_log_erfcx_derivative_exactly_at_branch_points(lerfcx, b):
    _, slope = lerfcx(b)
    ref = 2 * b - 2 / (np.sqrt(np.pi) * sc.erfcx(b))
    assert slope[0] == pytest.approx(ref, rel=1e-12)  # off the points: < 1e-13 here


# --- the closed-form slope, against the formula and the derivative of the approximation --
def test_closed_form_slope_matches_analytic_formula_and_asymptotic_series(closed_slope):
    z = dense_grid(-30.0, 30.0)
    d = closed_slope(z)
    ref = np.where(z <= -26.0, 2 * z, 0.0)
    mild = z > -26.0
    ref[mild] = 2 * z[mild] - 2 / (np.sqrt(np.pi) * sc.erfcx(z[mild]))
    assert np.max(np.abs(d - ref) / np.abs(ref)) <= 1e-11
    big = np.logspace(np.log10(30.0), 300, 800)  # where the formula itself would cancel,
    # and past 1e154, where w = 1/z^2 underflows
    inv = 1 / big                                  # powers of 1/z: no overflow
    series = -inv + inv**3 - 2.5 * inv**5 + 9.25 * inv**7
    err = np.abs(closed_slope(big) / series - 1)
    assert err.max() <= 1e-9                        # the series' truncation at z = 30
    assert err[big >= 300].max() <= 1e-13


def test_closed_form_slope_agrees_with_automatic_derivative_everywhere(lerfcx, closed_slope):
    z = np.concatenate([dense_grid(-1e5, 1e6), [-1e5, 1e6, -1e-300, 1e-300, 0.0]])
    d = closed_slope(z)
    assert np.all(np.isfinite(d)), z[~np.isfinite(d)]
    _, ad = lerfcx(z)
    assert np.max(np.abs(d - ad) / np.maximum(np.abs(ad), 1e-300)) <= 1e-10


@pytest.mark.parametrize("b", BRANCH_POINTS)
def test_closed_form_slope_continuous_across_branch_points(closed_slope, b):
    d = closed_slope(np.array([np.nextafter(b, -np.inf), b, np.nextafter(b, np.inf)]))
    assert np.ptp(d) <= 1e-13 * abs(d[1])       # measured: 4e-15 at z = 4


# --- log_erfcx: continuity across the branch points ---------------------------------------
@pytest.mark.parametrize("b", BRANCH_POINTS)
def test_log_erfcx_continuous_across_branch_points(lerfcx, b):
    below, above = np.nextafter(b, -np.inf), np.nextafter(b, np.inf)
    value, slope = lerfcx([below, b, above])
    # neighbouring doubles: any branch mismatch larger than a few ulps shows up
    tol = 2e-15 * max(1.0, abs(value[1]))
    assert abs(value[2] - value[0]) <= tol
    assert abs(value[1] - value[0]) <= tol
    assert abs(slope[2] - slope[0]) <= 1e-14 * abs(slope[0])
    # and over a finite gap the jump is the slope times the gap
    h = 1e-7 * max(1.0, abs(b))
    v, d = lerfcx([b - h, b + h])
    assert (v[1] - v[0]) == pytest.approx(0.5 * (d[0] + d[1]) * 2 * h, rel=1e-6, abs=1e-14)


# --- sigmoid ------------------------------------------------------------------------------
def test_sigmoid_matches_logistic_function(sig):
    r = np.linspace(-700, 700, 14001)
    value, slope = sig(r)
    ref = sc.expit(r)
    assert np.max(np.abs(value - ref)) <= 4.5e-16  # absolute: 0.5 (1 + tanh) cancels for r << 0
    assert np.max(np.abs(slope - ref * (1 - ref))) <= 4.5e-16
    assert sig(0.0)[1][0] == pytest.approx(0.25, rel=1e-15)


@pytest.mark.parametrize("r, limit", [(1e6, 1.0), (-1e6, 0.0), (1e300, 1.0), (-1e300, 0.0)])
def test_sigmoid_saturates_with_finite_derivative(sig, r, limit):
    value, slope = sig(r)
    assert value[0] == limit
    assert np.isfinite(slope[0]) and abs(slope[0]) <= 1e-300
