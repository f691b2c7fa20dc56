"""Nonlinear least squares on the simulated output, confidence intervals from the
Jacobian, and what the data cannot separate.

Residuals per recording: displacement (model + offset - measured) at every sample and,
with a voltage, the flux-balance voltage residual of every interval, each channel
divided by its noise level. The noise levels are estimated from the fit itself: a first
solve with nominal levels, then the residual RMS of each channel of each recording, then
a second solve from there (so a channel's weight is its measured precision, and the
residual variance estimate is about 1). Solver: scipy's trust-region reflective
Gauss-Newton (``least_squares``, method 'trf') on the bounded fit coordinates of
``params``, with the exact model Jacobian.

Covariance of the coordinates: s^2 (J^T J)^-1 (pseudo-inverse by SVD), s^2 the residual
variance; 95 % intervals are +-1.96 standard deviations in the coordinates (a factor
exp(+-1.96 sd) for log parameters). Identifiability: the singular values of J with its
columns normalized (a direction with a relative singular value below 1e-3 changes the
residual by less than 0.1 % of what an equal step in a well-determined direction would,
so the data hardly see it) and the correlation matrix (|rho| > 0.95 flagged).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..config.schema import ActuatorConfig
from ..errors import InputError
from .data import Recording
from .model import FieldDrivenModel, model_data, substep_voltages
from .params import Parameters

FD_STEP = 1e-5          # central-difference step of the builders, in fit coordinates
OFFSET_SCALE = 1e-6     # displacement offsets are fitted in micrometres
WEAK = 1e-3             # relative singular value below which a direction is unidentified
STRONG_CORRELATION = 0.95
Z95 = 1.959963984540054
NOISE_FLOOR = 1e-9      # noise levels are at least this fraction of a channel's range


@dataclass
class _Rec:
    rec: Recording
    data: np.ndarray
    mask_y: np.ndarray
    mask_V: np.ndarray | None
    scale_y: float                  # peak-to-peak of the channel, m or V
    scale_V: float | None
    sigma_y: float = 0.0            # noise level the residuals are divided by
    sigma_V: float | None = None


class Problem:
    """The least-squares problem of some parameters of a start config on recordings.

    Fit vector q = (p, offsets): p the parameters' fit coordinates (0 at the start),
    then one displacement offset per recording in micrometres. The model: the
    magnetostrictive actuator's equations driven by the recorded current (``fit.model``);
    ``fit.plant_model.PlantProblem`` is the one of any plant type."""

    #: the residual channel besides the displacement: its name and unit
    second_channel = ("voltage", "V")

    def __init__(self, cfg: ActuatorConfig, names: list[str], recordings: list[Recording],
                 skip_s: float = 0.0, use_voltage: bool = True, compiled: bool = True):
        self.params = Parameters(cfg, names)
        self.cfg = cfg
        self.use_voltage = use_voltage and any(r.has_voltage for r in recordings)
        for n, s in zip(self.params.names, self.params.specs):
            if s.voltage_only and not self.use_voltage:
                raise InputError(f"params {n}: changes only the current-voltage relation, and "
                                 "no recording has a voltage column (V_dac_V or V_amp_V)")
        self.model = FieldDrivenModel(cfg, compiled=compiled)
        self.recs = []
        for r in recordings:
            v = substep_voltages(cfg, r.V_dac, r.V_amp) if (self.use_voltage and r.has_voltage) else None
            mask_y = r.t >= skip_s
            mask_V = (r.t[:-1] >= skip_s) if v is not None else None
            if mask_y.sum() < 2:
                raise InputError(f"skip_s {skip_s:g}: leaves fewer than 2 samples of {r.path}")
            scale_y = max(float(np.ptp(r.y[mask_y])), 1e-12)
            scale_V = max(float(np.ptp(v)), 1e-9) if v is not None else None
            self.recs.append(_Rec(r, model_data(cfg, r.i, v), mask_y, mask_V, scale_y, scale_V))
        self._count()

    def _count(self) -> None:
        """Nominal noise levels, the problem's sizes, and the check that it is
        overdetermined (after ``recs`` are set)."""
        for r in self.recs:                       # nominal noise: 0.1 % of each range
            r.sigma_y, r.sigma_V = 1e-3 * r.scale_y, r.scale_V and 1e-3 * r.scale_V
        self.n_p = len(self.params)
        self.n_q = self.n_p + len(self.recs)
        m = self.n_residuals
        if m <= self.n_q:
            raise InputError(f"{m} residuals for {self.n_q} unknowns ({self.n_p} parameters and "
                             "one offset per recording): give longer recordings")
        self._cache = None
        self.evaluations = 0

    @property
    def n_residuals(self) -> int:
        return sum(int(r.mask_y.sum()) + (int(r.mask_V.sum()) if r.mask_V is not None else 0)
                   for r in self.recs)

    # --- model and derivatives ----------------------------------------------------------
    def _constants(self, p):
        return self.model.constants(self.params.config(p), [r.rec.i[0] for r in self.recs])

    def _directions(self, p):
        """dc/dp per recording by central differences of the builders."""
        D = [np.zeros((self.model.layout.size, self.n_p)) for _ in self.recs]
        for j in range(self.n_p):
            dp = np.zeros(self.n_p)
            dp[j] = FD_STEP
            plus, minus = self._constants(p + dp), self._constants(p - dp)
            for k in range(len(self.recs)):
                D[k][:, j] = (plus[k] - minus[k]) / (2 * FD_STEP)
        return D

    def _outputs(self, p, jacobian: bool):
        """Per recording (y_model, rV) and, with jacobian, their derivatives by p."""
        cs = self._constants(p)
        Ds = self._directions(p) if jacobian else None
        out = []
        for k, (r, c) in enumerate(zip(self.recs, cs)):
            if jacobian:
                out.append(self.model.jacobian(c, r.data, Ds[k], r.mask_V is not None))
            else:
                out.append(self.model.simulate(c, r.data, r.mask_V is not None))
        return out

    def evaluate(self, q, jacobian: bool = True):
        """Unweighted model outputs per recording: list of (y_model + offset, rV) and, with
        jacobian, their derivatives by q."""
        q = np.asarray(q, float)
        out = []
        for k, o in enumerate(self._outputs(q[:self.n_p], jacobian)):
            off = q[self.n_p + k] * OFFSET_SCALE
            if jacobian:
                y, rV, Jy, JV = o
                Jy_q = np.zeros((y.size, self.n_q))
                Jy_q[:, :self.n_p] = Jy
                Jy_q[:, self.n_p + k] = OFFSET_SCALE
                JV_q = np.zeros((rV.size, self.n_q))
                JV_q[:, :self.n_p] = JV
                out.append((y + off, rV, Jy_q, JV_q))
            else:
                y, rV = o
                out.append((y + off, rV))
        self.evaluations += 1
        return out

    def residuals(self, q) -> np.ndarray:
        """Residual vector weighted by the channels' noise levels."""
        res = []
        for r, (y, rV) in zip(self.recs, self.evaluate(q, jacobian=False)):
            res.append((y - r.rec.y)[r.mask_y] / r.sigma_y)
            if r.mask_V is not None:
                res.append(rV[r.mask_V] / r.sigma_V)
        return np.concatenate(res)

    def weighted(self, q):
        """(residual vector, Jacobian), weighted by the channels' noise levels."""
        key = tuple(np.asarray(q, float))
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1], self._cache[2]
        res, jac = [], []
        for r, (y, rV, Jy, JV) in zip(self.recs, self.evaluate(q)):
            res.append((y - r.rec.y)[r.mask_y] / r.sigma_y)
            jac.append(Jy[r.mask_y] / r.sigma_y)
            if r.mask_V is not None:
                res.append(rV[r.mask_V] / r.sigma_V)
                jac.append(JV[r.mask_V] / r.sigma_V)
        e, J = np.concatenate(res), np.vstack(jac)
        self._cache = (key, e, J)
        return e, J

    def reestimate_noise(self, q):
        """Each channel's noise level from its residual RMS at q (at least NOISE_FLOOR of
        its range, so that an exactly fitted channel does not swamp the others)."""
        for r, (y, rV) in zip(self.recs, self.evaluate(q, jacobian=False)):
            r.sigma_y = max(_rms((y - r.rec.y)[r.mask_y]), NOISE_FLOOR * r.scale_y)
            if r.mask_V is not None:
                r.sigma_V = max(_rms(rV[r.mask_V]), NOISE_FLOOR * r.scale_V)
        self._cache = None

    def start(self) -> np.ndarray:
        """q at the start config, with each offset the mean misfit of the displacement."""
        q = np.zeros(self.n_q)
        outputs = self.evaluate(q, jacobian=False)
        for r, (y, rV) in zip(self.recs, outputs):
            used = [y[r.mask_y]] + ([rV[r.mask_V]] if r.mask_V is not None else [])
            if not all(np.all(np.isfinite(a)) for a in used):
                raise InputError(f"{r.rec.name}: the start config's model is not finite on this "
                                 "recording (the coil's flux balance left unsolved, or a "
                                 "parameter that makes the model singular)")
        for k, (r, (y, _)) in enumerate(zip(self.recs, outputs)):
            q[self.n_p + k] = np.mean((r.rec.y - y)[r.mask_y]) / OFFSET_SCALE
        return q


@dataclass
class FitResult:
    """What ``fit`` found; values in SI, coordinates as in ``params``."""

    names: list[str]
    start: list[float]
    values: list[float]
    coordinates: np.ndarray
    sd: np.ndarray                      # standard deviations of the coordinates
    ci95: list[tuple[float, float]]     # 95 % intervals of the values
    correlation: np.ndarray
    singular_values: np.ndarray         # relative, of the column-normalized Jacobian
    weak_directions: list[dict]
    strong_pairs: list[tuple[str, str, float]]
    recordings: list[dict]
    residual_variance: float
    n_residuals: int
    evaluations: int
    status: str
    success: bool
    seconds: float
    config: ActuatorConfig = field(repr=False, default=None)
    q: np.ndarray = field(repr=False, default=None)


def fit(problem: Problem, max_evaluations: int = 60, progress=None,
        evaluated=None) -> FitResult:
    """Solve, re-estimate the channels' noise, solve again; then the statistics.

    ``progress(stage, sol)`` after each of the two solves; ``evaluated(stage, cost)``
    after every evaluation of the residuals (for a progress display), cost half their
    sum of squares."""
    t0 = time.perf_counter()
    lo, hi = problem.params.bounds
    big = np.full(len(problem.recs), np.inf)
    bounds = (np.concatenate([lo, -big]), np.concatenate([hi, big]))
    q = problem.start()
    sol = None
    for stage in ("nominal noise", "estimated noise"):
        from scipy.optimize import least_squares   # imported here: only fits need it

        def residuals(q, stage=stage):
            r = problem.residuals(q)
            if evaluated:
                evaluated(stage, 0.5 * float(r @ r))
            return r

        sol = least_squares(residuals, q,
                            jac=lambda q: problem.weighted(q)[1], bounds=bounds,
                            method="trf", x_scale=1.0, xtol=1e-9, ftol=1e-12, gtol=1e-10, max_nfev=max_evaluations)
        q = sol.x
        if progress:
            progress(stage, sol)
        problem.reestimate_noise(q)
    return statistics(problem, q, sol.message, bool(sol.success), time.perf_counter() - t0)


def statistics(problem: Problem, q, status: str = "", success: bool = True,
               seconds: float = 0.0) -> FitResult:
    """Values, intervals, correlations and weak directions at q (normally the solution)."""
    P = problem.params
    e, J = problem.weighted(q)
    m, n = J.shape
    s2 = float(e @ e) / (m - n)
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    keep = S > S[0] * 1e-12
    cov = (Vt[keep].T / S[keep] ** 2) @ Vt[keep] * s2
    sd = np.sqrt(np.diag(cov))
    # directions the data cannot see get no finite interval
    null = Vt[~keep]
    if null.size:
        sd = np.where(np.any(np.abs(null) > 1e-6, axis=0), np.inf, sd)
    d = np.where(np.isfinite(sd) & (sd > 0), sd, np.nan)
    corr = cov / np.outer(d, d)
    norms = np.linalg.norm(J, axis=0)
    Jn = J / np.where(norms > 0, norms, 1.0)
    _, Sn, Vn = np.linalg.svd(Jn, full_matrices=False)
    rel = Sn / Sn[0] if Sn[0] > 0 else Sn
    labels = P.names + [f"offset[{r.rec.name}]" for r in problem.recs]
    weak = []
    for s, vn in zip(rel, Vn):
        if s < WEAK:
            v = vn / np.where(norms > 0, norms, 1.0)       # back to fit coordinates
            v = v / np.linalg.norm(v)
            comps = [(labels[j], float(v[j])) for j in np.argsort(-np.abs(v)) if abs(v[j]) > 0.1]
            weak.append({"relative_singular_value": float(s), "direction": comps})
    strong = [(labels[a], labels[b], float(corr[a, b]))
              for a in range(len(P)) for b in range(a + 1, len(P))
              if abs(corr[a, b]) > STRONG_CORRELATION]
    values = [P.value(j, q[j]) for j in range(len(P))]
    ci = []
    for j in range(len(P)):
        w = Z95 * sd[j]
        interval = None
        if math.isfinite(w):
            try:
                interval = (P.value(j, q[j] - w), P.value(j, q[j] + w))
            except OverflowError:       # beyond floating point (exp of a log coordinate)
                pass
        ci.append(interval or (-math.inf if P.specs[j].kind == "lin" else 0.0, math.inf))
    recs = []
    for r, (y, rV) in zip(problem.recs, problem.evaluate(q, jacobian=False)):
        ey = (y - r.rec.y)[r.mask_y]
        info = {"file": str(r.rec.path), "samples": int(r.mask_y.sum()),
                "columns": r.rec.columns,
                "displacement_pp_m": float(np.ptp(r.rec.y[r.mask_y])),
                "displacement_rms_error_m": _rms(ey),
                "displacement_rms_error_percent_pp": 100 * _rms(ey) / float(np.ptp(r.rec.y[r.mask_y])),
                "offset_m": float(q[len(P) + len(recs)] * OFFSET_SCALE)}
        if r.mask_V is not None:
            name, unit = problem.second_channel
            info[f"{name}_rms_error_{unit}"] = _rms(rV[r.mask_V])
        recs.append(info)
    return FitResult(P.names, P.start, values, q[:len(P)], sd[:len(P)], ci,
                     corr[:len(P), :len(P)], rel, weak, strong, recs, s2, m,
                     problem.evaluations, status, success, seconds,
                     P.config(q[:len(P)], "<fitted>"), q)


def _rms(v) -> float:
    v = np.asarray(v, float)
    return float(np.sqrt(np.mean(v * v))) if v.size else float("nan")
