"""Direct multiple shooting of the tracking problem, solved by IPOPT.

Decision variables per sample k: the DAC input u[k], the plant state s[k+1] and the
end-of-substep fields H[k, 1..m]. Constraints: s[k+1] equals the plant's substeps from
s[k] with those fields (the simulator's own equations, ``Actuator.substep_given_field``),
and each substep's flux-balance residual is zero: the implicit coil solve of the
simulator becomes a constraint instead of an inner iteration. The step is one SX
Function mapped over the horizon, so building stays fast and derivatives are exact.
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..plant.protocol import run_drive
from .problem import TrackingProblem, percent_rms_error
from .result import OCPResult

FIELD_SCALE = 1e4        # A/m: scales fields and flux residuals for IPOPT


class MultipleShooting:
    """Transcription of a :class:`TrackingProblem`; ``solve()`` returns an OCPResult."""

    def __init__(self, problem: TrackingProblem):
        self.problem = problem
        t0 = time.perf_counter()
        act = problem.actuator
        self.act, self.m, self.ns = act, act.substeps, act.layout.size
        self.step = self._step_function()
        self._guess = self._initial_guess()
        self._build()
        self.build_s = time.perf_counter() - t0

    # --- model -----------------------------------------------------------------------
    def _step_function(self) -> ca.Function:
        """(s, u, H[m]) -> (s_next, residuals[m], y_next): one sample, SX."""
        act = self.act
        s0, u, H = ca.MX.sym("s", self.ns), ca.MX.sym("u"), ca.MX.sym("H", self.m)
        s, res = s0, []
        for j in range(self.m):
            s, r = act.substep_given_field(s, u, H[j])
            res.append(r)
        f = ca.Function("ms_step", [s0, u, H], [s, ca.vertcat(*res), act.displacement(s)])
        return f.expand()

    def _initial_guess(self) -> dict:
        """Simulate the design model with a first-harmonic inverse of its own response."""
        p, act = self.problem, self.act
        r = p.reference
        w = 2 * np.pi * p.frequency_Hz
        k = np.arange(p.N)
        probe = run_drive(act, 0.5 * np.sin(w * act.dt * k), p.prepared)
        gain = _harmonic(probe["y"][1:], w, act.dt * (k + 1)) / 0.5
        amp = np.max(np.abs(r))
        u = np.clip(amp / abs(gain) * np.sin(w * act.dt * k - np.angle(gain)), -p.u_max, p.u_max)
        sim = act.simulate(u, s0=p.prepared.state, keep_states=True)
        S = sim.states
        Hk = act.coil.field(S[act.layout.i])
        frac = np.arange(1, self.m + 1) / self.m
        Hsub = Hk[:-1, None] + (Hk[1:] - Hk[:-1])[:, None] * frac[None, :]
        return {"u": u, "S": S[:, 1:], "H": Hsub.T}

    # --- NLP -------------------------------------------------------------------------
    def _build(self):
        p, act, N, ns, m = self.problem, self.act, self.problem.N, self.ns, self.m
        g = self._guess
        self.s_scale = np.maximum(np.max(np.abs(np.hstack([g["S"], p.prepared.state[:, None]])),
                                         axis=1), 1e-12)
        U = ca.MX.sym("U", 1, N)
        Sn = ca.MX.sym("S", ns, N)        # scaled states s[1..N]
        Hn = ca.MX.sym("H", m, N)         # scaled substep fields
        sc = ca.DM(self.s_scale)
        S = Sn * ca.repmat(sc, 1, N)
        S_prev = ca.horzcat(ca.DM(p.prepared.state), S[:, :-1])
        S_next, R, Y = self.step.map(N)(S_prev, U, Hn * FIELD_SCALE)
        gaps = (S - S_next) / ca.repmat(sc, 1, N)
        e = Y - ca.DM(p.reference[1:] + p.prepared.y_remnant).T
        J = 0.5 * p.dt * (p.Q * ca.sumsqr(e) + p.R * ca.sumsqr(U)) + 0.5 * p.P * e[-1] ** 2
        self.J_scale = 0.5 * p.Q * p.dt * N * max(np.max(np.abs(p.reference)), 1e-9) ** 2 or 1.0
        cons = [ca.vec(gaps), ca.vec(R / FIELD_SCALE)]
        lbg, ubg = [np.zeros(ns * N), np.zeros(m * N)], [np.zeros(ns * N), np.zeros(m * N)]
        i_row = act.layout.i
        if p.current_rms is not None:
            cons.append(ca.sumsqr(S[i_row, :]) / N)
            lbg.append([-np.inf]), ubg.append([p.current_rms ** 2])
        self.w = ca.veccat(U, Sn, Hn)
        self.nlp = {"x": self.w, "f": J / self.J_scale, "g": ca.vertcat(*cons)}
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        lbS = -np.inf * np.ones((ns, N))
        ubS = np.inf * np.ones((ns, N))
        lbS[i_row], ubS[i_row] = -p.current_peak / self.s_scale[i_row], p.current_peak / self.s_scale[i_row]
        self.lbw = np.concatenate([-p.u_max * np.ones(N), lbS.ravel("F"), -np.inf * np.ones(m * N)])
        self.ubw = np.concatenate([p.u_max * np.ones(N), ubS.ravel("F"), np.inf * np.ones(m * N)])
        self.w0 = np.concatenate([g["u"], (g["S"] / self.s_scale[:, None]).ravel("F"),
                                  (g["H"] / FIELD_SCALE).ravel("F")])
        ip = act.cfg.ocp.ipopt
        opts = {"ipopt.max_iter": ip.max_iter, "ipopt.tol": ip.tol,
                "ipopt.print_level": ip.print_level, "print_time": False,
                **{f"ipopt.{k}": v for k, v in ip.options.items()}}
        self.solver = ca.nlpsol("tracking", "ipopt", self.nlp, opts)
        self._unpack = ca.Function("unpack", [self.w], [U, S, Hn * FIELD_SCALE, Y])

    def solve(self, warm: dict | None = None) -> OCPResult:
        """Solve from the simulated initial guess, or warm from a previous result's
        ``warm`` (same horizon length)."""
        p, act = self.problem, self.act
        args = dict(x0=self.w0, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg)
        if warm:
            args.update(x0=warm["x"], lam_x0=warm["lam_x"], lam_g0=warm["lam_g"])
        t0 = time.perf_counter()
        sol = self.solver(**args)
        solve_s = time.perf_counter() - t0
        stats = self.solver.stats()
        U, S, H, Y = (np.array(v) for v in self._unpack(sol["x"]))
        s0 = p.prepared.state
        i = np.concatenate([[s0[act.layout.i]], S[act.layout.i]])
        y = np.concatenate([[p.prepared.y_remnant], Y.ravel()]) - p.prepared.y_remnant
        return OCPResult(
            t=p.t, u=U.ravel(), i=i, H=act.coil.field(i), y=y, reference=p.reference,
            status=stats["return_status"], success=bool(stats["success"]),
            iterations=int(stats["iter_count"]), cost=float(sol["f"]) * self.J_scale,
            build_s=self.build_s, solve_s=solve_s,
            percent_rms_error=percent_rms_error(y, p.reference), stats=stats,
            warm={"x": np.array(sol["x"]).ravel(), "lam_x": np.array(sol["lam_x"]).ravel(),
                  "lam_g": np.array(sol["lam_g"]).ravel()})


def _harmonic(y, w, t) -> complex:
    """Complex amplitude of the frequency-w component of y(t) (least squares, last period)."""
    keep = t >= t[-1] - 2 * np.pi / w
    A = np.column_stack([np.sin(w * t[keep]), np.cos(w * t[keep]), np.ones(keep.sum())])
    c = np.linalg.lstsq(A, y[keep], rcond=None)[0]
    return c[0] + 1j * c[1]


def solve(problem: TrackingProblem, warm: dict | None = None) -> OCPResult:
    """Build and solve a tracking problem by direct multiple shooting."""
    return MultipleShooting(problem).solve(warm)
