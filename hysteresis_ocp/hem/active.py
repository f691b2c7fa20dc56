"""The kernel grid evaluated on its active set: the kernel's exact limits where it is in one.

At any field most kernels of a grid are far from both switching fields. There the
rate-dependent kernel (``kernel.py``) equals one of its limits to far below rounding:

* frozen, He deep inside the hysteresis band (z1 <= -Zf and z2 <= -Zf): x' = x;
* saturated up, He far above the switching field (z2 >= Zs): x' = 1;
* saturated down, He far below (z1 >= Zs): x' = 0;

and in each M' = He/eta + M_R (2 x' - 1) and dM'/dH = 1/eta, which is the kernel in its
"reversible" mode at that x'. Those limits replace the full kernel (three exps, four
divisions and a few hundred operations) wherever they hold; the full kernel is reached
through a CasADi conditional, so generated C really skips it (an SX ``if_else`` would
compute both sides). Both are the kernel module's expressions; nothing of the kernel is
written twice.

The thresholds Zf, Zs (in units of the erfcx argument z, a times a field distance) are
the smallest for which proven bounds on the difference (:func:`limit_errors`, thermal
averages included) are, per kernel and step, below EPS = 1e-20 in x' and in M' / M_R and
below EPS_SLOPE = 1e-16 in dM'/dH * eta. Fractions carry their difference forward
without amplification (|dx'/dx| <= 1), so after N steps of a given field history the
fractions differ by at most N EPS and M by (2 N + 1) EPS M_R. The slope only steers the
coil's Newton iteration (whose converged field is set by M), where 1e-16 is its rounding.
The tests are made in field units (H - Zs/a >= Hc - HI and so on): up to the rounding of
H + HI, a shift of Z by far less than 1e-6, a factor below 1.0001 on the bounds.
"""
from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np

from .kernel import KernelParameters, kernel_update, kernel_update_with_slope

EPS = 1e-20          # x' and M' / M_R: these carry forward
EPS_SLOPE = 1e-16    # dM'/dH * eta: only the coil's Newton steps use it, at its rounding
_SQRT_PI = math.sqrt(math.pi)
_TWO_OVER_SQRT_PI = 2 / _SQRT_PI


def limit_errors(p: KernelParameters, dt: float, Z: float, saturated: bool):
    """Upper bounds on |full kernel - its limit| beyond the threshold Z (Z >= 1), as
    (x', M' / M_R, dM'/dH * eta), for a step of dt (s).

    With g = 1/erfcx(z), c = rate_prefactor dt, s the thermal scale (0 without thermal
    averages): for z <= -Z, g <= exp(-Z^2) and g |d log erfcx/dz| <= (2 Z + 2/sqrt(pi))
    exp(-Z^2); for z >= Z (Abramowitz-Stegun 7.1.13) g >= sqrt(pi) Z, g |d log erfcx/dz|
    <= sqrt(pi) and |d log erfcx/dz| <= min(sqrt(2), 1/z). Frozen: 1 - exp(-c (g1 + g2))
    <= c (g1 + g2). Saturated: 1 - x_eq <= g1/g2 and the decay exp(-c g2) <= exp(-c
    sqrt(pi) Z), with g2 exp(-c g2) decreasing once c g2 >= 1 (callers keep c sqrt(pi) Z
    >= 1). The terms follow the chain of ``kernel._update`` term by term."""
    a, c, M_R, eta = p.a, p.rate_prefactor * dt, p.M_R, p.eta
    s = p.thermal_scale if p.thermal_average else 0.0
    g = math.exp(-Z * Z)                       # bound on the small rate's 1/erfcx
    b = (2 * Z + _TWO_OVER_SQRT_PI) * g        # ... times its log-slope
    if not saturated:
        dx = 4 * a * c * b
        return (2 * c * g, (4 * M_R * c * g + s * g) / M_R,
                eta * (dx * (2 * M_R + 2 * s * g) + s * a * b))
    G = _SQRT_PI * Z                           # lower bound on the large rate's 1/erfcx
    decay = math.exp(-c * G)
    one_minus = g / G + decay                  # bound on 1 - x' (or x')
    dx = a * (b + g / Z) / G + c * a * (b + _SQRT_PI) * decay
    dM = (2 * M_R * dx + a * s * (b + math.sqrt(2) * g)
          + c * a * (b + _SQRT_PI) * s * (g + G * decay)
          + s * a * (b + _SQRT_PI * one_minus))
    return one_minus, (2 * s * g + 2 * M_R * one_minus + s * G * decay) / M_R, eta * dM


def limit_thresholds(p: KernelParameters, dt: float, eps: float = EPS,
                     eps_slope: float = EPS_SLOPE) -> tuple[float, float]:
    """(Zf, Zs): the smallest thresholds (to 1e-9 relative) whose :func:`limit_errors`
    are <= eps (x', M' / M_R) and <= eps_slope (dM'/dH * eta) for steps of dt; inf where
    none is (a step so short that saturation never completes within it: those kernels
    are then always evaluated in full)."""
    c = p.rate_prefactor * dt

    def threshold(saturated: bool, lo: float) -> float:
        def ok(Z):
            ex, eM, ed = limit_errors(p, dt, Z, saturated)
            return max(ex, eM) <= eps and ed <= eps_slope
        hi = lo
        while not ok(hi):
            hi *= 2
            if hi > 1e150:
                return math.inf
        if hi == lo:
            return lo
        lo = hi / 2
        while hi - lo > 1e-9 * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if ok(mid) else (mid, hi)
        return hi

    return threshold(False, 1.0), threshold(True, max(1.0, 1 / (_SQRT_PI * c)))


def _limit(x_limit, He, Hc, dt, p: KernelParameters, slope: bool):
    """The kernel's limit at fraction x_limit: the reversible kernel there."""
    update = kernel_update_with_slope if slope else kernel_update
    return update(x_limit, He, Hc, dt, replace(p, mode="reversible"))


BLOCK = 16
_OUTPUTS = ("x_next", "M", "dM_dH")


def active_grid_function(p: KernelParameters, HI, Hc, slope: bool,
                         block: int = BLOCK) -> ca.Function:
    """The grid (kernels at HI, Hc, numbers) over one step on the active set:
    (x[n], H, dt, Zf, Zs) -> (x'[n], M'[1 x n], (dM'/dH)[1 x n]) per kernel (rows, to be
    weighted): each kernel's limit where it is at one, else the full kernel.

    The tests and the limits are vector operations over the grid (loops in generated
    C), written in field units: a kernel is saturated up for H - Zs/a >= Hc - HI, and so
    on. A conditional per kernel would cost a function call each, more than a limit, so
    the kernels go in blocks of ``block`` consecutive ones, and only a block with a kernel
    away from its limits calls the full kernel, for those kernels."""
    HI, Hc = (np.asarray(v, float).ravel() for v in (HI, Hc))
    n = HI.size
    nb = -(-n // block)
    # kernels in blocks by their up-switching field Hc - HI, so that those near the field
    # share blocks (on the default grid a third fewer kernels pass through blocks that
    # call the full kernel); the last block filled up with copies of the last kernel.
    # Each kernel's rows are computed alone and put back in the grid's order: the same
    # numbers as in any order
    order = np.argsort(Hc - HI, kind="stable")
    idx = order[np.minimum(np.arange(nb * block), n - 1)]
    back = np.argsort(order).tolist()
    HI_b, Hc_b = HI[idx], Hc[idx]
    update = kernel_update_with_slope if slope else kernel_update
    # the effective fields He = H + HI are formed once, for the limits and the full
    # kernels alike (fewer arguments per kernel call)
    k = {name: ca.SX.sym(name) for name in ("x", "He", "Hc", "dt")}
    full = ca.Function("hem_kernel_full", list(k.values()),
                       list(update(k["x"], k["He"], k["Hc"], k["dt"], p)))
    each = ca.Function.conditional("hem_kernel_if_active", full).map(
        "hem_block_kernels", "serial", block, [4], [])
    a, xb, Heb, Hcb, dt1 = (ca.MX.sym(name, *shape) for name, shape in (
        ("active", (1, block)), ("x", (1, block)), ("He", (1, block)), ("Hc", (1, block)),
        ("dt", (1, 1))))
    blk = ca.Function("hem_block", [a, xb, Heb, Hcb, dt1], each(a, xb, Heb, Hcb, dt1))
    blocks = ca.Function.conditional("hem_block_if_active", blk).map(
        "hem_blocks", "serial", nb, [5], [])

    x, H, dt, Zf, Zs = (ca.MX.sym(name, n if name == "x" else 1)
                        for name in ("x", "H", "dt", "Zf", "Zs"))
    xr = ca.reshape(x[idx.tolist()], 1, nb * block)
    U, D = ca.DM(Hc_b - HI_b).T, ca.DM(-Hc_b - HI_b).T       # switching fields up, down
    ds, df = Zs / p.a, Zf / p.a
    up = (H - ds) >= U
    down = (H + ds) <= D
    frozen = ((H - df) >= D) * ((H + df) <= U)
    at_limit = up + down + frozen                             # the three exclude each other
    HI_r, Hc_r = ca.DM(HI_b).T, ca.DM(Hc_b).T
    # limits at the fractions 1, 0 or x, times 0 where the kernel is active; there the
    # conditional gives the full kernel and 0 elsewhere: each sum has one term nonzero
    He = H + HI_r
    limits = _limit(up + frozen * xr, He, Hc_r, dt, p, slope)
    active = 1 - at_limit
    flags = ca.SX.sym("active", 1, block)
    some = ca.Function("hem_block_some", [flags], [ca.sum2(flags) > 0]).map(nb)(active)
    fulls = blocks(some, active, xr, He, Hc_r, dt)
    rows = [f_out + (l_out if j == 0 else at_limit * l_out)
            for j, (f_out, l_out) in enumerate(zip(fulls, limits))]
    rows = [v[:, back] for v in rows]
    rows[0] = ca.reshape(rows[0], n, 1)
    return ca.Function("hem_grid_active", [x, H, dt, Zf, Zs], rows,
                       ["x", "H", "dt", "Zf", "Zs"], list(_OUTPUTS[:len(rows)]))
