"""The rate-dependent 180-degree HEM kernel (paper Section 3.1, model-notes section 1).

A kernel is one mesoscopic element with coercive field ``Hc`` seen through an interaction
field ``HI``: its effective field is ``He = H + HI``. Its state is ``x``, the fraction of
moments in the positive well. Everything here is written once, as CasADi expressions that
act elementwise on vectors of kernels, and serves the simulator, the optimizer and the fit.

Units and convention (as in hemtool and Braun & Smith): the permeability is absorbed into
the energy, so fields and magnetizations share one unit (A/m for a magnet; V/m and C/m^2
scaled alike for a ferroelectric), ``eta`` is the inverse reversible susceptibility
dH/dM after switching (dimensionless) and ``gamma`` = V/(kT) in 1/(field unit)^2. For a
magnet with SI gamma (m s^2/kg), ``gamma = mu0 * gamma_SI``.

Piecewise-quadratic Helmholtz energy (2) with Gibbs energy G = psi(M) - He M. Wells:
``M+ = He/eta + M_R``, ``M- = He/eta - M_R``; coercive field ``Hc = eta (M_R - M_I)``.
Switching likelihoods (exact for (2), see tests):

    p(+-) = (1/tau) sqrt(2 gamma eta / pi) / erfcx(z1),   z1 = -a (He + Hc)
    p(-+) = (1/tau) sqrt(2 gamma eta / pi) / erfcx(z2),   z2 = -a (Hc - He)
    a = sqrt(gamma / (2 eta))

and the Boltzmann averages (7) of the wells, the truncated-Gaussian means

    <M+> = M+ + s / erfcx(z1),   <M-> = M- - s / erfcx(z2),   s = sqrt(2 / (pi gamma eta)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from ..special import erfcx_exponent, inverse_erfcx_scaled

MODES = ("rate_dependent", "rate_independent", "reversible")


@dataclass(frozen=True)
class KernelParameters:
    """Parameters of the 180-degree kernel, in the absorbed-permeability convention.

    eta: inverse reversible susceptibility dH/dM (dimensionless).
    M_R: local remanence (field units, A/m for a magnet).
    gamma: V/(kT) times the permeability, 1/(field unit)^2.
    tau: relaxation time, s.
    thermal_average: use the exact Boltzmann well averages (7) instead of the well minima.
    mode: "rate_dependent" (the kernel above); "rate_independent", its gamma -> infinity
        limit, a relay with reversible slope (not differentiable: for plants, not for
        optimizers); "reversible", hysteresis off: fractions frozen, M linear in H.
    """

    eta: float
    M_R: float
    gamma: float
    tau: float
    thermal_average: bool = True
    mode: str = "rate_dependent"

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"kernel mode must be one of {MODES}, not {self.mode!r}")
        # every scale the kernel's expressions divide by must be a positive number
        for name in ("eta", "gamma", "tau", "a", "rate_prefactor", "thermal_scale"):
            try:
                v = getattr(self, name)
            except (ZeroDivisionError, OverflowError, ValueError):
                v = float("nan")
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"kernel parameter {name.replace('_', ' ')} is {v:g} (eta "
                                 f"{self.eta:g}, gamma {self.gamma:g}, tau {self.tau:g}); each "
                                 "must be positive and finite, and so their products and ratios")

    @property
    def a(self) -> float:
        """Scale of the erfcx argument, 1/(field unit)."""
        return math.sqrt(self.gamma / (2 * self.eta))

    @property
    def rate_prefactor(self) -> float:
        """(1/tau) sqrt(2 gamma eta / pi), 1/s."""
        return math.sqrt(2 * self.gamma * self.eta / math.pi) / self.tau

    @property
    def thermal_scale(self) -> float:
        """s = sqrt(2/(pi gamma eta)), field units: width scale of the well averages."""
        return math.sqrt(2 / (math.pi * self.gamma * self.eta))


def _inverse_parts(He, Hc, p: KernelParameters):
    """((a1, h1, d1), (a2, h2, d2), e, first, (s1, s2)) for z1 = -a (He + Hc) and
    z2 = -a (Hc - He): 1/erfcx(z_i) = a_i h_i, d_i = d/dz log erfcx(z_i) and a_i =
    exp(-s_i) (``special.inverse_erfcx_scaled``, ``special.erfcx_exponent``). The a_i
    come from two exps, exp(-min(s1, s2)) and e = exp(-|s1 - s2|), e being also the
    smaller a's ratio to the larger (``first``: a1 is the larger, or equal); the
    smaller a is their product (one rounding more than its own exp)."""
    z1, z2 = -p.a * (He + Hc), -p.a * (Hc - He)
    s1, s2 = erfcx_exponent(z1), erfcx_exponent(z2)
    first = s1 <= s2
    s_min, s_max = ca.if_else(first, s1, s2), ca.if_else(first, s2, s1)
    a_max, e = ca.exp(-s_min), ca.exp(s_min - s_max)
    a_min = a_max * e
    a1, a2 = ca.if_else(first, a_max, a_min), ca.if_else(first, a_min, a_max)
    return ((a1, *inverse_erfcx_scaled(z1, a1)), (a2, *inverse_erfcx_scaled(z2, a2)),
            e, first, (s1, s2))


def log_inverse_erfcx_args(He, Hc, p: KernelParameters):
    """(lg1, lg2) = (-log erfcx(z1), -log erfcx(z2)), the parameter-free parts of the
    log-likelihoods: log p(+-) = log(rate_prefactor) + lg1, likewise p(-+) with lg2."""
    (_, h1, _), (_, h2, _), _, _, (s1, s2) = _inverse_parts(He, Hc, p)
    return ca.log(h1) - s1, ca.log(h2) - s2


def switching_rates(He, Hc, p: KernelParameters):
    """Likelihoods (p(+-), p(-+)) in 1/s (in every mode: the rates are the kernel's,
    whether or not its update uses them)."""
    (a1, h1, _), (a2, h2, _), _, _, _ = _inverse_parts(He, Hc, p)
    return p.rate_prefactor * a1 * h1, p.rate_prefactor * a2 * h2


def fraction_step(x, He, Hc, dt, p: KernelParameters):
    """Positive-moment fraction after a step of length dt (s) with He frozen over the step.

    Exact solution of dx/dt = -p(+-) x + p(-+) (1 - x) for constant rates:
    x' = x_eq + (x - x_eq) exp(-(p(+-) + p(-+)) dt). Unconditionally stable and smooth; the
    equilibrium p(-+)/(p(+-) + p(-+)) is formed from both rates over the larger one's
    exp(-z^2) factor, so it stays defined when both rates underflow (deep inside the
    hysteresis band the fraction is frozen).
    """
    return kernel_update(x, He, Hc, dt, p)[0]


def local_magnetization(x, He, Hc, p: KernelParameters):
    """Kernel magnetization x <M+> + (1 - x) <M->, in field units."""
    return _magnetization(x, He, p, _inverse_erfcx(He, Hc, p))


def kernel_update(x, He, Hc, dt, p: KernelParameters):
    """(x', M') for one step: the fraction after the step and the kernel magnetization
    with that fraction at He. The likelihoods and well averages share one evaluation of
    1/erfcx per argument (three exps and, besides He / eta, three divisions per kernel)."""
    return _update(x, He, Hc, dt, p, slope=False)


def kernel_update_with_slope(x, He, Hc, dt, p: KernelParameters):
    """(x', M', dM'/dHe): :func:`kernel_update` and the total derivative of M' by the
    field (through x' too), for the simulator's Newton iteration on the coil.

    The derivative is the closed form of d(1/erfcx)/dz, g' = -g d(log erfcx)/dz, chained
    through the equilibrium, the decay and the well averages: a few dozen operations,
    where automatic differentiation of every branch of the erfcx approximations cost
    more than the value itself (tests compare the two)."""
    return _update(x, He, Hc, dt, p, slope=True)


def kernel_partials(x, He, Hc, dt, p: KernelParameters):
    """(x', M', dx'/dx, dx'/dHe, dM'/dx', dM'/dHe): :func:`kernel_update` and its four
    partial derivatives, in closed form from the quantities the update already forms.

    dx'/dx is the decay exp(-(p(+-) + p(-+)) dt); dx'/dHe is taken at fixed x; dM'/dx'
    (field units) and dM'/dHe (dimensionless) at fixed x'. The total slope of
    :func:`kernel_update_with_slope` is dM'/dHe + dM'/dx' dx'/dHe. These are what a
    condensed optimizer chains through a field history: every kernel's fraction depends
    only on its own fraction and the field, so the chain is a product of scalars per
    kernel. Modes other than rate_dependent: the relay's partials are taken as those of
    a frozen kernel (it is not differentiable at its switching fields)."""
    if p.mode != "rate_dependent":
        x_new, M_new = _update(x, He, Hc, dt, p, slope=False)
        zero = 0 * He
        return x_new, M_new, 1 + zero, zero, 2 * p.M_R + zero, 1 / p.eta + zero
    k = _step(x, He, Hc, dt, p, derivatives=True)
    if not p.thermal_average:
        return k.x, k.M, k.decay, k.dx, 2 * p.M_R + 0 * He, 1 / p.eta + 0 * He
    t = p.thermal_scale
    return (k.x, k.M, k.decay, k.dx, 2 * p.M_R + t * (k.g[0] + k.g[1]),
            1 / p.eta + t * (k.x * k.dg[0] - (1 - k.x) * k.dg[1]))


@dataclass
class _Step:
    """What one rate-dependent kernel step forms: the fraction and magnetization after
    it, 1/erfcx of both arguments, the decay and (with derivatives) d(1/erfcx)/dHe and
    dx'/dHe at fixed x."""

    x: object
    M: object
    g: tuple
    decay: object
    dg: tuple | None = None
    dx: object = None


def _step(x, He, Hc, dt, p: KernelParameters, derivatives: bool) -> _Step:
    (a1, h1, d1), (a2, h2, d2), e, first, _ = _inverse_parts(He, Hc, p)
    g = (a1 * h1, a2 * h2)                       # 1/erfcx(z1), 1/erfcx(z2)
    # x_eq = p(-+)/(p(+-) + p(-+)) = g2 / (g1 + g2), both g over the larger a (e the
    # other's ratio to it): no underflow where both rates do
    G1, G2 = ca.if_else(first, h1, e * h1), ca.if_else(first, e * h2, h2)
    # one division for x_eq and 1 - x_eq (the fabs keeps CasADi from folding the
    # products into two divisions; the sum is positive), the smaller of the two as the
    # quotient, so that neither it nor its derivative cancels
    r_eq = ca.fabs(1 / (G1 + G2))
    low = G2 <= G1
    x_eq = ca.if_else(low, G2 * r_eq, 1 - G1 * r_eq)
    c = p.rate_prefactor * dt
    decay = ca.exp(-c * (g[0] + g[1]))
    x_new = x_eq + (x - x_eq) * decay
    M_new = _magnetization(x_new, He, p, g)
    if not derivatives:
        return _Step(x_new, M_new, g, decay)
    # dg/dHe = -g d(log erfcx)/dz dz/dHe with dz1/dHe = -a, dz2/dHe = a
    dg = (p.a * g[0] * d1, -p.a * g[1] * d2)
    x_eq_c = ca.if_else(low, 1 - G2 * r_eq, G1 * r_eq)   # 1 - x_eq
    dx_eq = -p.a * x_eq * x_eq_c * (d1 + d2)               # x_eq = g2 / (g1 + g2)
    dx_new = dx_eq * (1 - decay) - (x - x_eq) * c * (dg[0] + dg[1]) * decay
    return _Step(x_new, M_new, g, decay, dg, dx_new)


def _update(x, He, Hc, dt, p: KernelParameters, slope: bool):
    if p.mode != "rate_dependent":
        # fractions frozen, or a relay (piecewise constant in He): M' is linear in He
        x_new = x if p.mode == "reversible" else relaxed_fraction(x, He, Hc)
        out = (x_new, _magnetization(x_new, He, p, None))
        return (*out, 1 / p.eta + 0 * He) if slope else out
    k = _step(x, He, Hc, dt, p, derivatives=slope)
    if not slope:
        return k.x, k.M
    if not p.thermal_average:
        return k.x, k.M, 1 / p.eta + 2 * p.M_R * k.dx
    t = p.thermal_scale
    dM = (1 / p.eta + k.dx * (2 * p.M_R + t * (k.g[0] + k.g[1]))
          + t * (k.x * k.dg[0] - (1 - k.x) * k.dg[1]))
    return k.x, k.M, dM


def _inverse_erfcx(He, Hc, p: KernelParameters):
    """(1/erfcx(z1), 1/erfcx(z2)) where the mode and options need them, else None."""
    if p.mode != "rate_dependent":
        return None
    (a1, h1, _), (a2, h2, _), _, _, _ = _inverse_parts(He, Hc, p)
    return a1 * h1, a2 * h2


def _magnetization(x, He, p: KernelParameters, g):
    rev = He / p.eta
    if g is None or not p.thermal_average:
        return rev + p.M_R * (2 * x - 1)
    s = p.thermal_scale
    return rev + x * (p.M_R + s * g[0]) - (1 - x) * (p.M_R + s * g[1])


def relaxed_fraction(x, He, Hc):
    """Fraction after a long exposure to He with a sharp kernel: the relay rule.

    It is the rate-independent (gamma -> infinity) kernel, and also sets initial states
    (a virgin rod, x = 1/2, settled in the bias field)."""
    return ca.if_else(He > Hc, 1, ca.if_else(He < -Hc, 0, x))
