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

from ..codegen import mapped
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


def step_jacobians(act: Plant) -> ca.Function:
    """jac(s, u) -> (A, B): the Jacobians of ``act``'s sample step (its equations
    without the DAC and ADC rounding, whose derivatives are zero almost everywhere) in
    the state and the DAC input. CasADi's virtual machine evaluates them (about 30 ms a
    sample on the default design model): generated C of the dense Jacobians takes gcc
    minutes and a gigabyte to build, more than a run's worth of evaluations."""
    smooth = build_plant(act.cfg, quantize=False, compiled=False)
    s, u = ca.MX.sym("s", act.layout.size), ca.MX.sym("u")
    s_next, _ = smooth.step_function(s, u, ca.DM.zeros(2))
    jac = ca.Function("step_jacobians", [s, u],
                      [ca.densify(ca.jacobian(s_next, s)), ca.densify(ca.jacobian(s_next, u))])
    return jac


def measurement_row(act: Plant) -> np.ndarray:
    """C (1, nx): the measured displacement (m) as a row on the whole state."""
    C = np.zeros((1, act.layout.size))
    C[0, act.layout.z] = np.asarray(act.C_meas, float).ravel()
    return C


def linearize_along(act: Plant, u: np.ndarray, s0: np.ndarray, jac: ca.Function | None = None) -> Trajectory:
    """The nominal trajectory of ``act`` (its own step, noise-free) driven by ``u`` from
    ``s0``, and the Jacobians of the step along it."""
    u = np.asarray(u, float).ravel()
    sim = act.simulate(u, s0=s0, noise=np.zeros((2, u.size)), keep_states=True)
    S = sim.states
    jac = jac or step_jacobians(act)
    nx = act.layout.size
    A_all, B_all = mapped(jac, u.size)(S[:, :-1], u.reshape(1, -1))
    A = np.array(A_all).reshape(nx, u.size, nx).transpose(1, 0, 2)
    B = np.array(B_all).T.reshape(u.size, nx, 1)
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
