"""Structural dynamics: force on the rod tip -> tip displacement, as linear state space.

* Lumped model (14)-(16): m y'' + c y' + k y = F.
* Distributed rod (10)-(13) by linear finite elements: fixed at x = 0, tip load
  (k_L, c_L, m_L) at x = l, Kelvin-Voigt damping c_D. The magnetostrictive stress is uniform
  along the rod, so in the weak form it acts as a point force at the tip (no Dirac
  derivative to approximate).

The magnetostrictive force (11)/(12) itself is :func:`magnetostrictive_force`.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..config.schema import ActuatorConfig, Lumped, Rod


@dataclass(frozen=True)
class StateSpace:
    """Continuous LTI system x' = A x + B u, y = C x (numpy arrays, SI units)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    @property
    def n(self) -> int:
        return self.A.shape[0]

    def frequency_response(self, f_Hz) -> np.ndarray:
        """C (j w I - A)^-1 B at the frequencies f_Hz (single input, single output)."""
        eye = np.eye(self.n)
        return np.array([(self.C @ np.linalg.solve(2j * np.pi * f * eye - self.A, self.B)).item()
                         for f in np.atleast_1d(f_Hz)])

    def series(self, other: "StateSpace") -> "StateSpace":
        """self followed by other (other's input is self's output); output is other's."""
        n1, n2 = self.n, other.n
        A = np.block([[self.A, np.zeros((n1, n2))], [other.B @ self.C, other.A]])
        B = np.vstack([self.B, np.zeros((n2, self.B.shape[1]))])
        return StateSpace(A, B, np.hstack([np.zeros((other.C.shape[0], n1)), other.C]))


@dataclass(frozen=True)
class ForceParameters:
    """The magnetostrictive force law's numbers, floats or CasADi symbols (for the fit).

    Parameters
    ----------
    area_m2 : the rod's cross-section, m^2.
    a1_N_per_A_m, a2_N_m2_per_A2 : the coefficients of (11), N/(A m) and N m^2/A^2.
    M_ref_A_per_m : the magnetization M^r the law is expanded about, A/m.
    """

    area_m2: object
    a1_N_per_A_m: object
    a2_N_m2_per_A2: object
    M_ref_A_per_m: object

    @classmethod
    def from_config(cls, cfg: ActuatorConfig) -> "ForceParameters":
        f = cfg.force
        return cls(cfg.geometry.area_m2, f.a1_N_per_A_m, f.a2_N_m2_per_A2, f.M_ref_A_per_m)


def magnetostrictive_force(M, p: ForceParameters):
    """F_m = A [a1 (M - M^r) + a2 (M - M^r)^2], N (eqs. 11, 14), for M in A/m."""
    d = M - p.M_ref_A_per_m
    return p.area_m2 * (p.a1_N_per_A_m * d + p.a2_N_m2_per_A2 * d * d)


def lumped_state_space(p: Lumped) -> StateSpace:
    """State [y, y'] of (15)-(16)."""
    A = np.array([[0.0, 1.0], [-p.stiffness_N_per_m / p.mass_kg, -p.damping_N_s_per_m / p.mass_kg]])
    return StateSpace(A, np.array([[0.0], [1.0 / p.mass_kg]]), np.array([[1.0, 0.0]]))


def rod_matrices(p: Rod, length: float, area: float):
    """Mass, damping and stiffness matrices of the FE rod (free nodes 1..n, tip last)."""
    n, h = p.n_elements, length / p.n_elements
    Me = p.density_kg_per_m3 * area * h / 6 * np.array([[2.0, 1.0], [1.0, 2.0]])
    Ke = area / h * np.array([[1.0, -1.0], [-1.0, 1.0]])
    M, K, C = (np.zeros((n + 1, n + 1)) for _ in range(3))
    for e in range(n):
        sl = np.ix_([e, e + 1], [e, e + 1])
        M[sl] += Me
        K[sl] += p.youngs_modulus_Pa * Ke
        C[sl] += p.damping_Pa_s * Ke
    M, K, C = M[1:, 1:], K[1:, 1:], C[1:, 1:]          # node 0 is clamped
    M[-1, -1] += p.tip_mass_kg
    K[-1, -1] += p.tip_stiffness_N_per_m
    C[-1, -1] += p.tip_damping_N_s_per_m
    return M, C, K


def rod_state_space(p: Rod, length: float, area: float) -> StateSpace:
    """State [w, w'] of the nodal (or, with ``p.modes``, the reduced) coordinates w; input
    tip force, output tip displacement w(l)."""
    M, C, K = rod_matrices(p, length, area)
    tip = np.zeros((M.shape[0], 1))
    tip[-1] = 1.0
    if p.modes is not None:
        V = reduced_basis(M, K, tip, p.modes)
        M, C, K, tip = V.T @ M @ V, V.T @ C @ V, V.T @ K @ V, V.T @ tip
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    B = np.vstack([np.zeros((n, 1)), Minv @ tip])
    return StateSpace(A, B, np.hstack([tip.T, np.zeros((1, n))]))


def reduced_basis(M, K, tip, modes: int) -> np.ndarray:
    """Orthonormal basis of the ``modes`` lowest undamped modes of (M, K) and the static
    shape K^-1 tip (columns, nodal coordinates).

    Projecting the rod on it keeps the lowest modes and, since the static shape is in the
    basis, the exact static compliance: the dropped modes act only through their static
    flexibility, which is accurate well below the first of them (docs/model.md,
    "Reduced rod")."""
    import scipy.linalg   # here, not at the top: its import costs more than a plant build

    _, shapes = scipy.linalg.eigh(K, M, subset_by_index=[0, modes - 1])
    Q, _ = np.linalg.qr(np.hstack([shapes, np.linalg.solve(K, tip)]))
    return Q


def structure_state_space(cfg: ActuatorConfig) -> StateSpace:
    s = cfg.structure
    if s.model == "lumped":
        return lumped_state_space(s.lumped)
    return rod_state_space(s.rod, cfg.geometry.length_m, cfg.geometry.area_m2)


def static_state(ss: StateSpace) -> np.ndarray:
    """The state at rest under a unit constant force (per N): A x + B = 0."""
    return -np.linalg.solve(ss.A, ss.B).ravel()


def static_compliance(ss: StateSpace) -> float:
    """Tip displacement per unit static force, m/N."""
    return float((ss.C @ static_state(ss)).item())


def first_mode_Hz(ss: StateSpace) -> float:
    """Lowest undamped-natural frequency among the oscillatory poles, Hz (nan if none)."""
    poles = np.linalg.eigvals(ss.A)
    osc = poles[np.abs(poles.imag) > 1e-9 * np.abs(poles).max()]
    return float(np.min(np.abs(osc)) / (2 * np.pi)) if osc.size else float("nan")


def impulse_l1_bound(ss: StateSpace, C: np.ndarray) -> float:
    """An upper bound on the L1 norm of the impulse response C e^(A t) B (per unit input,
    for example m per N s): the largest change of the output C x that an input bounded by
    one unit can cause from rest, over any time. With A = V diag(lam) V^-1 the response is
    sum_i r_i e^(lam_i t), r_i = (C V)_i (V^-1 B)_i, whose L1 norm is at most
    sum_i |r_i| / |Re lam_i| (the triangle inequality). Infinite (no bound) for a system
    that is not asymptotically stable or not diagonalizable to working precision."""
    lam, V = np.linalg.eig(ss.A)
    if not np.all(lam.real < 0) or np.linalg.cond(V) > 1e12:
        return float("inf")
    r = (np.atleast_2d(C) @ V).ravel() * np.linalg.solve(V, ss.B).ravel()
    return float(np.sum(np.abs(r) / -lam.real))


def foh_discretize(ss: StateSpace, dt: float):
    """Exact discretization for an input linear between samples (first-order hold).

    x[k+1] = Phi x[k] + G0 u[k] + G1 u[k+1]; exact whatever the stiffness of A."""
    n, m = ss.n, ss.B.shape[1]
    big = np.zeros((n + 2 * m, n + 2 * m))
    big[:n, :n] = ss.A * dt
    big[:n, n:n + m] = ss.B * dt
    big[n:n + m, n + m:] = np.eye(m)
    E = expm(big)
    Phi, Gam, Lam = E[:n, :n], E[:n, n:n + m], E[:n, n + m:]
    return Phi, Gam - Lam, Lam


# Higham (2005), "The scaling and squaring method for the matrix exponential revisited":
# the [13/13] Pade coefficients and the 1-norm up to which that approximant has backward
# error below the unit roundoff
_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
           129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
           40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152


def expm(A: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with the [13/13] Pade approximant
    (Higham 2005), in numpy: the plant's discretizations need one small exponential,
    and importing scipy.linalg for it cost more than building the plant."""
    A, d = _balance(np.asarray(A, float))
    norm = np.linalg.norm(A, 1)
    s = max(0, int(np.ceil(np.log2(norm / _THETA13)))) if norm > 0 else 0
    A = A / 2.0**s
    b, eye = _PADE13, np.eye(A.shape[0])
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2)
             + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    E = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        E = E @ E
    return E * (d[:, None] / d[None, :])        # undo the balancing: D E D^-1


def _balance(A: np.ndarray):
    """(D^-1 A D, diag D) with D a diagonal of powers of two (exact) that makes each
    state's row and column norms alike (Parlett and Reinsch, as LAPACK's dgebal). The
    plant's states span many decades (metres, volts): without it the norm, and the
    squarings the exponential needs, grow by orders of magnitude."""
    A, d = A.copy(), np.ones(A.shape[0])
    for _ in range(100):                          # converges in a few sweeps
        changed = False
        for i in range(A.shape[0]):
            c = np.sum(np.abs(A[:, i])) - abs(A[i, i])
            r = np.sum(np.abs(A[i, :])) - abs(A[i, i])
            if c <= 0 or r <= 0:
                continue
            f = 2.0 ** np.floor(0.5 * np.log2(r / c) + 0.5)
            if f != 1 and c * f + r / f < 0.95 * (c + r):
                A[:, i] *= f
                A[i, :] /= f
                d[i] *= f
                changed = True
        if not changed:
            break
    return A, d


def foh_step(Phi, G0, G1, z, F, F_next):
    """One step of :func:`foh_discretize`'s update, z' = Phi z + G0 F + G1 F_next, for
    the force F at the step's start and F_next at its end (N); CasADi or numbers."""
    return ca.mtimes(Phi, z) + G0 * F + G1 * F_next
