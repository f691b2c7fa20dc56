"""The sensitivity of the MPC perturbation loop (controller hybrid_mpc) on its design
model: how it changes an output disturbance at each frequency.

Without active bounds the QP's solution is linear in the estimate, so the loop of
hybrid_mpc around the linearized design model is linear time-invariant: the plant
x_k+1 = A x_k + B du_k, y_k = C x_k + w_k (w an output disturbance), the observer's
correction by y_k and prediction, du_k the first input of the unconstrained QP. |S| is
the gain from w to y: below 1 the loop removes that part of an error, above 1 it
amplifies it (docs/control.md). The settings are the design config's ``control.mpc``.

With ``--max-sensitivity MS`` it also gives the input-change weight Rd for which the
loop's peak sensitivity over the PI design's grid (1500 log-spaced points from 1 Hz to
Nyquist) is MS: the rule of the hybrid's perturbation PI (docs/control.md, "The
perturbation loop's gains"), by bisection on log Rd (the peak falls as Rd rises).

Run:  python experiments/mpc_sensitivity.py [--set control.mpc.KEY=V ...] [--max-sensitivity MS]
      (prints a Markdown table; a few seconds per weight)
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import override_config
from hysteresis_ocp.control import controller
from hysteresis_ocp.control.mpc import first_difference, qp_hessian
from hysteresis_ocp.plant import build_plant

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
FREQUENCIES_HZ = (100, 300, 500, 1000, 2000, 3000, 4000)


def loop_matrices(m):
    """(A_cl, B_w, C_cl, D_w) of the loop from w_k to y_k, the state [x; x_hat; d_hat;
    du_k-1] (order-1 disturbance)."""
    n, N, w, dt = m.n, m.N, m.settings.weights, m.plant.dt
    A, B, C = m.A, m.B, m.C
    Kx, Kd = m.gain[:n], m.gain[n]
    e1 = np.eye(N)[:, 0]
    # the unconstrained plan: -H^-1 2 dt (Q G' (Phi x_c + 1 d_c) - Rd D' e1 du_prev)
    Hinv_row = np.linalg.solve(m.hessian, np.eye(N))[0]
    Lx = -Hinv_row @ (2 * dt * w.Q_per_m2_s * m.G.T @ m.Phi)
    Ld = -Hinv_row @ (2 * dt * w.Q_per_m2_s * m.G.T @ np.ones(N))
    Lu = Hinv_row @ (2 * dt * w.Rd_per_V2_s * first_difference(N).T @ e1)
    size = 2 * n + 2
    # the innovation nu = C x + w - C x_hat - d_hat, as rows over [z; w]
    nu = np.concatenate([C, -C, [-1.0, 0.0], [1.0]])
    xc = np.hstack([np.zeros((n, n)), np.eye(n), np.zeros((n, 3))]) + np.outer(Kx, nu)
    dc = np.concatenate([np.zeros(2 * n), [1.0, 0.0, 0.0]]) + Kd * nu
    du = Lx @ xc + Ld * dc + Lu * np.eye(size + 1)[size - 1]
    rows = np.zeros((size, size + 1))
    rows[:n, :n] = A
    rows[:n] += np.outer(B, du)
    rows[n:2 * n] = A @ xc + np.outer(B, du)
    rows[2 * n], rows[2 * n + 1] = dc, du
    return rows[:, :size], rows[:, size], np.concatenate([C, np.zeros(n + 2)]), 1.0


def with_rd(m, rd: float):
    """The model ``m`` with the input-change weight Rd (1/(V^2 s)) instead of its own."""
    st = m.settings
    st = st.model_copy(update={"weights": st.weights.model_copy(update={"Rd_per_V2_s": rd})})
    return dataclasses.replace(m, settings=st, hessian=qp_hessian(m.G, st.weights, m.plant.dt))


def sensitivity(m, frequencies_Hz) -> np.ndarray:
    """|S| of the loop at the frequencies (Hz), by the loop's eigenvectors."""
    Acl, Bw, Ccl, Dw = loop_matrices(m)
    # (the kernels that cannot switch at the operating point are identity rows of A:
    # eigenvalues at 1, neither driven nor seen; a mode beyond the unit circle is not)
    radius = np.max(np.abs(np.linalg.eigvals(Acl)))
    if radius > 1 + 1e-9:
        raise SystemExit(f"the loop is unstable (spectral radius {radius:.6f})")
    lam, V = np.linalg.eig(Acl)
    left, right = Ccl @ V, np.linalg.solve(V, Bw)
    z = np.exp(2j * np.pi * np.asarray(frequencies_Hz, float) * m.plant.dt)
    return np.abs(((left * right)[None, :] / (z[:, None] - lam[None, :])).sum(axis=1) + Dw)


def peak(m) -> tuple[float, float]:
    """(max |S|, where, Hz) over the PI design's grid."""
    grid = np.logspace(0, np.log10(0.5 / m.plant.dt), 1500)
    s = sensitivity(m, grid)
    return float(s.max()), float(grid[np.argmax(s)])


def rd_for_peak(m, target: float, low: float = 1e-6, high: float = 1e3) -> float:
    """The Rd (1/(V^2 s)) whose loop peaks at ``target``, by bisection on log Rd."""
    if peak(with_rd(m, high))[0] > target or peak(with_rd(m, low))[0] < target:
        raise SystemExit(f"no Rd in [{low:g}, {high:g}] gives a peak of {target:g}")
    for _ in range(40):
        mid = np.sqrt(low * high)
        low, high = (mid, high) if peak(with_rd(m, mid))[0] > target else (low, mid)
        if high / low < 1.01:
            break
    return float(np.sqrt(low * high))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", nargs="*", default=[])
    ap.add_argument("--max-sensitivity", type=float, default=None, metavar="MS")
    args = ap.parse_args()
    cfg = load_config(CONFIGS / "oty77-rod.yaml")
    cfg = override_config(cfg, args.set) if args.set else cfg
    m = controller("hybrid_mpc").model_of(build_plant(cfg))
    models = {f"Rd {m.settings.weights.Rd_per_V2_s:.3g}": m}
    if args.max_sensitivity is not None:
        rd = rd_for_peak(m, args.max_sensitivity)
        models[f"Rd {rd:.3g} (Ms {args.max_sensitivity:g})"] = with_rd(m, rd)
    print("| 1/(V^2 s) | Ms (at) |" + "".join(f" {f:g} Hz |" for f in FREQUENCIES_HZ))
    print("|---|---|" + "---|" * len(FREQUENCIES_HZ))
    for name, model in models.items():
        ms, at = peak(model)
        print(f"| {name} | {ms:.3g} ({at:.0f} Hz) |"
              + "".join(f" {v:.3g} |" for v in sensitivity(model, FREQUENCIES_HZ)))


if __name__ == "__main__":
    main()
