"""Special functions written as CasADi expressions.

CasADi offers ``erf`` but no ``erfc`` or ``erfcx``; the HEM switching likelihoods need
``1/erfcx(z)`` over a range where ``erfc`` underflows (z of order 1e5) and where
``exp(z**2)`` overflows. :func:`erfcx_parts` (and :func:`log_erfcx` built on it) does
neither: for z >= 0 it uses W. J. Cody's rational Chebyshev approximations (Math. Comp.
23, 1969; the netlib CALERF coefficients, relative error about 1e-15 against scipy), for
z < 0 the reflection ``erfcx(z) = 2 exp(z^2) - erfcx(-z)`` with the exp(-z^2) factor
kept apart.

Every branch is evaluated on an argument clamped into its own interval, so no branch
produces inf or nan anywhere and derivatives stay finite (CasADi's ``if_else`` evaluates
both sides). :func:`erfcx_parts_and_slope` adds d/dz log erfcx(z) in closed form, for
callers that need the slope without differentiating the branches.
"""
from __future__ import annotations

import math

import casadi as ca

_A = (3.16112374387056560e00, 1.13864154151050156e02, 3.77485237685302021e02,
      3.20937758913846947e03, 1.85777706184603153e-1)
_B = (2.36012909523441209e01, 2.44024637934444173e02, 1.28261652607737228e03,
      2.84423683343917062e03)
_C = (5.64188496988670089e-1, 8.88314979438837594e00, 6.61191906371416295e01,
      2.98635138197400131e02, 8.81952221241769090e02, 1.71204761263407058e03,
      2.05107837782607147e03, 1.23033935479799725e03, 2.15311535474403846e-8)
_D = (1.57449261107098347e01, 1.17693950891312499e02, 5.37181101862009858e02,
      1.62138957456669019e03, 3.29079923573345963e03, 4.36261909014324716e03,
      3.43936767414372164e03, 1.23033935480374942e03)
_P = (3.05326634961232344e-1, 3.60344899949804439e-1, 1.25781726111229246e-1,
      1.60837851487422766e-2, 6.58749161529837803e-4, 1.63153871373020978e-2)
_Q = (2.56852019228982242e00, 1.87295284992346725e00, 5.27905102951428412e-1,
      6.05183413124413191e-2, 2.33520497626869185e-3)

_SMALL = 0.46875
_MID = 4.0
_INV_SQRT_PI = 1.0 / math.sqrt(math.pi)


def _exp_small(t):
    """exp(t) for 0 <= t <= 0.22 by its Taylor polynomial (error below 1e-16)."""
    total = 1.0
    for k in range(12, 0, -1):
        total = 1 + t * total / k
    return total


def _erfcx_small(y):
    """erfcx on [0, 0.46875]: Cody's erf rational, then exp(y^2) (1 - erf)."""
    z = y * y
    num, den = _A[4] * z, z
    for a, b in zip(_A[:3], _B[:3]):
        num, den = (num + a) * z, (den + b) * z
    return _exp_small(z) * (1 - y * (num + _A[3]) / (den + _B[3]))


def _erfcx_mid(y):
    """erfcx on [0.46875, 4]: Cody's rational for exp(y^2) erfc(y) directly."""
    num, den = _C[8] * y, y
    for c, d in zip(_C[:7], _D[:7]):
        num, den = (num + c) * y, (den + d) * y
    return (num + _C[7]) / (den + _D[7])


def _tail_terms(y):
    """(w R(w), R(w)) with erfcx(y) = (1/sqrt(pi) - w R(w)) / y and w = 1/y^2, for
    y >= 4: Cody's asymptotic rational R."""
    w = 1 / (y * y)
    num, den = _P[5] * w, w
    for p, q in zip(_P[:4], _Q[:4]):
        num, den = (num + p) * w, (den + q) * w
    return w * (num + _P[4]) / (den + _Q[4]), (num + _P[4]) / (den + _Q[4])


def _clamp(y, lo=None, hi=None):
    """y limited to [lo, hi]; unlike fmin/fmax its derivative is 1 at the ends, not 1/2."""
    if lo is not None:
        y = ca.if_else(y < lo, lo, y)
    if hi is not None:
        y = ca.if_else(y > hi, hi, y)
    return y


def erfcx_nonneg(y):
    """Scaled complementary error function exp(y^2) erfc(y) for y >= 0 (clamped below)."""
    return _erfcx_nonneg_and_slope(y)[0]


def _erfcx_nonneg_and_slope(y):
    """(erfcx(y), d/dy log erfcx(y)) for y >= 0 (clamped below).

    The slope is 2 y - 2 / (sqrt(pi) erfcx(y)) (from erfcx' = 2 y erfcx - 2/sqrt(pi)),
    whose two terms cancel as y grows (at y = 1e5 only about six digits would be left);
    on the tail it is taken from the asymptotic form instead, -2 w R / erfcx(y) =
    -2 R / (y (1/sqrt(pi) - w R)), which does not cancel (nor lose R when w underflows,
    beyond y = 1e154)."""
    y = _clamp(y, lo=0.0)
    small = _erfcx_small(_clamp(y, hi=_SMALL))
    mid = _erfcx_mid(_clamp(y, _SMALL, _MID))
    y_tail = _clamp(y, lo=_MID)
    wR, R = _tail_terms(y_tail)
    tail = (_INV_SQRT_PI - wR) / y_tail
    near = ca.if_else(y <= _SMALL, small, mid)
    value = ca.if_else(y <= _MID, near, tail)
    slope = ca.if_else(y <= _MID, 2 * y - 2 * _INV_SQRT_PI / near,
                       -2 * R / (y_tail * (_INV_SQRT_PI - wR)))
    return value, slope


def erfcx_parts(z):
    """(s, a, q) with erfcx(z) = q / a, a = exp(-s), for any real z, all finite.

    z >= 0: s = 0, a = 1, q = erfcx(z) in (0, 1].
    z < 0:  s = z^2, a = exp(-z^2), q = 2 - exp(-z^2) erfcx(-z) in [1, 2).
    So 1/erfcx(z) = a/q never overflows, log erfcx(z) = s + log q never loses the
    exp(-z^2) decay, and callers needing both share one exp and one erfcx.
    """
    return erfcx_parts_and_slope(z)[:3]


def erfcx_parts_and_slope(z):
    """(s, a, q, d): :func:`erfcx_parts` and d = d/dz log erfcx(z), all finite.

    A closed form, not a derivative of the approximations: d = 2 z - 2 a / (sqrt(pi) q).
    For z < 0 both terms are negative and nothing cancels; for z >= 0 see
    ``_erfcx_nonneg_and_slope``. It spares automatic differentiation of every branch
    (CasADi evaluates both sides of an if_else, derivatives included)."""
    e, d_pos = _erfcx_nonneg_and_slope(ca.if_else(z >= 0, z, -z))
    zn = _clamp(z, hi=0.0)
    s = zn * zn
    a = ca.exp(-s)
    q = ca.if_else(z >= 0, e, 2 - a * e)
    d = ca.if_else(z >= 0, d_pos, 2 * zn - 2 * _INV_SQRT_PI * a / q)
    return s, a, q, d


def log_erfcx(z):
    """log(erfcx(z)) for any real z, without overflow or cancellation."""
    s, _, q = erfcx_parts(z)
    return s + ca.log(q)


def sigmoid(r):
    """Logistic function 1/(1+exp(-r)) in a form whose derivative never becomes inf/inf."""
    return 0.5 * (1 + ca.tanh(0.5 * r))
