"""Macroscopic homogenized energy model (8) on a fixed quadrature grid.

``M = sum_k w_k [x_k <M+>_k + (1 - x_k) <M->_k]`` over kernels k = (Hc_j, HI_l) of the
outer-product grid of a coercive and an interaction density. The state is the vector of
positive-moment fractions x (one per kernel).

Library use, independent of any actuator::

    hem = HEM(KernelParameters(eta=1/3.3, M_R=190e3, gamma=154.6, tau=1.15e-4),
              LogNormal(median=3e3, sigma=0.5), Normal(mean=0, std=20e3), 8, 8)
    result = hem.simulate(H_samples, dt=1e-4)    # result.M, result.x_final
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import casadi as ca
import numpy as np

from ..codegen import Accumulator, compile_function
from .active import active_grid_function, limit_thresholds
from .kernel import (KernelParameters, fraction_step, kernel_update,
                     kernel_update_with_slope, local_magnetization, relaxed_fraction)


@dataclass
class HEMResult:
    """Magnetization history M (field units, one value per field sample) and the fractions
    after the last sample (x_final, one per kernel)."""

    M: np.ndarray
    x_final: np.ndarray


class HEM:
    """Homogenized energy model: kernel parameters, densities and grid sizes.

    Densities provide ``rule(n) -> (nodes, weights)``; nodes may be CasADi symbols (for
    fitting), in which case use the expression methods and build Functions with the
    symbols as inputs.
    """

    def __init__(self, kernel: KernelParameters, coercive, interaction,
                 n_coercive: int, n_interaction: int):
        self.kernel = kernel
        hc, wc = coercive.rule(n_coercive)
        hi, wi = interaction.rule(n_interaction)
        if not isinstance(hc, (ca.SX, ca.MX)) and np.min(np.asarray(hc, float)) <= 0:
            # Hc = eta (M_R - M_I) > 0: a kernel with Hc <= 0 has no hysteresis to switch
            raise ValueError(f"coercive density: quadrature nodes down to "
                             f"{np.min(np.asarray(hc, float)):.4g} (field units); coercive "
                             "fields must be > 0 (a lognormal, or a density on positive fields)")
        ones_i, ones_c = ca.DM.ones(n_interaction), ca.DM.ones(n_coercive)
        self.Hc = ca.kron(_column(hc), ones_i)
        self.HI = ca.kron(ones_c, _column(hi))
        self.weights = np.outer(wc, wi).ravel()
        self.n = n_coercive * n_interaction
        # kernels removed by restrict(): M gets frozen_weight H / eta + frozen_offset
        self.frozen_weight, self.frozen_offset = 0.0, 0.0

    def restrict(self, x, H_lo: float, H_hi: float, margin: float) -> "HEM":
        """The model reduced to the kernels that can switch while H stays in [H_lo, H_hi].

        A kernel switches up at H = Hc - HI and down at H = -Hc - HI; one with neither
        within ``margin`` of the window keeps its fraction from ``x`` (numeric grids only).
        Its magnetization is then w ((H + HI)/eta + M_R (2 x - 1)) exactly up to terms of
        order exp(-(a margin)^2) (likelihoods and thermal corrections), and is folded into
        two numbers. The reduced model's state holds only the remaining kernels."""
        Hc, HI, x = (np.array(v, float).ravel() for v in (self.Hc, self.HI, x))
        up, down = Hc - HI, -Hc - HI
        near = lambda h: (h > H_lo - margin) & (h < H_hi + margin)  # noqa: E731
        keep = near(up) | near(down)
        frozen = ~keep
        w = self.weights
        # frozen kernels: the magnetization without thermal terms, M(H) = M(0) + H / eta
        plain = replace(self.kernel, thermal_average=False)
        at_zero = local_magnetization(ca.DM(x[frozen]), ca.DM(HI[frozen]), ca.DM(Hc[frozen]), plain)
        return RestrictedHEM(self.kernel, Hc[keep], HI[keep], w[keep],
                             self.frozen_weight + float(w[frozen].sum()),
                             self.frozen_offset + float(ca.dot(ca.DM(w[frozen]), at_zero)), keep)

    def _frozen(self, H):
        """The frozen kernels' share of M at field H (see :meth:`restrict`)."""
        return self.frozen_weight * H / self.kernel.eta + self.frozen_offset

    @property
    def _frozen_slope(self) -> float:
        """d/dH of :meth:`_frozen`."""
        return self.frozen_weight / self.kernel.eta

    # --- expressions (one source for simulator, optimizer and fit) -------------------
    def step(self, x, H, dt):
        """Fractions after a step of dt (s) at field H (held at its end-of-step value)."""
        return fraction_step(x, H + self.HI, self.Hc, dt, self.kernel)

    def magnetization(self, x, H):
        """Macroscopic magnetization at field H with fractions x."""
        M_local = local_magnetization(x, H + self.HI, self.Hc, self.kernel)
        return ca.dot(ca.DM(self.weights), M_local) + self._frozen(H)

    @cached_property
    def kernel_function(self) -> ca.Function:
        """One kernel over one step: (x, H, HI, Hc, dt) -> (x', M', dM'/dH).

        M' is the kernel magnetization after the step and dM'/dH its total derivative
        (through x' too). Mapped over the grid by :meth:`update`."""
        x, H, HI, Hc, dt = (ca.SX.sym(s) for s in ("x", "H", "HI", "Hc", "dt"))
        return ca.Function("hem_kernel", [x, H, HI, Hc, dt],
                           list(kernel_update_with_slope(x, H + HI, Hc, dt, self.kernel)))

    def update(self, x, H, dt, active: bool = False):
        """(x', M', dM'/dH) for the whole grid, for numeric grids (CasADi MX or SX).

        The kernel function is mapped over the grid, so generated code loops over kernels
        instead of repeating them. With ``active`` (a numeric dt), kernels frozen or
        saturated at the field get the kernel's limit instead of the full evaluation
        (``hem.active``: the same to 1e-20 per kernel and step, thermal terms included);
        the simulator's choice. Without it every kernel is evaluated in full: smooth
        expressions for optimizers and fits."""
        n = self.n
        HI, Hc, w = ca.DM(self.HI).T, ca.DM(self.Hc).T, ca.DM(self.weights)
        if active and self.kernel.mode == "rate_dependent":
            xs, Ms, dMs = self._active_grid(slope=True)(
                x, H, dt, *limit_thresholds(self.kernel, float(dt)))
        else:
            xs, Ms, dMs = self.kernel_function.map(n)(ca.reshape(x, 1, n), ca.repmat(H, 1, n),
                                                      HI, Hc, ca.repmat(dt, 1, n))
        return (ca.reshape(xs, n, 1), ca.mtimes(Ms, w) + self._frozen(H),
                ca.mtimes(dMs, w) + self._frozen_slope)

    def _active_grid(self, slope: bool) -> ca.Function:
        """``active.active_grid_function`` of this grid, built once per HEM."""
        cache = self.__dict__.setdefault("_active_grids", {})
        if slope not in cache:
            cache[slope] = active_grid_function(self.kernel, np.array(self.HI, float),
                                                np.array(self.Hc, float), slope)
        return cache[slope]

    # --- numeric helpers ---------------------------------------------------------------
    def relaxed_state(self, H: float, x=None, hold_s: float = 1.0) -> np.ndarray:
        """Fractions after holding field H for hold_s seconds, from x (default: virgin,
        x = 1/2). The relay rule first (the sharp limit), then the kernel's own exact
        update over the hold, so the state is consistent with the kernel in use."""
        x = 0.5 * np.ones(self.n) if x is None else np.asarray(x, float)
        x = relaxed_fraction(ca.DM(x), H + self.HI, self.Hc)
        return np.array(self.step_function(x, H, hold_s)[0]).ravel()

    @cached_property
    def step_function(self) -> ca.Function:
        """hem_step(x, H, dt) -> (x', M'), with M' the magnetization after the step."""
        x, H, dt = ca.SX.sym("x", self.n), ca.SX.sym("H"), ca.SX.sym("dt")
        x_new, M_local = kernel_update(x, H + self.HI, self.Hc, dt, self.kernel)
        M_new = ca.dot(ca.DM(self.weights), M_local) + self._frozen(H)
        return ca.Function("hem_step", [x, H, dt], [x_new, M_new],
                           ["x", "H", "dt"], ["x_next", "M"])

    @cached_property
    def magnetization_function(self) -> ca.Function:
        x, H = ca.SX.sym("x", self.n), ca.SX.sym("H")
        return ca.Function("hem_M", [x, H], [self.magnetization(x, H)], ["x", "H"], ["M"])

    def simulate(self, H, dt: float, x0=None) -> HEMResult:
        """Magnetization history for field samples H (A/m) spaced dt (s) apart.

        x0 are the fractions at the first sample (default: virgin rod settled at H[0]);
        each later sample advances the fractions over dt with the field at that sample.
        Runs compiled (``codegen.compile_function``) on the active set (``hem.active``).
        """
        H = np.asarray(H, float).ravel()
        x0 = self.relaxed_state(H[0]) if x0 is None else np.asarray(x0, float).ravel()
        if x0.size != self.n:
            raise ValueError(f"x0 has {x0.size} fractions, this HEM {self.n} kernels (the "
                             "fractions of a restricted HEM are x[hem.kept])")
        M0 = float(self.magnetization_function(x0, H[0]))
        n = H.size - 1
        inputs = [H[1:], np.full(n, float(dt))]
        if self.kernel.mode == "rate_dependent":
            inputs += [np.full(n, z) for z in limit_thresholds(self.kernel, float(dt))]
        X, M = self._runner.run(x0, *(v.reshape(1, -1) for v in inputs))
        return HEMResult(np.concatenate([[M0], M.ravel()]), X[:, -1])

    @cached_property
    def _runner(self) -> Accumulator:
        """The simulation step over a field history (see ``codegen.Accumulator``):
        ``step_function`` on the active set, (x, H, dt, Zf, Zs) -> (x', M'), compiled;
        ``step_function`` itself for kernels without switching likelihoods."""
        if self.kernel.mode != "rate_dependent":
            return Accumulator(compile_function(self.step_function))
        x = ca.MX.sym("x", self.n)
        H, dt, Zf, Zs = (ca.MX.sym(s) for s in ("H", "dt", "Zf", "Zs"))
        xs, Ms = self._active_grid(slope=False)(x, H, dt, Zf, Zs)
        M = ca.mtimes(Ms, ca.DM(self.weights)) + self._frozen(H)
        step = ca.Function("hem_step_active", [x, H, dt, Zf, Zs], [xs, M],
                           ["x", "H", "dt", "Zf", "Zs"], ["x_next", "M"])
        return Accumulator(compile_function(step))


class RestrictedHEM(HEM):
    """A HEM on the kernels of another that can switch in a field window (what
    :meth:`HEM.restrict` returns): their coercive and interaction fields (field units)
    and weights, the frozen kernels' share of the magnetization (``frozen_weight`` H /
    eta + ``frozen_offset``) and the mask ``kept`` of the kernels kept from the full grid."""

    def __init__(self, kernel: KernelParameters, Hc, HI, weights, frozen_weight: float,
                 frozen_offset: float, kept: np.ndarray):
        self.kernel = kernel
        self.Hc, self.HI = ca.DM(np.asarray(Hc, float)), ca.DM(np.asarray(HI, float))
        self.weights = np.asarray(weights, float)
        self.n = int(self.weights.size)
        self.frozen_weight, self.frozen_offset = float(frozen_weight), float(frozen_offset)
        self.kept = kept


def _column(v):
    return v if isinstance(v, (ca.SX, ca.MX)) else ca.DM(np.asarray(v, float))
