"""Indirect reference solver: the paper's optimality system (29)-(31), discretized on the
direct solver's grid and solved by a quasi-Newton method on the field input.

Same finite-dimensional problem as ``MultipleShooting`` on the field route: the control
is the end-of-sample field H_k (A/m), k = 0..N-1; within a sample the field is straight
from the sample's start, every substep's magnetization is the HEM's, and the state
follows by ``Actuator.substep_given_current``; the DAC voltage u_k is the sample's mean
coil voltage (32) over the amplifier gain. Eliminating the direct solver's equality
constraints leaves exactly this reduced cost J(H) (27).

* Forward sweep: one step function (s_k, H_k) -> (s_k+1, u_k, y_k+1), the next state,
  the sample's DAC voltage and the tracked output, run with ``mapaccum``; the cost is
  ``TrackingProblem.cost`` of the errors and voltages, the direct solver's own.
* Backward sweep (the discrete form of (29)-(30)): with a_k = dJ/dy_k+1 and b_k = dJ/du_k
  of that cost, lam_k = dF/ds^T lam_k+1 + d(a_k y_k+1 + b_k u_k)/ds and
  g_k = dF/dH^T lam_k+1 + d(a_k y_k+1 + b_k u_k)/dH, one reverse-mode CasADi gradient of
  lam_k+1' F + a_k y_k+1 + b_k u_k per sample, run backwards with ``mapaccum``.
  ``adjoint="consistent"`` carries co-states for every state, moment fractions
  included: the exact gradient of J. ``adjoint="paper"`` drops the fractions' co-states
  (their rows of lam set to 0 at every sample): B(u) is then a static nonlinearity of
  the present field, as in (29)-(31), and the fractions' memory is invisible to the
  gradient.
* Quasi-Newton: L-BFGS-B (scipy) on the reduced cost with the adjoint gradient. Chosen
  over Broyden on the stationarity residual g(H) = 0 because J is a scalar to minimize
  (a line search on J globalizes it, Broyden's root finding has no merit function and
  stores a dense N x N matrix), and because the current bound |i| <= current_peak is a box
  on H, which L-BFGS-B projects onto exactly (the substep fields lie between sample
  fields, so the box also bounds them, as the direct solver does).
* Bounds out of reach: the DAC range and the rms current bound are not boxes on H. They
  are checked on the result; a result that violates one is marked failed with the
  violated bound in its status.
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..errors import InputError
from ..metrics import percent_rms_error
from .direct import _harmonic
from .problem import FIELD_SCALE, TrackingProblem
from .result import OCPResult

ADJOINTS = ("consistent", "paper")


class Indirect:
    """Reduced-cost solver of a field-route :class:`TrackingProblem`; ``solve()`` returns
    an OCPResult.

    ``adjoint``: "consistent" (co-states for the HEM fractions, the exact gradient) or
    "paper" (fractions' co-states dropped). ``max_iter``: L-BFGS-B iterations; ``tol``:
    L-BFGS-B converges when the largest projected gradient component of the scaled cost
    (J over J_scale, fields in units of FIELD_SCALE) is below it; this counts as
    converged only if the projected gradient has also dropped to ``rel_tol`` times its
    value at the start. A stop for any other reason (iteration limit, a line search that
    finds no decrease) is not converged. Scipy's stop on the cost's relative decrease is
    off (ftol 0): for a scaled cost below one it is an absolute test (scipy divides by
    max(|f|, 1)), and it stopped the 100 Hz case of tests/test_ocp_indirect.py at 1e-4
    of the start's gradient on one machine and not on another."""

    def __init__(self, problem: TrackingProblem, adjoint: str = "consistent",
                 max_iter: int = 5000, tol: float = 1e-9, rel_tol: float = 1e-5):
        if problem.input != "field":
            raise InputError("--method indirect: only the field input (--input field); the "
                             "paper's indirect method optimizes the field")
        if adjoint not in ADJOINTS:
            raise InputError(f"adjoint {adjoint!r}: must be one of {', '.join(ADJOINTS)}")
        t0 = time.perf_counter()
        self.problem, self.adjoint = problem, adjoint
        self.max_iter, self.tol, self.rel_tol = max_iter, tol, rel_tol
        act = self.act = problem.actuator
        self.m, self.ns = act.substeps, act.layout.size
        self._step = self._step_function()
        self._forward = self._step.mapaccum("indirect_forward", problem.N)
        self._backward = {a: self._adjoint_function(a).mapaccum(f"indirect_backward_{a}",
                                                                problem.N)
                          for a in ADJOINTS}
        self._cost = self._cost_function()
        self.J_scale = problem.cost_scale
        self.build_s = time.perf_counter() - t0

    # --- model -----------------------------------------------------------------------
    def _step_function(self) -> ca.Function:
        """(s, H) -> (s_next, u, y): one sample of the field route from plant state s with
        the end-of-sample field H (A/m): the next state, the sample's DAC voltage (V) and
        the tracked output at the sample's end (m)."""
        act, L, m = self.act, self.act.layout, self.m
        s0, H = ca.MX.sym("s", self.ns), ca.MX.sym("H")
        s = s0
        H0 = act.coil.field(s[L.i])
        v_coil = 0
        for j in range(m):
            Hj = H0 + (j + 1) / m * (H - H0)
            _, M_hem, _ = act.hem.update(s[L.x], Hj, act.h)
            s, _ = act.substep_given_current(s, Hj, M_hem)
            v_coil += s[L.v_amp] / m          # (32), this substep's share
        u = v_coil / act.cfg.rig.amplifier.gain_V_per_V
        y = ca.mtimes(ca.DM(np.atleast_2d(self.problem.C_out)), s[L.z])
        return ca.Function("indirect_step", [s0, H], [s, u, y]).expand()

    def _cost_function(self) -> ca.Function:
        """(y, u) -> (J, dJ/dy, dJ/du): the problem's cost of N tracked outputs (m) and
        DAC voltages (V), and its gradients."""
        N, p = self.problem.N, self.problem
        y, u = ca.SX.sym("y", N), ca.SX.sym("u", N)
        J = p.cost(p.tracking_errors(y), u)
        return ca.Function("indirect_cost", [y, u], [J, ca.gradient(J, y), ca.gradient(J, u)])

    def _adjoint_function(self, adjoint: str) -> ca.Function:
        """(lam_next, s, H, a, b) -> (lam, g): one sample of the backward sweep, from
        CasADi's reverse mode of lam_next' F + a y + b u; ``adjoint="paper"`` zeroes the
        rows of the moment fractions in lam."""
        s, H = ca.SX.sym("s", self.ns), ca.SX.sym("H")
        a, b, lam_next = ca.SX.sym("a"), ca.SX.sym("b"), ca.SX.sym("lam", self.ns)
        s_next, u, y = self._step(s, H)
        phi = ca.dot(lam_next, s_next) + a * y + b * u
        lam = ca.gradient(phi, s)
        if adjoint == "paper":
            keep = np.ones(self.ns)
            keep[self.act.layout.x] = 0.0
            lam = lam * ca.DM(keep)
        return ca.Function(f"indirect_adjoint_{adjoint}", [lam_next, s, H, a, b],
                           [lam, ca.gradient(phi, H)])

    # --- reduced cost ------------------------------------------------------------------
    def _sweep(self, H):
        """Forward sweep: (states at samples 0..N (ns x N+1), DAC voltages (N), cost J and
        its gradients by the tracked outputs and by the voltages)."""
        s0 = self.problem.prepared.state
        S, u, y = (np.array(v) for v in self._forward(s0, np.reshape(H, (1, -1))))
        u = u.ravel()
        J, dJ_dy, dJ_du = (np.array(v).ravel() for v in self._cost(y.ravel(), u))
        return np.hstack([s0[:, None], S]), u, float(J[0]), dJ_dy, dJ_du

    def simulate(self, H) -> tuple[np.ndarray, np.ndarray, float]:
        """(states at samples 0..N (ns x N+1), DAC voltages (N), cost J) for end-of-sample
        fields H (A/m, N values)."""
        S, u, J, _, _ = self._sweep(H)
        return S, u, J

    def cost(self, H) -> float:
        """The reduced cost J(H) (27) of end-of-sample fields H (A/m)."""
        return self.simulate(H)[2]

    def gradient(self, H, adjoint: str | None = None) -> tuple[float, np.ndarray]:
        """(J, dJ/dH) at fields H (A/m), dJ/dH in cost units per A/m, by a forward and a
        backward sweep; ``adjoint`` overrides the solver's variant."""
        S, _, J, dJ_dy, dJ_du = self._sweep(H)
        N = self.problem.N
        back = self._backward[adjoint or self.adjoint]
        rev = slice(None, None, -1)
        _, g = back(np.zeros(self.ns), S[:, :N][:, rev], np.reshape(H, (1, -1))[:, rev],
                    dJ_dy[None, rev], dJ_du[None, rev])
        return J, np.array(g).ravel()[rev]

    # --- solve -------------------------------------------------------------------------
    def field_bounds(self) -> tuple[float, float]:
        """The field (A/m) at -current_peak and +current_peak: the box on H."""
        coil, ip = self.act.coil, self.problem.current_peak
        return float(coil.field(-ip)), float(coil.field(ip))

    def initial_guess(self) -> np.ndarray:
        """End-of-sample fields (A/m): the first-harmonic inverse of the design model's
        response to a probing field sine, within the box."""
        p, act = self.problem, self.act
        w = 2 * np.pi * p.frequency_Hz
        k = np.arange(1, p.N + 1)
        H_bias = act.coil.H_bias
        di = 0.25 * p.current_peak
        S, _, _ = self.simulate(H_bias + act.coil.n * di * np.sin(w * p.dt * k))
        y = (p.C_out @ S[act.layout.z, 1:]).ravel()
        gain = _harmonic(y, w, p.dt * k) / di
        amp = min(np.max(np.abs(p.reference)) / abs(gain), 0.9 * p.current_peak)
        i = amp * np.sin(w * p.dt * (k - p.lead_in) - np.angle(gain))
        return np.clip(act.coil.field(i), *self.field_bounds())

    def solve(self, H0=None, progress=None) -> OCPResult:
        """Minimize J over the fields by L-BFGS-B from ``H0`` (A/m; default the
        first-harmonic guess). ``stats["history"]``: cost, projected gradient and time
        at the start (iteration 0) and after every iteration; ``progress(entry)`` is
        called with each of them."""
        p, act = self.problem, self.act
        H0 = self.initial_guess() if H0 is None else np.asarray(H0, float)
        lo, hi = self.field_bounds()
        last = {}

        def fun(z):
            J, g = self.gradient(z * FIELD_SCALE)
            last.update(z=z.copy(), J=J, g=g)
            return J / self.J_scale, g * FIELD_SCALE / self.J_scale

        history = []
        t0 = time.perf_counter()

        def record(z):
            J, g = (last["J"], last["g"]) if np.array_equal(z, last.get("z")) else \
                self.gradient(z * FIELD_SCALE)
            history.append({"iteration": len(history), "cost": J,
                            "projected_gradient": _projected_norm(z, g * FIELD_SCALE / self.J_scale,
                                                                  lo / FIELD_SCALE, hi / FIELD_SCALE),
                            "time_s": time.perf_counter() - t0})
            if progress:
                progress(history[-1])

        record(H0 / FIELD_SCALE)                      # iteration 0: the start
        from scipy.optimize import minimize   # imported here: only this solver needs it

        opt = minimize(fun, H0 / FIELD_SCALE, jac=True, method="L-BFGS-B", callback=record,
                       bounds=[(lo / FIELD_SCALE, hi / FIELD_SCALE)] * p.N,
                       options={"maxiter": self.max_iter, "maxfun": 4 * self.max_iter,
                                "maxcor": 30, "ftol": 0.0, "gtol": self.tol})
        solve_s = time.perf_counter() - t0
        H = opt.x * FIELD_SCALE
        S, u, J = self.simulate(H)
        _, g = self.gradient(H)
        pg = _projected_norm(opt.x, g * FIELD_SCALE / self.J_scale, lo / FIELD_SCALE,
                             hi / FIELD_SCALE)
        pg0 = history[0]["projected_gradient"]
        converged = bool(opt.success) and pg <= max(self.tol, self.rel_tol * pg0)
        i = S[act.layout.i]
        y = (p.C_out @ S[act.layout.z]).ravel() - p.y_offset
        error = percent_rms_error(y[p.tracked], p.reference)
        status = (f"{'converged' if converged else 'not converged'}: {opt.message}, "
                  f"projected gradient {pg:.2g} ({pg / pg0 if pg0 else 0:.2g} of the start's)")
        violated = self._violated_bounds(u, i)
        if violated:
            status += "; violates " + ", ".join(violated) + " (not bounds of this method)"
        replay = p.replay(u)
        judged = replay["replay_percent_rms_error"]
        return OCPResult(
            t=p.t, u=u, i=i, H=act.coil.field(i), y=y, reference=p.reference_full,
            status=status, success=bool(converged and not violated), iterations=int(opt.nit),
            cost=J, build_s=self.build_s, solve_s=solve_s, percent_rms_error=error,
            reference_achieved=judged <= act.cfg.ocp.acceptable_error_percent,
            method=f"indirect: {self.adjoint} adjoint, L-BFGS-B on the reduced cost, "
                   "field input, voltage by (32)",
            stats={"history": history, "function_evaluations": int(opt.nfev),
                   "projected_gradient": pg, "scipy_message": str(opt.message),
                   "adjoint": self.adjoint, "field_A_per_m": H},
            **replay)

    def _violated_bounds(self, u, i) -> list[str]:
        p = self.problem
        out = []
        if np.max(np.abs(u)) > p.u_max:
            out.append(f"the DAC range (|u| up to {np.max(np.abs(u)):.3g} V > {p.u_max:g} V)")
        if not p.keeps_rms_current(i, rtol=1e-9):
            rms = np.sqrt(float(p.mean_square_current(i[1:])))
            out.append(f"the rms current bound ({rms:.3g} A > "
                       f"{p.current_rms:g} A)")
        return out


def _projected_norm(z, g, lo, hi) -> float:
    """Largest component of the gradient projected on the box (L-BFGS-B's own measure)."""
    return float(np.max(np.abs(np.clip(z - g, lo, hi) - z)))


def solve(problem: TrackingProblem, adjoint: str = "consistent") -> OCPResult:
    """Build and solve a field-route tracking problem by the indirect method."""
    return Indirect(problem, adjoint).solve()
