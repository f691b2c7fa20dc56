"""The HEM grid on its active set (hem/active.py): the limits' proven bounds, and the
simulator and HEM.simulate on it against the full evaluation of every kernel."""
import casadi as ca
import numpy as np
import pytest
from dataclasses import replace

from conftest import variant
from hysteresis_ocp.codegen import Accumulator
from hysteresis_ocp.hem import HEM, KernelParameters, LogNormal, Normal
from hysteresis_ocp.hem.active import limit_errors, limit_thresholds
from hysteresis_ocp.hem.kernel import kernel_update_with_slope
from hysteresis_ocp.plant import Actuator
from hysteresis_ocp.plant.actuator import OUTPUTS
from hysteresis_ocp.plant.coil import RESIDUAL_TOL

SMOOTH = KernelParameters(eta=1 / 3.3, M_R=190e3, gamma=6.06e-7, tau=7.2e-9)
SHARP = KernelParameters(eta=1 / 3.3, M_R=190e3, gamma=154.6, tau=1.15e-4)
# a ferroelectric in the absorbed convention (docs/hem.md): E and P / eps0 in V/m,
# reversible susceptibility 1000, P_R / eps0 = 3.4e10 V/m, switching width 50 kV/m and a
# threshold rate of 1e4 / s
_eta_fe, _w_fe = 1e-3, 5e4
_gamma_fe = 2 * _eta_fe / _w_fe**2
FERRO = KernelParameters(eta=_eta_fe, M_R=3.4e10, gamma=_gamma_fe,
                         tau=np.sqrt(2 * _gamma_fe * _eta_fe / np.pi) / 1e4)


@pytest.mark.parametrize("p", [SMOOTH, SHARP, FERRO, replace(SMOOTH, thermal_average=False)],
                         ids=["smooth", "sharp", "ferroelectric", "no-thermal-average"])
@pytest.mark.parametrize("eps", [1e-4, 1e-8])
def test_the_limits_are_within_their_bounds_beyond_the_thresholds(p, eps):
    """Full kernel (x', M', dM'/dH) against its limit beyond thresholds chosen for a
    tolerance large enough to be measured in double precision: within it everywhere
    sampled, and the bound not vacuous (the difference reaches a sizable part of it)."""
    dt = 5e-5
    Zf, Zs = limit_thresholds(p, dt, eps=eps, eps_slope=eps)
    x, He, Hc = ca.SX.sym("x"), ca.SX.sym("He"), ca.SX.sym("Hc")
    full = ca.Function("f", [x, He, Hc], list(kernel_update_with_slope(x, He, Hc, dt, p)))
    Hc0 = 3.0 * max(Zf, Zs) / p.a                     # room for a frozen band
    xs = np.array([0.0, 0.2, 0.5, 0.9, 1.0])
    worst = np.zeros(3)
    for kind, dz in (("up", Zs), ("down", Zs), ("frozen", Zf)):
        for t in np.linspace(0, 3, 31):
            z = dz + t                                    # distance beyond the threshold
            if kind == "up":
                He0, x_lim = Hc0 + z / p.a, np.ones_like(xs)
            elif kind == "down":
                He0, x_lim = -Hc0 - z / p.a, np.zeros_like(xs)
            else:
                He0, x_lim = Hc0 - z / p.a, xs            # z2 = -z, z1 = -(2 a Hc + z)
            X, M, dM = (np.array(v).ravel() for v in full(xs[None, :], He0, Hc0))
            M_lim = He0 / p.eta + p.M_R * (2 * x_lim - 1)
            err = np.array([np.abs(X - x_lim).max(), np.abs(M - M_lim).max() / p.M_R,
                            np.abs(dM - 1 / p.eta).max() * p.eta])
            assert np.all(err <= eps * (1 + 1e-6) + 1e-13), (kind, z, err)
            worst = np.maximum(worst, err)
    assert worst.max() >= 1e-3 * eps


def test_the_bounds_fall_with_the_threshold_and_the_thresholds_grow_with_the_step():
    for saturated in (False, True):
        e = [max(limit_errors(SMOOTH, 5e-5, Z, saturated)) for Z in (8, 10, 12, 14)]
        assert all(a > b for a, b in zip(e, e[1:]))
    Zf_short, Zs_short = limit_thresholds(SMOOTH, 1e-7)
    Zf_long, Zs_long = limit_thresholds(SMOOTH, 1.0)
    assert Zf_long > Zf_short                      # frozen needs tiny rates times dt
    assert Zs_short > Zs_long                      # saturation needs time to complete


def _drive(cfg_name, n=400, **overrides):
    cfg = variant(cfg_name, protocol={"magnetization": None}, **overrides)
    runs = {}
    for active in (True, False):
        act = Actuator(cfg, active_set=active)
        u = 1.2 * np.sin(2 * np.pi * 300 * act.dt * np.arange(n))
        runs[active] = act.simulate(u, noise=np.zeros((2, n)), keep_states=True)
    return act, runs[True], runs[False]


@pytest.mark.parametrize("cfg_name", ["oty77.yaml", "oty77-rod.yaml", "oty77-rig.yaml"])
def test_the_simulator_on_the_active_set_equals_the_full_grid(cfg_name):
    act, fast, full = _drive(cfg_name)
    for k in OUTPUTS:
        if k not in ("V_dac", "coil_residual"):
            assert np.max(np.abs(fast[k] - full[k])) <= 1e-12 * np.ptp(full[k]), k
    # the flux residual the coil solve leaves is rounding (1e-7 A/m): both converged alike
    assert np.max(np.abs(fast["coil_residual"] - full["coil_residual"])) <= RESIDUAL_TOL
    assert np.max(np.abs(fast.states - full.states), axis=1).max() <= 1e-12 * np.abs(
        full.states).max()
    # the drive exercises the limits: most kernels sit at one at the sampled fields
    hem, (Zf, Zs) = act.hem, limit_thresholds(act.hem.kernel, act.h)
    HI, Hc = np.array(hem.HI).ravel(), np.array(hem.Hc).ravel()
    He = fast["H"][:, None] + HI
    z1, z2 = -hem.kernel.a * (He + Hc), hem.kernel.a * (He - Hc)
    at_limit = (z1 >= Zs) | (z2 >= Zs) | ((z1 <= -Zf) & (z2 <= -Zf))
    assert at_limit.mean() > 0.5


def _hem_full(hem, H, dt):
    """HEM.simulate's numbers from every kernel in full (its step Function, in the VM)."""
    x0 = hem.relaxed_state(H[0])
    X, M = Accumulator(hem.step_function).run(x0, H[1:].reshape(1, -1),
                                              np.full((1, H.size - 1), dt))
    return np.concatenate([[float(hem.magnetization_function(x0, H[0]))], M.ravel()]), X[:, -1]


@pytest.mark.parametrize("p, coercive, interaction, H0, dH", [
    (SMOOTH, LogNormal(4e3, 0.6), Normal(0, 30e3), 40e3, 14e3),
    (SHARP, LogNormal(4e3, 0.6), Normal(0, 30e3), 40e3, 14e3),
    (FERRO, LogNormal(1e6, 0.3), Normal(0, 2e5), 0.0, 2e6),
], ids=["smooth", "sharp", "ferroelectric"])
def test_hem_simulate_on_the_active_set_equals_the_full_grid(p, coercive, interaction, H0, dH):
    hem = HEM(p, coercive, interaction, 12, 24)
    dt = 1e-4
    H = H0 + dH * np.sin(2 * np.pi * 50 * dt * np.arange(601))
    got = hem.simulate(H, dt)
    M, x = _hem_full(hem, H, dt)
    assert np.max(np.abs(got.M - M)) <= 1e-12 * np.ptp(M)
    assert np.max(np.abs(got.x_final - x)) <= 1e-12


def test_hem_simulate_without_a_compiler_gives_the_same_numbers(monkeypatch):
    H = 40e3 + 14e3 * np.sin(np.linspace(0, 4 * np.pi, 201))
    compiled = HEM(SMOOTH, LogNormal(4e3, 0.6), Normal(0, 30e3), 6, 12).simulate(H, 1e-4)
    monkeypatch.setenv("HOCP_NO_COMPILE", "1")
    vm = HEM(SMOOTH, LogNormal(4e3, 0.6), Normal(0, 30e3), 6, 12).simulate(H, 1e-4)
    assert np.max(np.abs(vm.M - compiled.M)) <= 1e-15 * np.ptp(compiled.M)

