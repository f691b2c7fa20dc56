"""Special functions written as CasADi expressions.

CasADi offers ``erf`` but no ``erfc`` or ``erfcx``; the HEM switching likelihoods need
``1/erfcx(z)`` over a range where ``erfc`` underflows (z of order 1e5) and where
``exp(z**2)`` overflows. :func:`inverse_erfcx_parts` gives it as ``a h`` with ``a =
exp(-s)`` kept apart (and :func:`log_erfcx` as ``s - log h``), so neither happens. It
uses W. J. Cody's rational Chebyshev approximations (Math. Comp. 23, 1969; the netlib
CALERF coefficients): erf on |z| <= 0.46875, erfcx on [0.46875, 4] and its asymptotic
form beyond, with the reflection ``erfcx(z) = 2 exp(z^2) - erfcx(-z)`` for z < -0.46875.

What the callers need is 1/erfcx, and CasADi's ``if_else`` evaluates every branch. So
each branch gives the numerator and the denominator of its 1/erfcx as polynomials (the
asymptotic one in y^2, not 1/y^2), the pair is chosen, and one division per argument
follows; the reflection and the slope d/dz log erfcx(z) reuse that quotient. Relative
error of 1/erfcx against erfcx to 40 digits at the same doubles (``tests/test_special.py``):
3.3e-16 for z >= 0; for z < 0 the conditioning of exp(-z^2), at most 2.2e-16 (1 + z^2)
(the rounding of z^2). Slope: 1.1e-14, where its closed form cancels (z near 4), 5e-15
beyond.
"""
from __future__ import annotations

import math

import casadi as ca

# Cody's coefficients, as in CALERF: erf on [0, 0.46875] (A/B, in y^2), erfcx on
# [0.46875, 4] (C/D, in y), the asymptotic rational on [4, inf) (P/Q, in 1/y^2)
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
# beyond this the asymptotic rational equals 1/erfcx(y) = sqrt(pi) y to rounding (its
# correction is 1/(2 y^2)); below it its polynomials in y^2 stay far from overflow
_HUGE = 1e10
_INV_SQRT_PI = 1.0 / math.sqrt(math.pi)
_SQRT_PI = math.sqrt(math.pi)
_TWO_OVER_SQRT_PI = 2.0 / math.sqrt(math.pi)


def _horner(coefficients, t):
    """Polynomial with the given coefficients (highest power first) at t."""
    total = coefficients[0]
    for c in coefficients[1:]:
        total = total * t + c
    return total


def _small(z):
    """(N, D) with 1/erfcx(z) = exp(-z^2) N / D on [-0.46875, 0.46875]: exp(-z^2) /
    (1 - erf(z)) with Cody's erf(z) = z A(z^2) / B(z^2) (for either sign of z)."""
    t = z * z
    num = _horner((_A[4], *_A[:4]), t)
    den = _horner((1.0, *_B), t)
    return den, den - z * num


def _mid(y):
    """(N, D) with 1/erfcx(y) = N / D on [0.46875, 4]: Cody's erfcx(y) = C(y) / D(y)."""
    return _horner((1.0, *_D), y), _horner((_C[8], *_C[:8]), y)


def _tail(y):
    """(N, D, S) with 1/erfcx(y) = N / D and d/dy log erfcx(y) = S / D on [4, 1e10].

    Cody's erfcx(y) = (1/sqrt(pi) - w R(w)) / y, w = 1/y^2, R = P(w) / Q(w), both of
    degree 5; with u = y^2, p(u) = u^5 P(1/u), q(u) = u^5 Q(1/u) (coefficients
    reversed, all positive, so Horner's rule keeps its few-ulp relative error):
    1/erfcx = y u q / (u q / sqrt(pi) - p), and the slope -2 w R / erfcx(y)
    = -2 y p / (u q / sqrt(pi) - p), which does not cancel."""
    u = y * y
    p = _horner((_P[4], *reversed(_P[:4]), _P[5]), u)
    uq = _horner((_Q[4], *reversed(_Q[:4]), 1.0), u) * u
    return y * uq, uq * _INV_SQRT_PI - p, -2 * y * p


def erfcx_exponent(z):
    """s with 1/erfcx(z) = exp(-s) h (:func:`inverse_erfcx_scaled`): z^2 for z <= 0.46875
    (there erfcx(z) grows like exp(z^2)), else 0."""
    return ca.if_else(z <= _SMALL, z * z, 0.0)


def inverse_erfcx_scaled(z, a):
    """(h, d) with 1/erfcx(z) = a h and d = d/dz log erfcx(z), given a = exp(-s), s =
    :func:`erfcx_exponent` (z) (callers with several arguments may share exps).

    |z| <= 0.46875: h = 1/(1 - erf(z)) in [0.5, 2]. z > 0.46875: a = 1, h = 1/erfcx(z).
    z < -0.46875: h = 1/q in (1/2, 1), q = 2 - a erfcx(-z) (the reflection erfcx(z) =
    2 exp(z^2) - erfcx(-z)). log erfcx(z) = s - log h. Slope: 2 z - 2 a h / sqrt(pi)
    (from erfcx' = 2 z erfcx - 2/sqrt(pi)); for z > 4, where those two terms cancel, the
    asymptotic form of ``_tail``, and -1/z beyond 1e10. One division in all.

    Each branch is evaluated on every argument (CasADi's ``if_else`` computes both
    sides), on |z| clamped to 1e10: all are polynomials, finite there with finite
    derivatives, and only the chosen quotient is divided."""
    positive = z >= 0
    y = ca.if_else(positive, z, -z)
    huge = y > _HUGE
    yc = ca.if_else(huge, _HUGE, y)
    Ns, Ds = _small(ca.if_else(huge, _HUGE, z))
    Nm, Dm = _mid(yc)
    Nt, Dt, St = _tail(yc)
    # past 1e10: N/D = 1/y serves the slope and the reflection (where a = 0)
    Nt, Dt, St = ca.if_else(huge, 1.0, Nt), ca.if_else(huge, y, Dt), ca.if_else(huge, -1.0, St)
    near = y <= _MID
    N, D = ca.if_else(near, Nm, Nt), ca.if_else(near, Dm, Dt)
    # z < 0: 1/erfcx(z) = a / (2 - a D/N) = a N / (2 N - a D)
    D = ca.if_else(positive, D, 2 * N - a * D)
    small = y <= _SMALL
    N, D = ca.if_else(small, Ns, N), ca.if_else(small, Ds, D)
    # D > 0: the fabs only keeps CasADi from folding N * (1/D) into N / D, which would
    # cost a division per use of the quotient
    r = ca.fabs(1 / D)
    far = ca.logic_and(positive, ca.logic_not(near))
    h = ca.if_else(ca.logic_and(far, huge), _SQRT_PI * y, N * r)
    d = ca.if_else(far, St * r, 2 * z - _TWO_OVER_SQRT_PI * a * h)
    return h, d


def inverse_erfcx_parts(z):
    """(s, a, h, d) for any real z, all finite: 1/erfcx(z) = a h with a = exp(-s),
    log erfcx(z) = s - log h, d = d/dz log erfcx(z) (see :func:`inverse_erfcx_scaled`).
    So 1/erfcx never overflows and log erfcx never loses the exp(-z^2) decay."""
    s = erfcx_exponent(z)
    a = ca.exp(-s)
    return (s, a, *inverse_erfcx_scaled(z, a))


def log_erfcx(z):
    """log(erfcx(z)) for any real z, without overflow or cancellation."""
    s, _, h, _ = inverse_erfcx_parts(z)
    return s - ca.log(h)


def sigmoid(r):
    """Logistic function 1/(1+exp(-r)) in a form whose derivative never becomes inf/inf."""
    return 0.5 * (1 + ca.tanh(0.5 * r))
