"""The fit model: the plant's own equations driven by a measured coil current.

Given the coil current at the samples, the field is known (18), so the HEM, the force
(11), the structure with the sensor chain and the coil's flux balance (17) follow
without the plant's implicit coil solve. Per rig sample the model takes the plant's
``numerics.substeps`` substeps; the end of the sample is pinned to the recorded current.
Inside it, with a recorded voltage, each intermediate field solves the coil's flux
balance as in the plant; without one it is interpolated linearly (an approximation
whose size docs/fit.md measures). The state at a recording's start approximates the
magnetization protocol by a quasi-static visit of its peak field.

Outputs per sample: the displacement the probe chain reports (m, relative to the first
sample) and, where the recording has a voltage, the mean amplifier voltage the flux
balance needs minus the one applied (V), the current-voltage loop of the paper's
Figure 5.

How parameters enter. The CasADi graph takes every number of the model that a fitted
config key can change as an *input*, the "constants" c: quadrature nodes Hc and HI,
the kernel's eta, M_R, switching scale a, rate prefactor and thermal scale, the force
coefficients, the coil's turns, bias, resistance and flux gain, the structure's exact
first-order-hold matrices, its static compliance and the initial moment fractions.
c(theta) is computed from a config by the library's own builders (build_hem,
kernel_parameters, CoilModel, structure_state_space + foh_discretize); the simulation's
derivative with respect to c is CasADi's forward mode through the same kernel code the
plant uses, and dc/dtheta is a central difference of the builders (closed-form maps of a
few numbers, accurate to about 1e-9; tests compare the whole Jacobian with differences
of the simulation). The model graph is therefore built and compiled once, in chunks of
CHUNK samples, whatever the parameter values and the recordings' lengths.
"""
from __future__ import annotations

from dataclasses import astuple, dataclass

import casadi as ca
import numpy as np

from ..codegen import compile_function
from ..config.loader import ConfigError
from ..config.schema import ActuatorConfig
from ..hem.kernel import kernel_update, relaxed_fraction
from ..plant import chain
from ..plant.actuator import COIL_RESIDUAL_LIMIT
from ..plant.coil import CoilModel, CoilParameters
from ..plant.material import build_hem, kernel_parameters
from ..plant.structure import (ForceParameters, foh_discretize, foh_step, magnetostrictive_force,
                               static_state, structure_state_space)


@dataclass(frozen=True)
class KernelConstants:
    """The numbers ``hem.kernel.kernel_update`` reads from its KernelParameters, here as
    CasADi symbols (KernelParameters computes a, the rate prefactor and the thermal
    scale with math.sqrt, so it only holds plain numbers)."""

    eta: object
    M_R: object
    a: object
    rate_prefactor: object
    thermal_scale: object
    thermal_average: bool
    mode: str


class Layout:
    """Index ranges of the constants vector c for one model structure."""

    def __init__(self, n: int, nz: int):
        self.n, self.nz = n, nz
        names = [("Hc", n), ("HI", n), ("kernel", 5), ("force", 4), ("coil", 4),
                 ("Phi", nz * nz), ("G0", nz), ("G1", nz), ("z_static", nz), ("x0", n)]
        self.slices, start = {}, 0
        for name, size in names:
            self.slices[name] = slice(start, start + size)
            start += size
        self.size = start

    def __getitem__(self, name) -> slice:
        return self.slices[name]


def fit_material(cfg: ActuatorConfig):
    """The config's material with every kernel a state (the field window frozen kernels
    by their current nodes, which move when densities are fitted)."""
    grid = cfg.material.grid.model_copy(update={"field_window_A_per_m": None})
    return cfg.material.model_copy(update={"grid": grid})


def protocol_peak_field(cfg: ActuatorConfig) -> float | None:
    """Peak field of the magnetization half cycle, quasi-static (its 1 Hz is far below
    the coil's L/R corner): bias + n G V / R. None without a magnetization."""
    m = cfg.protocol.magnetization
    if m is None:
        return None
    i_peak = cfg.rig.amplifier.gain_V_per_V * abs(m.amplitude_V) / cfg.coil.resistance_ohm
    return cfg.coil.bias_field_A_per_m + np.sign(m.amplitude_V) * cfg.coil.turns_per_m * i_peak


_START = {"virgin": 0.5, "positive": 1.0, "negative": 0.0}
NEWTON_ITERATIONS = 8
CHUNK = 50              # samples per call of the compiled simulation


class FieldDrivenModel:
    """Simulation of one model structure (grid sizes, kernel mode, structure size,
    substeps, rig) with the constants c as input.

    ``simulate(c, data)`` returns (y, rV): displacement at samples 0..N relative to
    sample 0 (m) and the voltage residual of intervals 0..N-1 (V). ``jacobian(c, data, D)``
    also returns their derivatives along the columns of D (directions in c)."""

    def __init__(self, cfg: ActuatorConfig, compiled: bool = True):
        m = fit_material(cfg)
        if m.kernel == "rate_independent":
            raise ConfigError("material.kernel: rate_independent relays are not "
                              "differentiable; fit with rate_dependent (or reversible)")
        self.cfg = cfg
        self.n = m.grid.n_coercive * m.grid.n_interaction
        self.weights = build_hem(m).weights
        self.mode, self.thermal_average = m.kernel, m.thermal_average
        mech = structure_state_space(cfg).series(chain.sensor_state_space(cfg.rig))
        self.nz = mech.n
        self.C_v = mech.C
        self.m = cfg.numerics.substeps
        self.dt = 1.0 / cfg.rig.sample_rate_Hz
        self.h = self.dt / self.m
        self.layout = Layout(self.n, self.nz)
        self.compiled = compiled
        self._kernel = self._kernel_function()
        self._steps = {}
        self._functions = {}

    # --- constants ------------------------------------------------------------------
    def constants(self, cfg: ActuatorConfig, i0s) -> list[np.ndarray]:
        """The constants vector c of a config (see the module docstring), one per
        recording, whose first current samples are i0s (A). cfg must have this model's
        structure (grid sizes, kernel mode, structure model, substeps, rig).

        The fractions at a recording's start: the config's initial state settled in the
        bias field, the magnetization half cycle as a quasi-static visit of its peak
        field, then settled at the recording's first field."""
        m = fit_material(cfg)
        hem = build_hem(m)
        k = kernel_parameters(m)
        coil = CoilModel(CoilParameters.from_config(cfg), hem.kernel.eta)
        mech = structure_state_space(cfg).series(chain.sensor_state_space(cfg.rig))
        Phi, G0, G1 = foh_discretize(mech, self.h)
        z_static = static_state(mech)
        rev = k.mode == "reversible"
        kc = [k.eta, k.M_R, 1.0 if rev else k.a, 1.0 if rev else k.rate_prefactor,
              1.0 if rev else k.thermal_scale]
        Hc, HI = np.array(hem.Hc).ravel(), np.array(hem.HI).ravel()
        common = [Hc, HI, kc,
                  astuple(ForceParameters.from_config(cfg)), astuple(coil.params),
                  Phi.ravel(order="F"), G0.ravel(), G1.ravel(), z_static]
        common = np.concatenate([np.asarray(p, float).ravel() for p in common])
        x = self._settle(np.full(self.n, _START[cfg.initial_state]), coil.H_bias, HI, Hc, kc)
        peak = protocol_peak_field(cfg)
        if peak is not None:
            x = self._settle(x, peak, HI, Hc, kc)
        return [np.concatenate([common, self._settle(x, float(coil.field(i0)), HI, Hc, kc)])
                for i0 in i0s]

    def _settle(self, x, H, HI, Hc, kc, hold_s: float = 1.0) -> np.ndarray:
        """Fractions after holding field H: the relay rule, then the kernel over hold_s
        (as ``HEM.relaxed_state``, with this model's kernel function)."""
        x = np.array(relaxed_fraction(ca.DM(x), H + ca.DM(HI), ca.DM(Hc))).ravel()
        xs, _ = self._kernel.map(self.n)(x[None, :], H, HI[None, :], Hc[None, :], hold_s,
                                         ca.repmat(ca.DM(kc), 1, self.n))
        return np.array(xs).ravel()

    # --- symbols --------------------------------------------------------------------
    def _kernel_function(self) -> ca.Function:
        """One kernel over one substep, kernel constants as inputs: the library's
        ``kernel_update``, mapped over the grid."""
        x, H, HI, Hc, dt = (ca.SX.sym(s) for s in ("x", "H", "HI", "Hc", "dt"))
        kc = ca.SX.sym("kc", 5)
        kp = KernelConstants(kc[0], kc[1], kc[2], kc[3], kc[4], self.thermal_average, self.mode)
        x_new, M_new = kernel_update(x, H + HI, Hc, dt, kp)
        return ca.Function("fit_kernel", [x, H, HI, Hc, dt, kc], [x_new, M_new])

    def _parts(self, c):
        L = self.layout
        kmap = self._kernel.map(self.n)
        HI, Hc = c[L["HI"]].T, c[L["Hc"]].T
        kc = ca.repmat(c[L["kernel"]], 1, self.n)
        w = ca.DM(self.weights)

        def hem_update(x, H, dt):
            xs, Ms = kmap(x.T, ca.repmat(H, 1, self.n), HI, Hc, ca.repmat(dt, 1, self.n), kc)
            return xs.T, ca.mtimes(Ms, w)

        # the library's force law and coil with symbolic numbers
        force = ForceParameters(*(c[L["force"]][j] for j in range(4)))
        coil = CoilModel(CoilParameters(*(c[L["coil"]][j] for j in range(4))))
        Phi = ca.reshape(c[L["Phi"]], self.nz, self.nz)
        return hem_update, (lambda M: magnetostrictive_force(M, force)), coil, Phi

    def _newton_function(self) -> ca.Function:
        """(x, M, H_start, v_mean, H_guess, c) -> H: the end-of-substep field that zeroes
        the coil's flux-balance residual (the plant's implicit coil step, here by
        NEWTON_ITERATIONS plain Newton steps from the interpolated guess, which is within
        a few A/m; derivatives follow the iterations). NaN where the steps leave a
        residual above the plant's limit (``COIL_RESIDUAL_LIMIT``, A/m): compiled, the
        rootfinder cannot raise, and an unsolved field must not pass for a solved one."""
        n, h = self.n, self.h
        x, M, H0, v, Hg = (ca.MX.sym(k, n if k == "x" else 1) for k in ("x", "M", "H0", "v", "Hg"))
        c, H = ca.MX.sym("c", self.layout.size), ca.MX.sym("H")
        hem_update, _, coil, _ = self._parts(c)
        _, M_new = hem_update(x, H, h)
        r = coil.flux_residual(coil.flux(H0, M), coil.current(H0), v, h, H, M_new)
        p = ca.vertcat(x, M, H0, v, c)
        g = ca.Function("fit_flux_residual", [H, p], [r])
        rf = ca.rootfinder("fit_substep_root", "fast_newton", g,
                           {"max_iter": NEWTON_ITERATIONS, "abstol": 1e-9})
        H_root = rf(Hg, p)
        solved = ca.fabs(g(H_root, p)) <= COIL_RESIDUAL_LIMIT
        return ca.Function("fit_substep_field", [x, M, H0, v, Hg, c],
                           [ca.if_else(solved, H_root, np.nan)])

    def _step_function(self, solve: bool) -> ca.Function:
        """(s, d, c) -> (s', out) for one rig sample; s = [x; M; z],
        d = [i_k, current at each substep end, v_mean of each substep] (A, A, V),
        out = [y_meas at k+1, voltage residual].

        With ``solve`` (a voltage is recorded and there are substeps), the fields inside
        the sample come from the flux balance, as in the plant, and only the end of the
        sample is pinned to the recorded current; otherwise they are interpolated."""
        n, nz, m, h = self.n, self.nz, self.m, self.h
        L = self.layout
        s = ca.MX.sym("s", n + 1 + nz)
        d = ca.MX.sym("d", 1 + 2 * m)
        c = ca.MX.sym("c", L.size)
        hem_update, force, coil, Phi = self._parts(c)
        G0, G1 = c[L["G0"]], c[L["G1"]]
        newton = self._newton_function() if solve and m > 1 else None
        x, M, z = s[:n], s[n], s[n + 1:]
        H_prev, r = coil.field(d[0]), 0
        for j in range(1, m + 1):
            H = coil.field(d[j])
            if newton is not None and j < m:
                H = newton(x, M, H_prev, d[m + j], H, c)
            x, M_new = hem_update(x, H, h)
            z = foh_step(Phi, G0, G1, z, force(M), force(M_new))
            r += coil.flux_residual(coil.flux(H_prev, M), coil.current(H_prev), d[m + j], h,
                                    H, M_new)
            H_prev, M = H, M_new
        y = self._measured(z)
        return ca.Function("fit_step", [s, d, c],
                           [ca.vertcat(x, M, z), ca.vertcat(y, r * coil.flux_gain / self.dt)])

    def _measured(self, z):
        return chain.displacement_from_adc(ca.mtimes(ca.DM(self.C_v), z), self.cfg.rig)

    def _initial(self, c, i0):
        """State at sample 0: fractions x0 from c, M at the field of current i0 (A),
        structure at static rest."""
        hem_update, force, coil, _ = self._parts(c)
        L = self.layout
        x0 = c[L["x0"]]
        _, M0 = hem_update(x0, coil.field(i0), 0.0)
        z0 = c[L["z_static"]] * force(M0)
        return ca.vertcat(x0, M0, z0)

    def _step(self, solve: bool) -> ca.Function:
        solve = solve and self.m > 1
        if solve not in self._steps:
            self._steps[solve] = self._step_function(solve)
        return self._steps[solve]

    def _compiled(self, f: ca.Function) -> ca.Function:
        return compile_function(f) if self.compiled else f

    def _start_function(self, ndir: int) -> ca.Function:
        """(c, D, i0) -> (s0, y0[, ds0, dy0]): the state and measured displacement at
        sample 0 and their derivatives along D."""
        key = ("start", ndir)
        if key not in self._functions:
            c, i0 = ca.MX.sym("c", self.layout.size), ca.MX.sym("i0")
            D = ca.MX.sym("D", self.layout.size, max(ndir, 1))
            s0 = self._initial(c, i0)
            y0 = self._measured(s0[self.n + 1:])
            outs = [s0, y0] + ([ca.jtimes(s0, c, D), ca.jtimes(y0, c, D)] if ndir else [])
            f = ca.Function(f"fit_start_{ndir}", [c, D, i0], outs)
            self._functions[key] = self._compiled(f)
        return self._functions[key]

    def _chunk_function(self, ndir: int, solve: bool) -> ca.Function:
        """(c, D, s, ds, data[CHUNK]) -> (s', y, rV[, ds', Jy, JV]): CHUNK samples from
        state s (with derivative ds along D); one compiled Function serves recordings of
        any length."""
        key = ("chunk", ndir, solve and self.m > 1)
        if key not in self._functions:
            ns = self.n + 1 + self.nz
            c, s0 = ca.MX.sym("c", self.layout.size), ca.MX.sym("s", ns)
            D = ca.MX.sym("D", self.layout.size, max(ndir, 1))
            dS = ca.MX.sym("dS", ns, max(ndir, 1))
            data = ca.MX.sym("data", 1 + 2 * self.m, CHUNK)
            S, out = self._step(solve).mapaccum(CHUNK)(s0, data, ca.repmat(c, 1, CHUNK))
            s_end, y, rV = S[:, -1], out[0, :].T, out[1, :].T
            outs = [s_end, y, rV]
            if ndir:
                arg, dirs = ca.vertcat(c, s0), ca.vertcat(D, dS)
                outs += [ca.jtimes(e, arg, dirs) for e in (s_end, y, rV)]
            f = ca.Function(f"fit_chunk_{ndir}_{int(key[2])}", [c, D, s0, dS, data], outs)
            self._functions[key] = self._compiled(f)
        return self._functions[key]

    def _run(self, c, data, D, solve: bool):
        """y (N + 1, relative to sample 0), rV (N) and, with directions D, their
        derivatives, chunk by chunk (the last chunk padded by repeating its last sample)."""
        N = data.shape[1]
        ndir = 0 if D is None else D.shape[1]
        Dm = np.zeros((self.layout.size, 1)) if D is None else D
        start, chunk = self._start_function(ndir), self._chunk_function(ndir, solve)
        first = start(c, Dm, data[0, 0])
        s, y0 = first[0], float(first[1])
        dS = first[2] if ndir else np.zeros((s.numel(), 1))
        parts = []
        for a in range(0, N, CHUNK):
            block = data[:, a:a + CHUNK]
            n = block.shape[1]
            if n < CHUNK:
                block = np.hstack([block, np.repeat(block[:, -1:], CHUNK - n, axis=1)])
            out = chunk(c, Dm, s, dS, block)
            s = out[0]
            if ndir:
                dS = out[3]
            parts.append([np.array(o)[:n] for o in [*out[1:3], *(out[4:6] if ndir else [])]])
        y = np.concatenate([[0.0]] + [p[0].ravel() for p in parts]) - np.r_[0.0, np.full(N, y0)]
        rV = np.concatenate([p[1].ravel() for p in parts])
        if not ndir:
            return y, rV
        dy0 = np.array(first[3]).reshape(1, -1)
        Jy = np.vstack([np.zeros((1, ndir))] + [p[2] for p in parts])
        Jy[1:] -= dy0
        JV = np.vstack([p[3] for p in parts])
        return y, rV, Jy, JV

    def simulate(self, c, data, solve: bool = False):
        """(y, rV) of one recording's data matrix (see ``model_data``) with constants c."""
        return self._run(c, data, None, solve)

    def jacobian(self, c, data, D, solve: bool = False):
        """(y, rV, dy/dc D, drV/dc D)."""
        return self._run(c, data, np.asarray(D, float), solve)


def substep_currents(i: np.ndarray, m: int) -> np.ndarray:
    """Current at the end of each of m substeps of every sample interval (m x N), linear
    between the samples. (Cubic interpolation is worse: the DAC's steps put kinks in
    the current at the sample instants.)"""
    i = np.asarray(i, float)
    t = np.arange(1, m + 1)[:, None] / m
    return i[None, :-1] + t * (i[None, 1:] - i[None, :-1])


def model_data(cfg: ActuatorConfig, i: np.ndarray, v_mean: np.ndarray | None) -> np.ndarray:
    """The model's per-sample data matrix (1 + 2 m rows, N columns): i_k, the current
    at each substep end (A) and the substeps' mean amplifier voltages (V; zeros without
    a voltage: the voltage residual is then not used)."""
    m = cfg.numerics.substeps
    N = i.size - 1
    v = np.zeros((m, N)) if v_mean is None else np.asarray(v_mean, float).reshape(m, N)
    return np.vstack([i[:-1], substep_currents(i, m), v])


def substep_voltages(cfg: ActuatorConfig, V_dac=None, V_amp=None) -> np.ndarray | None:
    """Mean amplifier voltage over each substep (shape substeps x N), from the DAC
    samples through the plant's amplifier model (exact), or from amplifier-output samples
    by the trapezoidal rule on each substep (linear interpolation)."""
    m, h = cfg.numerics.substeps, 1.0 / cfg.rig.sample_rate_Hz / cfg.numerics.substeps
    if V_dac is not None:
        u = np.asarray(V_dac, float)
        v = 0.0 if V_amp is None else float(V_amp[0])
        out = np.zeros((m, u.size))
        for k in range(u.size):
            for j in range(m):
                v, out[j, k] = chain.amplifier_step(v, u[k], cfg.rig.amplifier, h)
        return out
    if V_amp is not None:
        V = np.asarray(V_amp, float)
        frac = np.arange(m + 1) / m
        Vs = V[:-1, None] + (V[1:] - V[:-1])[:, None] * frac[None, :]
        return (0.5 * (Vs[:, :-1] + Vs[:, 1:])).T
    return None
