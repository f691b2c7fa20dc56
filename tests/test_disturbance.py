"""The tip load (``Plant.disturbances``): it enters the structure's force balance, so its
effect on the displacement is the structure's own linear response to it, whatever the
hysteresis does (the load does not act back on the material in this model)."""
import numpy as np
import pytest
import scipy.linalg

from conftest import variant
from hysteresis_ocp.config import load_config
from hysteresis_ocp.control import ClosedLoop
from hysteresis_ocp.errors import InputError
from hysteresis_ocp.plant import build_plant
from hysteresis_ocp.plant.structure import static_compliance

QUIET = {"noise": {"displacement_V_rms": 0.0, "current_V_rms": 0.0}}


def exact_step_response(ss, F, t):
    """Tip displacement of the continuous structure, at rest at t = 0, under a constant
    force F from t = 0: C A^-1 (e^(A t) - I) B F (scipy's expm, not the plant's)."""
    Ainv_B = np.linalg.solve(ss.A, ss.B)
    return np.array([(ss.C @ (scipy.linalg.expm(ss.A * tk) @ Ainv_B - Ainv_B)).item() * F
                     for tk in t])


def load_response(cfg, F, n, u=None):
    """y with a constant tip force F from sample 0 minus y without it, same DAC input."""
    act = build_plant(cfg, quantize=False)
    u = np.zeros(n) if u is None else u
    s0 = act.initial_state()
    free = act.simulate(u, s0=s0, noise=np.zeros((2, n)))
    loaded = act.simulate(u, s0=s0, noise=np.zeros((2, n)), disturbance=np.full(n, F))
    return act, loaded["y"] - free["y"], free


@pytest.mark.parametrize("name", ["oty77.yaml", "oty77-rod.yaml", "pzt-stack.yaml"])
def test_a_constant_tip_load_moves_the_tip_by_the_structure_step_response(name):
    """On the hysteretic plant driven by a sine, the load's share of the displacement is
    the structure's exact step response at every sample (the FOH of a held force is
    exact), settling at the static compliance times the force."""
    cfg = variant(name, rig=QUIET) if name != "pzt-stack.yaml" else load_config(name)
    n, F = 400, 5.0
    act0 = build_plant(cfg, quantize=False)
    u = 0.5 * np.sin(2 * np.pi * 300 * act0.dt * np.arange(n))
    act, dy, free = load_response(cfg, F, n, u)
    assert np.ptp(free["y"]) > 1e-7                       # the material moves meanwhile
    t = act.dt * np.arange(n + 1)
    expected = exact_step_response(act.structure, F, t)
    assert np.max(np.abs(dy - expected)) <= 1e-9 * np.max(np.abs(expected))
    compliance = static_compliance(act.structure)
    assert dy[-1] == pytest.approx(compliance * F, rel=1e-6)


def test_the_load_enters_the_piezo_stacks_lumped_balance():
    """m y'' + c y' + k y = F_load: the static tip deflection is F / k of the lumped
    stack and load (k = Y A / L + k_L)."""
    cfg = load_config("pzt-stack.yaml")
    act, dy, _ = load_response(cfg, -20.0, 600)
    g, mech = cfg.geometry, cfg.mechanics
    k = mech.youngs_modulus_Pa * g.area_m2 / g.length_m + mech.load_stiffness_N_per_m
    assert dy[-1] == pytest.approx(-20.0 / k, rel=1e-6)


def test_a_zero_load_changes_no_bit_and_a_load_changes_the_closed_loop():
    cfg = variant(rig=QUIET, protocol={"magnetization": None})
    loop = ClosedLoop(build_plant(cfg))
    n = 300
    r = 20e-6 * np.sin(2 * np.pi * 200 * loop.dt * np.arange(n + 1))
    plain = loop.run(r, controller="pi")
    zero = loop.run(r, controller="pi", disturbance=np.zeros(n))
    for k in ("y", "y_meas", "u", "i"):
        assert np.array_equal(plain[k], zero[k], equal_nan=True)
    assert "F_load_N" in zero.columns() and "F_load_N" not in plain.columns()
    step = np.where(np.arange(n) >= 100, 2.0, 0.0)
    loaded = loop.run(r, controller="pi", disturbance=step)
    assert np.array_equal(loaded["y"][:101], plain["y"][:101])     # causal: none before
    assert np.max(np.abs(loaded["y"] - plain["y"])) > 0.1 * static_compliance(
        loop.act.structure) * 2.0


def test_a_disturbance_of_the_wrong_shape_is_refused():
    loop = ClosedLoop(build_plant(variant(protocol={"magnetization": None})))
    r = np.zeros(11)
    with pytest.raises(InputError, match=r"disturbance: shape \(2, 10\), needs \(1, 10\)"):
        loop.run(r, controller="pi", disturbance=np.zeros((2, 10)))
    with pytest.raises(InputError, match="disturbance: not finite at sample 3"):
        loop.run(r, controller="pi", disturbance=np.r_[np.zeros(3), np.nan, np.zeros(6)])
