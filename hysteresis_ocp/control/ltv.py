"""LTV LQG design along a nominal trajectory: the linearization of a plant's sample step
along it, the finite-horizon LQR (backward Riccati) and the Kalman filter (forward).

The system, in deviations from the nominal trajectory (s*_k, u*_k):

    dx_k+1 = A_k dx_k + B_k du_k + w_k,    dy_k = C dx_k + v_k,

with A_k, B_k the Jacobians of the plant's step at (s*_k, u*_k) and C the measurement
row (the measured displacement is linear in the state). Everything here is numpy on
arrays stacked over the samples (A: (n, nx, nx), B: (n, nx, nu)); the controller that
runs the gains on the rig is ``hybrid_ltv``.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..plant.base import Plant, build_plant


@dataclass
class Trajectory:
    """A nominal trajectory and the Jacobians of the step along it.

    S: states at samples 0..n (nx, n + 1); u: inputs 0..n-1; A: (n, nx, nx); B: (n, nx, 1);
    C: (1, nx), the measured displacement (m) of a state."""

    S: np.ndarray
    u: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray


def smooth_step(act: Plant) -> ca.Function:
    """``act``'s sample step without the DAC and ADC rounding (whose derivatives are zero
    almost everywhere), compiled."""
    return build_plant(act.cfg, quantize=False).step_function


def measurement_row(act: Plant) -> np.ndarray:
    """C (1, nx): the measured displacement (m) as a row on the whole state."""
    C = np.zeros((1, act.layout.size))
    C[0, act.layout.z] = np.asarray(act.C_meas, float).ravel()
    return C


def linearize_along(act: Plant, u: np.ndarray, s0: np.ndarray, step: ca.Function | None = None,
                    relative_step: float = 1e-6, block: int = 64) -> Trajectory:
    """The nominal trajectory of ``act`` (its own step, noise-free) driven by ``u`` from
    ``s0``, and the Jacobians of the unrounded step (``smooth_step``) along it.

    Central differences of the step, each state moved by ``relative_step`` times its
    largest magnitude along the trajectory (1 for a state that stays at 0), the input by
    ``relative_step`` V. Not the step's automatic derivative: the plant's field solve is an
    iteration with an early exit and bisection near kernel flips, and differentiating
    the iterations gives the derivative of the last iterate, which at a bisection step is
    not the solution's (off by up to the whole entry in the drive and M columns, the
    iteration's starting values)."""
    u = np.asarray(u, float).ravel()
    n, nx = u.size, act.layout.size
    sim = act.simulate(u, s0=s0, noise=np.zeros((2, n)), keep_states=True)
    S = sim.states
    f = step or smooth_step(act)
    h = relative_step * np.where(np.abs(S).max(axis=1) > 0, np.abs(S).max(axis=1), 1.0)
    D = np.hstack([np.diag(h), np.zeros((nx, 1))])               # (nx, nx + 1)
    du = np.concatenate([np.zeros(nx), [relative_step]])
    A, B = np.empty((n, nx, nx)), np.empty((n, nx, 1))
    for a in range(0, n, block):
        ks = np.arange(a, min(a + block, n))
        m = ks.size * (nx + 1)
        Sp = (np.repeat(S[:, ks], nx + 1, axis=1) + np.tile(D, ks.size))
        Sm = (np.repeat(S[:, ks], nx + 1, axis=1) - np.tile(D, ks.size))
        up = np.repeat(u[ks], nx + 1) + np.tile(du, ks.size)
        um = np.repeat(u[ks], nx + 1) - np.tile(du, ks.size)
        g = f.map(2 * m)
        out = np.array(g(np.hstack([Sp, Sm]), np.concatenate([up, um]).reshape(1, -1),
                         np.zeros((2, 2 * m)), np.zeros((len(act.disturbances), 2 * m)))[0])
        J = (out[:, :m] - out[:, m:]).reshape(nx, ks.size, nx + 1)
        J /= 2 * np.concatenate([h, [relative_step]])[None, None, :]
        A[ks] = J[:, :, :nx].transpose(1, 0, 2)
        B[ks] = J[:, :, nx:].transpose(1, 0, 2)
    return Trajectory(S, u, A, B, measurement_row(act))


def lqr_gains(A, B, Q, R, Q_final=None) -> np.ndarray:
    """Finite-horizon LQR gains K_k (n, nu, nx), du_k = -K_k dx_k, minimizing
    sum_k (dx_k' Q dx_k + du_k' R du_k) + dx_n' Q_final dx_n (default Q) by the backward
    Riccati recursion."""
    n = A.shape[0]
    P = np.array(Q if Q_final is None else Q_final, float)
    K = np.empty((n, B.shape[2], A.shape[1]))
    for k in range(n - 1, -1, -1):
        Ak, Bk = A[k], B[k]
        PB = P @ Bk
        K[k] = np.linalg.solve(R + Bk.T @ PB, PB.T @ Ak)
        P = Q + Ak.T @ P @ (Ak - Bk @ K[k])
        P = 0.5 * (P + P.T)
    return K


def kalman_gains(A, C, W, V, P0) -> tuple[np.ndarray, np.ndarray]:
    """Measurement-update Kalman gains M_k (n + 1, nx, ny) of the filter

        x_k|k = x_k|k-1 + M_k (y_k - C x_k|k-1),   x_k+1|k = A_k x_k|k + B_k u_k,

    for process noise w_k ~ (0, W_k) (W: (n, nx, nx) or one (nx, nx)), measurement
    noise (0, V) and the prior covariance P0 of x_0|-1; and the predicted covariances
    P_k|k-1 (n + 1, nx, nx)."""
    n, nx = A.shape[0], A.shape[1]
    W = np.broadcast_to(W, (n, nx, nx))
    M = np.empty((n + 1, nx, C.shape[0]))
    Ps = np.empty((n + 1, nx, nx))
    P = np.array(P0, float)
    for k in range(n + 1):
        Ps[k] = P
        M[k] = np.linalg.solve(C @ P @ C.T + V, C @ P).T
        if k == n:
            break
        P_upd = P - M[k] @ C @ P
        P = A[k] @ P_upd @ A[k].T + W[k]
        P = 0.5 * (P + P.T)
    return M, Ps
