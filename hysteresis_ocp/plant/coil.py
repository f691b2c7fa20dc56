"""Drive coil (17)-(25) with the HEM in the flux linkage.

H = (N/l) i + H_bias (18) and flux linkage lambda = N A mu0 (H + M) (19)-(23), with M
from the HEM. Then (17) is d(lambda)/dt + R i = V: the nonlinear inductance (24) is not a
separate formula but the HEM's own dM/dt, switching included, so the coil, the optimizer
and the fit cannot disagree about it.

Over one sample the flux balance is integrated with the trapezoidal rule for the
resistive drop and the amplifier's exact mean voltage:

    lambda(H', x'(H')) - lambda_k = dt v_mean - dt R (i_k + i(H')) / 2,

an implicit equation for the end-of-step field H' (x' is the HEM step at H'). Its
residual is increasing in H', so a safeguarded Newton iteration with a bracket always
converges; no explicit scheme is involved.
"""
from __future__ import annotations

import math

import casadi as ca

from ..config.schema import ActuatorConfig
from ..hem import HEM

MU0 = 4e-7 * math.pi  # H/m, the value the paper uses


class CoilModel:
    """Field, current and flux of the drive coil around a rod described by ``hem``."""

    def __init__(self, cfg: ActuatorConfig, hem: HEM):
        self.hem = hem
        self.n = cfg.coil.turns_per_m
        self.H_bias = cfg.coil.bias_field_A_per_m
        self.R = cfg.coil.resistance_ohm
        self.turns = self.n * cfg.geometry.length_m
        self.flux_gain = self.turns * cfg.geometry.area_m2 * MU0   # Wb-turns per A/m

    def field(self, i):
        return self.n * i + self.H_bias

    def current(self, H):
        return (H - self.H_bias) / self.n

    def flux(self, H, M):
        return self.flux_gain * (H + M)

    @property
    def reversible_inductance(self) -> float:
        """N^2 A mu0 (1 + chi)/l with chi = 1/eta: the coil inductance without switching, H."""
        return self.flux_gain * self.n * (1 + 1 / self.hem.kernel.eta)

    def flux_residual(self, lam_k, i_k, v_mean, dt, H_new, M_new):
        """Flux balance over one sample, in field units (A/m): zero on the true solution."""
        i_new = self.current(H_new)
        return (self.flux(H_new, M_new) - lam_k - dt * v_mean
                + 0.5 * dt * self.R * (i_k + i_new)) / self.flux_gain

    def solve_field(self, lam_k, i_k, M_k, v_mean, dt, evaluate, iterations: int):
        """End-of-step field H', and the HEM state x' and magnetization M' it implies.

        ``evaluate(H) -> (x', M', dM'/dH)`` is the HEM step at a trial field. The start is
        the reversible prediction (no switching, slope 1 + chi); the residual's slope is
        at least 1 + dt R / (2 N A mu0 n) everywhere (vacuum flux and resistance; the HEM
        only adds), which turns the first residual into a bracket; Newton steps that leave
        the bracket are replaced by bisection. ``iterations`` corrections follow the start,
        each with one evaluation of the HEM.
        """
        c_R = 0.5 * dt * self.R / (self.flux_gain * self.n)   # residual per A/m from R
        H_k = self.field(i_k)
        r_k = self.flux_residual(lam_k, i_k, v_mean, dt, H_k, M_k)
        H = H_k - r_k / (1 + 1 / self.hem.kernel.eta + c_R)
        slope_min = 1 + c_R

        def residual(H):
            x, M, dM = evaluate(H)
            return self.flux_residual(lam_k, i_k, v_mean, dt, H, M), 1 + dM + c_R, x, M

        r, d, x, M = residual(H)
        lo = ca.if_else(r > 0, H - r / slope_min, H)
        hi = ca.if_else(r > 0, H, H - r / slope_min)
        for _ in range(iterations):
            step = r / d
            H_newton = H - step
            inside = ca.logic_and(H_newton > lo, H_newton < hi)
            # below rounding the Newton point coincides with a bracket end: stay put
            settled = ca.fabs(step) <= 1e-13 * ca.fabs(H) + 1e-12
            H = ca.if_else(settled, H, ca.if_else(inside, H_newton, 0.5 * (lo + hi)))
            r, d, x, M = residual(H)
            lo = ca.if_else(r < 0, H, lo)
            hi = ca.if_else(r > 0, H, hi)
        return H, x, M
