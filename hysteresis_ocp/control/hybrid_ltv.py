"""Controller ``hybrid_ltv``: the optimal feedforward u* plus an LQG perturbation feedback
designed along the optimal trajectory (the paper's hybrid (33)-(34) with the PI replaced).

Offline, before the run (``HybridLTV.schedule``): the design model is driven by u* from
its state after the protocol (the nominal trajectory s*, whose measurement is the
nominal about which the hybrid feeds back) and its sample step is linearized along it,
A_k = df/ds, B_k = df/du at (s*_k, u*_k) (central differences): the hysteresis slope
dM/dH enters A_k and B_k and varies along the cycle. The model is augmented with an input disturbance d (a
random walk, plus ``harmonics`` oscillators at the reference's fundamental and its
multiples: the internal model of a periodic mismatch). On it, a finite-horizon LQR
(backward Riccati) gives K_k and a Kalman filter (forward) gives the measurement-update
gains M_k (``control.ltv``).

On the rig, at sample k, with dy_k = y_meas,k - y*_k (the rig's measurement only):

    dz_k|k = dz_k|k-1 + M_k (dy_k - C dx_k|k-1),      dz = [dx; d],  dx = x_hat - s*_k,
    u_k = u*_k - K_k dz_k|k,
    x_hat_k+1 = f(s*_k + dx_k|k, u_k + d_k|k),        d_k+1 = A_d d_k|k,

the time update through the design model's own step f (to first order A_k dx + B_k du:
the LTV model; the step itself keeps the estimate on the model's manifold of fractions).
The schedule per sample is s*_k, K_k, M_k and A_d: 3 nx + nd (nd + 2) values (A_d is
the same in every column: it depends on the reference, which the compiled loop does not).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import minimize_scalar

from ..plant.base import Plant
from ..plant.protocol import prepare
from . import ltv
from .controllers import Controller, register
from .pi import ZERO, PIGains


@dataclass(frozen=True, eq=False)
class LTVDesign:
    """What hybrid_ltv runs of the design model: the plant, its state after the protocol,
    the ``control.hybrid_ltv`` settings and its unrounded step (``ltv.smooth_step``)."""

    plant: Plant
    state0: np.ndarray
    settings: object
    step: ca.Function

    @property
    def nx(self) -> int:
        return self.plant.layout.size

    @property
    def nd(self) -> int:
        return 1 + 2 * self.settings.harmonics

    @property
    def disturbance_row(self) -> np.ndarray:
        """C_d: the input disturbance (V) of the disturbance states (the random walk and
        one component of each oscillator)."""
        c = np.zeros(self.nd)
        c[0::2] = 1.0
        return c


def fundamental_Hz(reference: np.ndarray, dt: float) -> float:
    """The reference's fundamental: the frequency of the sine (with a mean) that fits the
    reference best in least squares, from the sample before its first nonzero one (the
    lead-in's zeros left out), searched near the peak of its zero-padded periodogram.
    Exact for a sampled sine; the dominant frequency of any other reference."""
    r = np.asarray(reference, float)
    nonzero = np.flatnonzero(r)
    r = r[max(nonzero[0] - 1, 0):] if nonzero.size else r
    m = 64 * r.size
    step = 1.0 / (m * dt)
    coarse = float(np.argmax(np.abs(np.fft.rfft(r - r.mean(), m))[1:]) + 1) * step
    k = np.arange(r.size)

    def residual(f):
        X = np.column_stack([np.sin(2 * np.pi * f * dt * k), np.cos(2 * np.pi * f * dt * k),
                             np.ones(r.size)])
        return float(np.sum((r - X @ np.linalg.lstsq(X, r, rcond=None)[0]) ** 2))

    # within half a bin of the unpadded record (64 padded bins): the peak of a record of
    # a few periods sits that far off by the leakage of the negative frequency
    found = minimize_scalar(residual, bounds=(max(coarse - 32 * step, step / 2), coarse + 32 * step),
                            method="bounded", options={"xatol": 1e-10 * coarse})
    return float(found.x)


def disturbance_dynamics(harmonics: int, f0_Hz: float, dt: float, up_to_Hz: float) -> np.ndarray:
    """A_d: the random walk (1) and rotations by 2 pi h f0 dt for the harmonics h =
    1..harmonics up to ``up_to_Hz`` and below Nyquist; a slot above them is zero (its
    state stays 0)."""
    nd = 1 + 2 * harmonics
    Ad = np.zeros((nd, nd))
    Ad[0, 0] = 1.0
    for h in range(1, harmonics + 1):
        # (a harmonic at the limit itself is in: f0 is fitted, within 1e-8 of it)
        if h * f0_Hz > min(up_to_Hz, 0.5 / dt) * (1 + 1e-8) or f0_Hz <= 0:
            continue
        c, s = np.cos(2 * np.pi * h * f0_Hz * dt), np.sin(2 * np.pi * h * f0_Hz * dt)
        Ad[2 * h - 1:2 * h + 1, 2 * h - 1:2 * h + 1] = [[c, -s], [s, c]]
    return Ad


def design_gains(model: LTVDesign, traj: ltv.Trajectory, Ad: np.ndarray):
    """(K (n, na), M (n, na)): the LQR and Kalman gains on the trajectory's linearization
    augmented with the input disturbance, na = nx + nd, in the plant's own units.

    Computed in scaled coordinates (each state over its range along the trajectory, 1
    where it does not move): the state mixes fields of 1e5 A/m with displacements of
    1e-5 m, and the recursions are better conditioned on numbers near 1."""
    p, nx, nd = model.settings, model.nx, model.nd
    n = traj.u.size
    ptp = np.ptp(traj.S, axis=1)
    scale = np.concatenate([np.where(ptp > 0, ptp, 1.0), np.ones(nd)])
    na = nx + nd
    Bd = traj.B[:, :, :] * model.disturbance_row[None, None, :]
    A = np.zeros((n, na, na))
    A[:, :nx, :nx], A[:, :nx, nx:], A[:, nx:, nx:] = traj.A, Bd, Ad
    B = np.zeros((n, na, 1))
    B[:, :nx] = traj.B
    C = np.concatenate([traj.C, np.zeros((1, nd))], axis=1)
    # scaled: A~ = T^-1 A T, B~ = T^-1 B, C~ = C T
    As = A * scale[None, None, :] / scale[None, :, None]
    Bs = B / scale[None, :, None]
    Cs = C * scale[None, :]
    Q = Cs.T @ Cs / p.output_scale_m ** 2
    R = np.array([[1.0 / p.input_scale_V ** 2]])
    K = ltv.lqr_gains(As, Bs, Q, R)[:, 0, :] / scale[None, :]
    W = np.zeros((n, na, na))
    W[:, :nx, :nx] = Bs[:, :nx] @ Bs[:, :nx].transpose(0, 2, 1) * p.input_noise_V ** 2
    W[:, nx, nx] = p.disturbance_step_V ** 2
    idx = nx + 1 + np.flatnonzero(np.any(Ad[1:] != 0, axis=1))     # the oscillators in use
    W[:, idx, idx] = p.harmonic_step_V ** 2
    V = np.array([[p.measurement_noise_m ** 2]])
    P0 = W[0].copy()               # the start: the disturbance states' prior, once
    used = np.concatenate([[nx], idx])
    P0[used, used] = p.disturbance_prior_V ** 2
    M, _ = ltv.kalman_gains(As, Cs, W, V, P0)
    M = M[:n, :, 0] * scale[None, :]
    return K, M


class HybridLTV(Controller):
    """u* plus the LTV LQG perturbation feedback designed along the optimal trajectory."""

    needs_model = True

    def model_of(self, design: Plant) -> LTVDesign:
        return LTVDesign(design, prepare(design).state, design.cfg.control.hybrid_ltv,
                         ltv.smooth_step(design))

    def model_key(self, model: LTVDesign) -> str:
        data = repr(model.settings.model_dump()).encode() + model.state0.tobytes()
        return hashlib.sha256(data).hexdigest()

    def state_size(self, model: LTVDesign) -> int:
        return model.nx + model.nd

    def initial_state(self, model: LTVDesign) -> np.ndarray:
        return np.concatenate([model.state0, np.zeros(model.nd)])

    def schedule_size(self, model: LTVDesign) -> int:
        return 3 * model.nx + model.nd * (model.nd + 2)

    def schedule(self, model: LTVDesign, u_ff, y_nominal, reference) -> np.ndarray:
        dt = model.plant.dt
        traj = ltv.linearize_along(model.plant, u_ff, model.state0, model.step)
        f0 = fundamental_Hz(reference, dt) if model.settings.harmonics else 0.0
        Ad = disturbance_dynamics(model.settings.harmonics, f0, dt,
                                  model.settings.harmonics_up_to_Hz)
        K, M = design_gains(model, traj, Ad)
        n = traj.u.size
        return np.vstack([traj.S[:, :n], K.T, M.T, np.tile(Ad.reshape(-1, 1, order="F"), (1, n))])

    def command(self, y_star, y_next, y_meas, u_ff, state, gains: PIGains, dt: float,
                model: LTVDesign, schedule=None):
        nx, nd = model.nx, model.nd
        na = nx + nd
        s_nom = schedule[:nx]
        K, M = schedule[nx:nx + na], schedule[nx + na:nx + 2 * na]
        Ad = ca.reshape(schedule[nx + 2 * na:], nd, nd)
        C = ca.DM(ltv.measurement_row(model.plant))
        e = y_star - y_meas
        dz = ca.vertcat(state[:nx] - s_nom, state[nx:])
        innovation = -e - ca.mtimes(C, dz[:nx])
        dz = dz + M * innovation
        u = u_ff - ca.dot(K, dz)
        d_in = ca.dot(ca.DM(model.disturbance_row), dz[nx:])
        x_next, _ = model.plant.step_function(s_nom + dz[:nx], u + d_in, ca.DM.zeros(2),
                                             ca.DM.zeros(len(model.plant.disturbances)))
        return u, e, ca.vertcat(x_next, ca.mtimes(Ad, dz[nx:])), 0

    def config_gains(self, cfg) -> PIGains:
        """None: the gains are designed per run (``control.hybrid_ltv``)."""
        return ZERO

    def gains(self, gains: PIGains) -> PIGains:
        return ZERO

    def describe_gains(self, gains: PIGains, length_m: float, model=None) -> dict:
        """The law and, with the model, ``control.hybrid_ltv``'s settings as run (units
        in the keys)."""
        law = {"law": "LTV LQG along the optimal trajectory (control.hybrid_ltv)"}
        return law if model is None else {**law, **model.settings.model_dump()}


HYBRID_LTV = register(HybridLTV("hybrid_ltv", "optimal + LTV LQG perturbation",
                                feedforward=True, feedback=True))
