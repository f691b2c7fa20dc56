"""Derivatives of a HEM run with respect to its field history.

A run of the HEM over field samples H_1..H_L from fractions X gives magnetizations
M_1..M_L and final fractions x_L. Each kernel's fraction depends only on its own
fraction and the field (``x_t = f(x_{t-1}, H_t)``), so the chain rule through the history
is a product of scalars per kernel: the sensitivity of kernel i's fraction after step t
to the field at step s <= t is ``b_i(s) prod_{r=s+1..t} a_i(r)`` with ``a = df/dx`` and
``b = df/dH``. This module runs the model's own CasADi expressions (the per-step
partials of :func:`kernel.kernel_partials`, compiled) along the history and chains them
in numpy: the Jacobian of (M, x_L) by (X, H), and the Hessian of a weighted sum of them,
in O(n L^2) operations for n kernels and L steps, without differentiating through the
history symbolically.

It is what a condensed optimizer needs (``ocp.condensed``): the fractions are no
variables there, the magnetizations are functions of the field history.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ..codegen import Accumulator, compile_function
from .kernel import kernel_partials
from .model import HEM


@dataclass
class Run:
    """A run over one segment of the history: fractions ``x`` (n, L + 1, column 0 the
    start), magnetizations ``M`` (L,) and the per-step partials ``a``, ``b``, ``mx``
    (n, L) and ``mH`` (L,): mx_i = w_i dM_i/dx' a_i and mH = sum_i w_i (dM_i/dx' b_i +
    dM_i/dH) + the frozen kernels' slope, i.e. the derivatives of M_t by x_{t-1} and by
    H_t."""

    x: np.ndarray
    M: np.ndarray
    a: np.ndarray
    b: np.ndarray
    mx: np.ndarray
    mH: np.ndarray
    H: np.ndarray


class HistorySensitivity:
    """Runs of ``hem`` at a fixed step ``dt`` (s) with their derivatives by the history."""

    def __init__(self, hem: HEM, dt: float, compiled: bool = True):
        self.hem, self.dt, self.n = hem, float(dt), hem.n
        self.compiled = compiled
        self._curvature_maps: dict[int, ca.Function] = {}

    # --- the model's expressions ------------------------------------------------------
    def _symbols(self):
        return ca.SX.sym("x", self.n), ca.SX.sym("H")

    @cached_property
    def step_function(self) -> ca.Function:
        """(x, H) -> (x', [M; a; b; mx; mH]) for one step of dt (see :class:`Run`)."""
        hem, x, H = self.hem, *self._symbols()
        w = ca.DM(hem.weights)
        x1, M1, a, b, dMdx, dMdH = kernel_partials(x, H + hem.HI, hem.Hc, self.dt, hem.kernel)
        M = ca.dot(w, M1) + hem._frozen(H)
        mH = ca.dot(w, dMdx * b + dMdH) + hem._frozen_slope
        f = ca.Function("hem_sens_step", [x, H], [x1, ca.vertcat(M, a, b, w * dMdx * a, mH)])
        return compile_function(f) if self.compiled else f

    @cached_property
    def curvature_function(self) -> ca.Function:
        """(x, H) -> [fxx; fxH; fHH; mxx; mxH; mHH] (6n): per kernel, the second partials
        of the step's fraction f(x, H) and of its weighted magnetization w M(f(x, H), H)."""
        hem, (x, H) = self.hem, (ca.SX.sym("x"), ca.SX.sym("H"))
        HI, Hc, w = ca.SX.sym("HI"), ca.SX.sym("Hc"), ca.SX.sym("w")
        x1, M1, *_ = kernel_partials(x, H + HI, Hc, self.dt, hem.kernel)
        z = ca.vertcat(x, H)
        out = []
        for e in (x1, w * M1):
            h = ca.hessian(e, z)[0]
            out += [h[0, 0], h[0, 1], h[1, 1]]
        k = ca.Function("hem_curv_kernel", [x, H, HI, Hc, w], [ca.vertcat(*out)])
        # one kernel compiled and mapped (its second derivatives through the erfcx
        # branches are long; expanded over the grid they took gcc minutes)
        k = compile_function(k) if self.compiled else k
        xs, Hs = ca.MX.sym("x", self.n), ca.MX.sym("H")
        mapped = k.map(self.n)(xs.T, ca.repmat(Hs, 1, self.n), ca.DM(hem.HI).T,
                               ca.DM(hem.Hc).T, ca.DM(hem.weights).T)
        return ca.Function("hem_curv_step", [xs, Hs], [ca.vec(mapped.T)])

    @cached_property
    def _runner(self) -> Accumulator:
        return Accumulator(self.step_function)

    # --- runs and derivatives -----------------------------------------------------------
    def run(self, x0, H) -> Run:
        """Run from fractions x0 (n,) over the fields H (L,) (A/m)."""
        H = np.asarray(H, float).ravel()
        X, Y = self._runner.run(np.asarray(x0, float), H.reshape(1, -1), keep_states=True)
        n = self.n
        x = np.hstack([np.asarray(x0, float).reshape(-1, 1), X])
        return Run(x=x, M=Y[0], a=Y[1:1 + n], b=Y[1 + n:1 + 2 * n],
                   mx=Y[1 + 2 * n:1 + 3 * n], mH=Y[1 + 3 * n], H=H)

    @staticmethod
    def jacobian(r: Run):
        """(JH, JX, QH, qX): dM/dH (L x L, lower triangular), dM/dX (L x n), dx_L/dH
        (n x L) and dx_L/dX (n,; diagonal) of a run."""
        n, L = r.a.shape
        Q, q = np.zeros((n, L)), np.ones(n)
        JH, JX = np.zeros((L, L)), np.zeros((L, n))
        for t in range(L):
            JH[t, :t] = r.mx[:, t] @ Q[:, :t]
            JH[t, t] = r.mH[t]
            JX[t] = r.mx[:, t] * q
            Q[:, :t] *= r.a[:, t:t + 1]
            q = q * r.a[:, t]
            Q[:, t] = r.b[:, t]
        return JH, JX, Q, q

    def hessian(self, r: Run, lam, mu=None):
        """Second derivatives of ``lam' M + mu' x_L`` by (X, H): (HHH (L x L), HXH
        (n x L), hXX (n,; diagonal)), symmetric in H. ``lam`` (L,), ``mu`` (n,) or None."""
        n, L = r.a.shape
        lam = np.asarray(lam, float)
        if L not in self._curvature_maps:
            self._curvature_maps[L] = self.curvature_function.map(L)
        C = np.array(self._curvature_maps[L](r.x[:, :-1], r.H.reshape(1, -1)))
        fxx, fxH, fHH, mxx, mxH, mHH = (C[j * n:(j + 1) * n] for j in range(6))
        # adjoint of the fractions after each step: p[:, t] = d(objective)/d x_t
        p = np.zeros((n, L))
        p[:, L - 1] = 0.0 if mu is None else mu
        for t in range(L - 1, 0, -1):
            p[:, t - 1] = lam[t] * r.mx[:, t] + p[:, t] * r.a[:, t]
        A = lam * mxx + p * fxx            # coefficient of sigma_{t-1} sigma_{t-1}'
        B = lam * mxH + p * fxH            # of sigma_{t-1} e_t' + e_t sigma_{t-1}'
        Cd = lam * mHH + p * fHH           # of e_t e_t'
        # R[:, t] = sum over later steps s > t of A_s (prod_{t<r<s} a_r)^2, t = -1..L-1
        R = np.zeros((n, L + 1))           # column t + 1 holds R_t
        for t in range(L - 2, -2, -1):
            R[:, t + 1] = A[:, t + 1] + r.a[:, t + 1] ** 2 * R[:, t + 2]
        HH, HX = np.zeros((L, L)), np.zeros((n, L))
        hXX = R[:, 0].copy()
        Q, q = np.zeros((n, L)), np.ones(n)        # sigma_{t-1}: fields, start fractions
        for t in range(L):
            HH[:t, t] += Q[:, :t].T @ B[:, t]
            HX[:, t] += B[:, t] * q
            Q[:, :t] *= r.a[:, t:t + 1]
            q = q * r.a[:, t]
            Q[:, t] = r.b[:, t]
            c = r.b[:, t] * R[:, t + 1]
            HH[:t + 1, t] += Q[:, :t + 1].T @ c
            HX[:, t] += c * q
            HH[t, t] += Cd[:, t].sum()
        HH = np.triu(HH) + np.triu(HH, 1).T
        return HH, HX, hXX
