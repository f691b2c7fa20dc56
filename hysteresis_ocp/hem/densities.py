"""Densities of coercive and interaction fields and their quadrature (model-notes section 1).

Each density is integrated in a standardized coordinate on a fixed Gauss-Legendre grid, so
the quadrature *weights* are plain numbers while the *nodes* are expressions of the density
parameters: numeric for simulation, CasADi symbols for fitting them. Weights are
normalized to sum to one (the truncated tails are renormalized).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


def gauss_legendre(n: int, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [lo, hi]."""
    t, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (hi - lo) * t + 0.5 * (hi + lo), 0.5 * (hi - lo) * w


def _standard_normal_rule(n: int, span: float) -> tuple[np.ndarray, np.ndarray]:
    xi, w = gauss_legendre(n, -span, span)
    w = w * np.exp(-0.5 * xi**2)
    return xi, w / w.sum()


@dataclass(frozen=True)
class LogNormal:
    """Lognormal density of coercive fields: median (field units) and shape sigma.

    Nodes Hc = median exp(sigma xi) with xi on [-span, span] standard deviations."""

    median: object
    sigma: object
    span: float = 4.0

    def rule(self, n: int):
        xi, w = _standard_normal_rule(n, self.span)
        return self.median * _exp(self.sigma * _like(self.sigma, xi)), w


@dataclass(frozen=True)
class Normal:
    """Normal density of interaction fields: mean and standard deviation (field units)."""

    mean: object
    std: object
    span: float = 4.0

    def rule(self, n: int):
        xi, w = _standard_normal_rule(n, self.span)
        return self.mean + self.std * _like(self.std, xi), w


@dataclass(frozen=True)
class Tabulated:
    """A general density given by values at increasing points (field units).

    Integrated by Gauss-Legendre on [points[0], points[-1]] with the density linearly
    interpolated; the values need not be normalized."""

    points: tuple
    values: tuple

    def rule(self, n: int):
        pts, vals = np.asarray(self.points, float), np.asarray(self.values, float)
        if pts.size != vals.size or pts.size < 2 or np.any(np.diff(pts) <= 0):
            raise ValueError("tabulated density: needs at least two strictly increasing "
                             "points and as many values")
        if np.any(vals < 0) or not np.all(np.isfinite(vals)):
            raise ValueError("tabulated density: values must be finite and >= 0")
        nodes, w = gauss_legendre(n, pts[0], pts[-1])
        w = w * np.interp(nodes, pts, vals)
        if not w.sum() > 0:
            raise ValueError(f"tabulated density is zero at all {n} quadrature nodes; "
                             "use more nodes or a density with wider support")
        return nodes, w / w.sum()


def _symbolic(v) -> bool:
    return isinstance(v, (ca.SX, ca.MX))


def _like(param, values: np.ndarray):
    """values as a CasADi column when the parameter is symbolic, else as an array."""
    return ca.DM(values) if _symbolic(param) else values


def _exp(v):
    """exp for numbers, arrays and CasADi symbols alike."""
    return ca.exp(v) if _symbolic(v) else np.exp(v)
