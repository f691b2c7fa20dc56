"""PI design on the virtual rig (Section 4.1, Figures 6-8): frequency responses and margins.

Two measurements of the plant's near-linear response, from the same CasADi model:

* linearization: the Jacobians of the plant's own sample step (DAC volts -> measured
  displacement, quantization off) at the operating point after the magnetization
  protocol, a discrete-time system evaluated on the unit circle;
* swept sine: the rig simulated with a small periodic multisine (all test frequencies at
  once, random phases, on exact FFT bins) and the response read off the FFT, the way a
  signal analyzer measures it (the paper's Figure 6), open loop or closed loop.

The loop L = D P, the closed loop T = L / (1 + L), the gain margin (1/|L| where the phase
crosses -180 deg), the phase margin (the angle between L and -1 where |L| crosses 1), the
maximum sensitivity Ms = max |S|, S = 1 / (1 + L) (the largest factor by which the loop
amplifies an output disturbance, 1/Ms the distance of L from -1), and the closed-loop
bandwidth (first frequency where |T| is 3 dB below its low-frequency value) follow.

Design rules, both with K_P/K_I kept (30 s, the paper's), so that the loop scales with K_P:

* gain margin (the paper's, made explicit): K_P such that the gain margin is 2, i.e.
  K_P = GM(K_P = 1) / 2: the resonance then sits 6 dB below 0 dB when it sets the margin;
* maximum sensitivity (Astrom and Hagglund's robustness measure): the largest K_P whose
  loop keeps max |S| <= Ms over the frequency grid (:func:`max_sensitivity_gain`).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..config.schema import PlantConfig
from ..errors import InputError
from ..plant.base import Plant, build_plant
from ..plant.protocol import prepare
from .closed_loop import ClosedLoop
from .pi import PIGains, pi_frequency_response, pi_update


@dataclass
class DiscreteLinearization:
    """s_k+1 = A s_k + B u_k, y_k+1 = Cs s_k + Du u_k (u: DAC V, y: measured m), sample dt."""

    A: np.ndarray
    B: np.ndarray
    Cs: np.ndarray
    Du: float
    dt: float

    def frequency_response(self, f_Hz) -> np.ndarray:
        """DAC volts -> measured displacement (m/V), from u_k to y_k (one-sample shift).

        Through the eigendecomposition of A (hundreds of states on fine grids: one
        decomposition instead of a solve per frequency), checked against direct solves
        at a few frequencies; direct solves if the check fails (ill-conditioned modes)."""
        f = np.atleast_1d(np.asarray(f_Hz, float))
        z = np.exp(2j * np.pi * f * self.dt)
        lam, V = np.linalg.eig(self.A)
        c, b = self.Cs @ V, np.linalg.solve(V, self.B)[:, 0]
        H = ((c[0] * b)[None, :] / (z[:, None] - lam[None, :])).sum(1)
        check = np.unique(np.linspace(0, f.size - 1, 5).astype(int))
        direct = self._direct(z[check])
        if np.max(np.abs(H[check] - direct)) > 1e-8 * np.max(np.abs(direct)):
            H = self._direct(z)
        return (H + self.Du) / z

    def _direct(self, z) -> np.ndarray:
        eye = np.eye(self.A.shape[0])
        return np.array([(self.Cs @ np.linalg.solve(zk * eye - self.A, self.B)).item() for zk in z])


def operating_point(act: Plant, settle_s: float = 0.02) -> np.ndarray:
    """Plant state after the protocol and ``settle_s`` at zero DAC volts (the rest
    point about which the near-linear responses are measured)."""
    prep = prepare(act)
    n = int(round(settle_s / act.dt))
    return act.simulate(np.zeros(n), s0=prep.state, noise=np.zeros((2, n))).state if n else prep.state


def step_jacobians(act: Plant, state: np.ndarray, u: float = 0.0) -> tuple:
    """(A, B, Cs, Du): the Jacobians of ``act``'s sample step (s_k, u_k) -> (s_k+1,
    y_meas at t_k+1) at ``state`` and the DAC voltage ``u``, numpy (noise zero)."""
    s, v = ca.MX.sym("s", act.layout.size), ca.MX.sym("u")
    s_next, out = act.step_function(s, v, ca.DM.zeros(2), ca.DM.zeros(len(act.disturbances)))
    y = out[act.outputs.index("y_meas")]
    jac = ca.Function("plant_step_jacobians", [s, v], [ca.jacobian(s_next, s), ca.jacobian(s_next, v),
                                      ca.jacobian(y, s), ca.jacobian(y, v)])
    return tuple(np.array(m) for m in jac(state, u))


def linearize(cfg: PlantConfig, state: np.ndarray | None = None) -> DiscreteLinearization:
    """Jacobians of the plant step of ``cfg`` (unquantized, uncompiled) at ``state``
    (default :func:`operating_point`) and zero DAC voltage."""
    act = build_plant(cfg, quantize=False, compiled=False)
    if state is None:
        state = operating_point(build_plant(cfg))
    A, B, Cs, Du = step_jacobians(act, state)
    # Kernels far from their switching fields keep their fractions: rows of A equal to
    # the identity's (to 1e-8: relaxation times beyond 1e4 s) with no input. Their
    # eigenvalue 1 is not controllable through the loop, so they are dropped (their
    # columns only carry constants).
    eye = np.eye(A.shape[0])
    frozen = (np.all(np.abs(A - eye) <= 1e-8, axis=1)
              & (np.abs(B[:, 0]) <= 1e-12 * np.abs(B).max()))
    keep = ~frozen
    return DiscreteLinearization(A[np.ix_(keep, keep)], B[keep], Cs[:, keep],
                                 float(Du.item()), act.dt)


@dataclass
class Margins:
    """Stability margins and closed-loop bandwidth of a loop L(f)."""

    gain_margin: float             # 1/|L| at the phase crossover (inf if none)
    phase_crossover_Hz: float
    phase_margin_deg: float        # 180 deg + arg L at the gain crossover, signed (inf if none)
    gain_crossover_Hz: float
    bandwidth_Hz: float            # first f with |T| 3 dB below |T(f[0])|
    peak_closed_loop_dB: float     # max |T| in dB
    stable: bool | None            # linearized loop's poles inside |z| = 1 (None: not checked)
    max_sensitivity: float = float("nan")       # Ms = max |1 / (1 + L)| on the grid
    max_sensitivity_Hz: float = float("nan")    # where it is

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _crossings(f, g):
    """Frequencies where g (sampled at f, log-interpolated) crosses zero, first to last."""
    out = []
    for k in np.nonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)[0]:
        a = g[k] / (g[k] - g[k + 1])
        out.append((k, float(np.exp(np.log(f[k]) + a * (np.log(f[k + 1]) - np.log(f[k]))))))
    return out


def margins(f: np.ndarray, L: np.ndarray, stable: bool | None = None) -> Margins:
    """Margins of the loop L sampled on an increasing grid f (Hz), dense enough that
    the phase unwraps (log spacing, hundreds of points to Nyquist)."""
    phase = np.unwrap(np.angle(L))
    mag = np.abs(L)
    gm, f_pc = np.inf, np.nan
    # phase crossovers: arg L = -180 deg (mod 360), found on the unwrapped phase
    for m in range(-3, 1):
        for k, fc in _crossings(f, phase - (2 * m - 1) * np.pi):
            g = 1 / np.interp(np.log(fc), np.log(f), mag)
            if g < gm:
                gm, f_pc = g, fc
    # phase margin: at each gain crossover 180 deg plus the phase of L, in (-180, 180]
    # (negative: L passes below -1, the loop is unstable there); the one nearest zero
    pm, f_gc = np.inf, np.nan
    for k, fc in _crossings(f, np.log(mag)):
        ph = np.interp(np.log(fc), np.log(f), phase)
        p = float(np.degrees((ph + np.pi + np.pi) % (2 * np.pi) - np.pi))
        if abs(p) < abs(pm):
            pm, f_gc = p, fc
    T = L / (1 + L)
    S = np.abs(1 / (1 + L))
    return Margins(float(gm), f_pc, float(pm), f_gc, bandwidth(f, T),
                   float(20 * np.log10(np.abs(T).max())), stable,
                   float(S.max()), float(f[np.argmax(S)]))


def max_sensitivity_gain(L1: np.ndarray, max_sensitivity: float) -> float:
    """The largest k such that every loop k' L1 with 0 < k' <= k keeps
    |1 / (1 + k' L1)| <= ``max_sensitivity`` at every sample of L1 (inf if none limits it).

    At one frequency |1 + k L1|^2 >= 1/Ms^2 is the quadratic
    |L1|^2 k^2 + 2 Re(L1) k + 1 - 1/Ms^2 >= 0 in k; with Ms > 1 it fails only between
    its two roots, both positive, where Re L1 < 0. So k is the smallest lower root over
    the samples: exact on the grid, no search. Raising k from 0, the closed loop's poles
    can cross the unit circle only where 1 + k L1 = 0 (|S| infinite), so a loop that is
    stable for small k stays stable up to this k."""
    if not (max_sensitivity > 1 and np.isfinite(max_sensitivity)):
        raise InputError(f"max_sensitivity {max_sensitivity:g}: must be > 1 and finite")
    L1 = np.asarray(L1, complex)
    a, b, c = np.abs(L1) ** 2, L1.real, 1 - max_sensitivity ** -2.0
    disc = b * b - a * c
    hit = (b < 0) & (disc >= 0) & (a > 0)
    if not hit.any():
        return float("inf")
    # the lower root (-b - sqrt(disc)) / a, written as c / (-b + sqrt(disc)) (no cancellation)
    return float(np.min(c / (-b[hit] + np.sqrt(disc[hit]))))


def bandwidth(f: np.ndarray, T: np.ndarray) -> float:
    """First frequency where |T| is 3 dB below its value at f[0], Hz (nan if none).

    Relative to the lowest frequency, not to 1: with K_P/K_I = 30 s the integral action
    (corner 0.005 Hz) leaves |T| near L/(1 + L) < 1 over the whole useful band."""
    below = np.nonzero(np.abs(T) < np.abs(T[0]) * 2**-0.5)[0]
    return float(f[below[0]]) if below.size else float("nan")


def closed_loop_stable(lin: DiscreteLinearization, gains: PIGains) -> bool:
    """Eigenvalues of the linearized loop (plant, integrator, measurement) inside |z| < 1."""
    A, B, Cs, Du, dt = lin.A, lin.B, lin.Cs, lin.Du, lin.dt
    n = A.shape[0]

    def step(w):             # state [s; I; y] at r = 0: the controller is pi_update's law
        s, integral, y = w[:n], w[n], w[n + 1]
        u, integral_next = pi_update(-y, integral, gains, dt)
        return np.concatenate([A @ s + B[:, 0] * u, [integral_next], [Cs[0] @ s + Du * u]])

    Acl = np.column_stack([step(e) for e in np.eye(n + 2)])    # the loop is linear
    return bool(np.max(np.abs(np.linalg.eigvals(Acl))) < 1)


def design_pi(f: np.ndarray, P: np.ndarray, dt: float, gain_margin: float = 2.0,
              integral_time_s: float = 30.0, max_sensitivity: float | None = None) -> PIGains:
    """PI gains for a plant response P(f) (m/V) on the grid f (Hz): K_P/K_I =
    ``integral_time_s`` and K_P such that the loop's gain margin is ``gain_margin`` (the
    paper's rule), or, with ``max_sensitivity`` Ms, the largest K_P whose loop keeps
    max |1 / (1 + L)| <= Ms on the grid (:func:`max_sensitivity_gain`)."""
    unit = PIGains(1.0, 1.0 / integral_time_s)
    L1 = pi_frequency_response(f, unit, dt) * P
    if max_sensitivity is not None:
        k = max_sensitivity_gain(L1, max_sensitivity)
        if not np.isfinite(k):
            raise InputError(f"max_sensitivity {max_sensitivity:g}: the loop never comes "
                             "that close to -1, so the rule sets no gain; choose them "
                             "(control.pi in the config)")
        return unit.scaled(k)
    gm = margins(f, L1).gain_margin
    if not np.isfinite(gm):
        raise InputError("gain_margin: the plant's loop never reaches -180 deg, so the "
                         "gain-margin rule sets no gain; choose them (control.pi in the config)")
    return unit.scaled(gm / gain_margin)


def frequency_grid(dt: float, f_min_Hz: float = 1.0, n: int = 1500) -> np.ndarray:
    """Log-spaced frequencies from f_min to just below the Nyquist frequency, Hz."""
    return np.geomspace(f_min_Hz, 0.4999 / dt, n)


# --- swept sine (multisine) ------------------------------------------------------------
@dataclass
class Multisine:
    """A periodic excitation: equal-amplitude sines on FFT bins of a period of n samples,
    Schroeder phases (low crest factor). ``rms`` is the total rms (V or m)."""

    n: int = 2000
    f_min_Hz: float = 10.0
    lines: int = 60
    rms: float = 0.05

    def bins(self, dt: float) -> np.ndarray:
        df = 1 / (self.n * dt)
        k = np.unique(np.round(np.geomspace(max(1, self.f_min_Hz / df), 0.48 * self.n,
                                            self.lines)).astype(int))
        return k

    def signal(self, dt: float, periods: int) -> np.ndarray:
        k = self.bins(dt)
        j = np.arange(k.size)
        phase = -np.pi * j * (j + 1) / k.size
        t = np.arange(self.n * periods)
        a = self.rms * np.sqrt(2 / k.size)
        return a * np.sum(np.cos(2 * np.pi * np.outer(k, t) / self.n + phase[:, None]), axis=0)

    def ratio(self, out: np.ndarray, inp: np.ndarray, dt: float, skip: int = 1):
        """(f, Out/In) at the excited bins from whole periods after ``skip`` of them
        (averaged spectra), with the one-period-long linear drift removed first."""
        n = self.n
        m = out.size // n
        k = self.bins(dt)
        O, In = (np.fft.rfft(_detrend(v[skip * n:m * n]).reshape(m - skip, n), axis=1).mean(0)
                 for v in (out, inp))
        return k / (n * dt), O[k] / In[k]


def _detrend(v):
    """v minus its least-squares straight line (slow creep would leak into low bins)."""
    t = np.arange(v.size)
    return v - np.polyval(np.polyfit(t, v, 1), t)


def swept_sine_open_loop(loop: ClosedLoop, excitation: Multisine = Multisine(), periods: int = 3):
    """(f, P) measured on the rig: DAC multisine -> measured displacement, m/V."""
    u = excitation.signal(loop.dt, periods)
    res = loop.run(np.zeros(u.size + 1), u_ff=u, controller="open_loop")
    return excitation.ratio(res["y_meas"][:-1], u, loop.dt)


def swept_sine_closed_loop(loop: ClosedLoop, gains: PIGains, excitation: Multisine | None = None,
                           periods: int = 3):
    """(f, T) measured on the rig under PI: reference multisine -> measured displacement."""
    excitation = excitation or Multisine(rms=1e-6)
    r = excitation.signal(loop.dt, periods)
    res = loop.run(np.append(r, r[-1]), gains=gains, controller="pi")
    return excitation.ratio(res["y_meas"][:-1], r, loop.dt)
