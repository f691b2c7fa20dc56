"""An observer of the design model from the rig's measurement alone: the model run with
the applied command, an integrating output disturbance and output-error injection.

The model is x_k+1 = f(x_k, u_k), its measured displacement h(x_k) (the plant's own step
and sensor chain, unquantized). The rig's measurement is taken as

    y_meas,k = h(x_k) + d_k + v_k,    d_k+1 = d_k + w_d,k          (order 1)
                                      d_k+1 = d_k + s_k, s_k+1 = s_k + w_d,k   (order 2)

with v white (``measurement_noise_m_rms``), d a random walk or a ramp whose slope is one
(``disturbance_step_m_rms`` per sample: what the model does not explain) and process
noise entering like the DAC command (``input_noise_V_rms``). Each sample the innovation
nu_k = y_meas,k - h(x_k) - d_k corrects the estimate, [x; d (; s)] += K nu_k, and the
model predicts the next one with the command applied. A ramp is what a disturbance that
follows the reference's motion looks like over a few samples; the prediction then
extrapolates it instead of holding it. K is the steady Kalman gain (filtered form) of
that noise model on the model linearized at the operating point, from the discrete
Riccati equation solved by the structure-preserving doubling algorithm.
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError


def disturbance_model(order: int) -> np.ndarray:
    """The disturbance's transition (order x order): an integrator chain, d first."""
    return np.eye(order) + np.eye(order, k=1)


def augmented(A: np.ndarray, C: np.ndarray, order: int = 1):
    """(A_a, C_a) of the state [x; d (; its slope)]: d added to the output."""
    n = A.shape[0]
    Aa = np.zeros((n + order, n + order))
    Aa[:n, :n], Aa[n:, n:] = A, disturbance_model(order)
    return Aa, np.hstack([np.ravel(C), [1.0], np.zeros(order - 1)])[None, :]


def noise_covariances(B: np.ndarray, input_noise: float, disturbance_step: float,
                      measurement_noise: float, order: int = 1):
    """(W, V): the process covariance of the augmented state (input-like noise through
    B, the random walk of the disturbance's last state) and the measurement's variance."""
    b = np.ravel(B)
    W = np.zeros((b.size + order, b.size + order))
    W[:b.size, :b.size] = input_noise ** 2 * np.outer(b, b)
    W[-1, -1] = disturbance_step ** 2
    return W, np.array([[measurement_noise ** 2]])


def filter_riccati(A: np.ndarray, C: np.ndarray, W: np.ndarray, V: np.ndarray,
                   tol: float = 1e-13, max_iter: int = 200) -> np.ndarray:
    """P, the steady predicted covariance: P = A P A' - A P C' (C P C' + V)^-1 C P A' + W,
    by doubling (each iteration doubles the horizon of the Riccati recursion from 0)."""
    Ak, Gk, Hk = A.T.copy(), C.T @ np.linalg.solve(V, C), W.copy()
    eye = np.eye(A.shape[0])
    for _ in range(max_iter):
        S = np.linalg.solve(eye + Gk @ Hk, np.hstack([Ak, Gk]))
        IA, IG = S[:, :A.shape[0]], S[:, A.shape[0]:]
        H_next = Hk + Ak.T @ Hk @ IA
        Gk, Ak = Gk + Ak @ IG @ Ak.T, Ak @ IA
        done = np.max(np.abs(H_next - Hk)) <= tol * max(np.max(np.abs(H_next)), 1e-300)
        Hk = 0.5 * (H_next + H_next.T)
        if done:
            return Hk
    raise ConfigError(f"control.mpc.observer: the Kalman gain's Riccati equation did not "
                      f"converge in {max_iter} doublings; choose other noise levels")


def kalman_gain(A: np.ndarray, B: np.ndarray, C: np.ndarray, input_noise: float,
                disturbance_step: float, measurement_noise: float, order: int = 1):
    """(K, P): the filtered steady Kalman gain of the augmented state (n + order values,
    per metre of innovation) for the linearized model (A, B, h's row C) and the noise
    model of the module, and the predicted covariance P."""
    Aa, Ca = augmented(A, C, order)
    W, V = noise_covariances(B, input_noise, disturbance_step, measurement_noise, order)
    P = filter_riccati(Aa, Ca, W, V)
    K = (P @ Ca.T / (Ca @ P @ Ca.T + V)).ravel()
    return K, P
