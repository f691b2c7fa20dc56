"""hocp fit --params on a plant type without a field-driven model of its own: the piezo
stack's plant, driven by the recorded DAC command (fit.plant_model), fits back the
parameters of a stack it did not start from; its finite-difference Jacobian against a
smaller step; bad parameter names refused in one line."""
from pathlib import Path

import numpy as np
import pytest

from hysteresis_ocp.config import load_config
from hysteresis_ocp.config.loader import override_config
from hysteresis_ocp.fit import Recording, fit
from hysteresis_ocp.fit.params import with_values
from hysteresis_ocp.fit.plant_model import FD_STEP, PlantProblem, protocol_state
from hysteresis_ocp.plant import build_plant

from helpers import assert_clean_error, hocp

# a small stack: 3 x 8 kernels, a 5 ms poling without the conditioning sine
SMALL = ["material.grid.n_coercive=3", "material.grid.n_interaction=8",
         "protocol.poling.ramp_s=0.002", "protocol.poling.hold_s=0.001",
         "protocol.poling.conditioning_amplitude_V=0.0"]
# the "rig": the RC corner's output resistance and permittivity off by the packaged rig's
# tolerances (d33: the CLI test below)
TRUE = {"electrical.output_resistance_ohm": 11.0, "material.relative_permittivity": 2520.0}
NOISE_Y_M, NOISE_I_A = 10e-9, 3e-3          # the packaged rig's sensor noise, rms


def small_stack():
    return override_config(load_config("pzt-stack.yaml"), SMALL)


def recording(cfg, n=200, seed=0):
    """A multisine (700, 1900, 3100 Hz) on the DAC's grid played on cfg's stack after its
    poling, recorded with white noise on both channels."""
    t = np.arange(n) / cfg.rig.sample_rate_Hz
    V = sum(a * np.sin(2 * np.pi * f * t + ph)
            for a, f, ph in ((2.0, 700, 0.0), (1.5, 1900, 1.0), (1.0, 3100, 2.0)))
    lsb = cfg.rig.dac.range_V * 2 / 2 ** cfg.rig.dac.bits
    V = np.round(V / lsb) * lsb
    p = build_plant(cfg, compiled=False)
    sim = p.simulate(V, s0=protocol_state(p), noise=np.zeros((2, n)))
    rng = np.random.default_rng(seed)
    y = sim["y_meas"] + NOISE_Y_M * rng.standard_normal(n + 1)
    i = sim["i_meas"] + NOISE_I_A * rng.standard_normal(n + 1)
    return Recording(Path("stack.csv"), sim.t, i, y, V, None,
                     {"current": "i_meas_A", "displacement": "y_meas_m", "voltage": "V_dac_V"})


def test_stack_parameters_are_fitted_back_from_a_wrong_start():
    """Start: the design's values (5 and 10 % off); data: the perturbed stack with the
    rig's noise. Each value comes back within 1 % and within 3 standard deviations of
    the truth, the noise levels as estimated."""
    cfg = small_stack()
    problem = PlantProblem(cfg, list(TRUE), [recording(with_values(cfg, TRUE))])
    r = fit(problem, max_evaluations=30)
    assert r.success, r.status
    for name, value, sd, kind in zip(r.names, r.values, r.sd, [s.kind for s in problem.params.specs]):
        truth = TRUE[name]
        assert kind == "log"
        assert value == pytest.approx(truth, rel=1e-2), name
        assert abs(np.log(value / truth)) <= 3 * sd, (name, value, truth, sd)
    rec = r.recordings[0]
    assert rec["displacement_rms_error_m"] == pytest.approx(NOISE_Y_M, rel=0.2)
    assert rec["current_rms_error_A"] == pytest.approx(NOISE_I_A, rel=0.2)


def test_the_jacobian_agrees_with_a_ten_times_smaller_step():
    """The central difference of the plant's simulations, at FD_STEP and FD_STEP / 10,
    agree to 1e-5 of the columns' size (truncation O(step^2), the solve's residual far
    below); d33 does not reach the current (no back-action of the strain)."""
    cfg = small_stack()
    problem = PlantProblem(cfg, ["stack.d33_m_per_V", "electrical.output_resistance_ohm"],
                           [recording(cfg, n=120)])
    p = np.array([0.02, -0.03])
    (y, ri, Jy, Ji), = problem._outputs(p, jacobian=True)
    h = FD_STEP / 10
    for j in range(2):
        dp = np.zeros(2)
        dp[j] = h
        (yp, ip), = problem.simulate(p + dp)
        (ym, im), = problem.simulate(p - dp)
        for J, d in ((Jy, (yp - ym) / (2 * h)), (Ji, (ip - im) / (2 * h))):
            if J is Ji and j == 0:
                assert not J[:, j].any() and not d.any()
                continue
            assert np.abs(d).max() > 0
            assert np.abs(J[:, j] - d).max() <= 1e-5 * np.abs(d).max()


def test_cli_fits_a_stack_and_refuses_an_unknown_key_in_one_line(tmp_path):
    cfg = small_stack()
    rec = recording(with_values(cfg, {"stack.d33_m_per_V": 5.25e-10}), n=100)
    path = tmp_path / "stack.csv"
    np.savetxt(path, np.column_stack([rec.t, np.append(rec.V_dac, np.nan), rec.i, rec.y]),
               delimiter=",", header="t_s,V_dac_V,i_meas_A,y_meas_m", comments="")
    config = tmp_path / "small.yaml"
    config.write_text("extends: pzt-stack.yaml\nmaterial: {grid: {n_coercive: 3, "
                      "n_interaction: 8}}\nprotocol: {poling: {ramp_s: 0.002, hold_s: 0.001, "
                      "conditioning_amplitude_V: 0.0}}\n")
    bad = hocp("fit", str(path), "--config", str(config), "--params", "force.a1_N_per_A_m",
               "--out", str(tmp_path / "bad.yaml"))
    assert_clean_error(bad, "unknown parameter 'force.a1_N_per_A_m'", "allowed:",
                       "stack.d33_m_per_V", "electrical.output_resistance_ohm",
                       "plant type piezo_stack")
    out = tmp_path / "fitted.yaml"
    ok = hocp("fit", str(path), "--config", str(config), "--params", "stack.d33_m_per_V",
              "--out", str(out), "--quiet")
    assert ok.returncode == 0, ok.stderr
    fitted = load_config(out)
    assert fitted.type == "piezo_stack"
    assert fitted.stack.d33_m_per_V == pytest.approx(5.25e-10, rel=5e-3)
    assert (tmp_path / "fitted-report" / "fit-stack.csv").exists()


def test_the_plant_route_fits_the_magnetostrictive_actuator_too():
    """PlantProblem takes any plant type: on the magnetostrictive actuator (2 x 8 kernels,
    no magnetization), recordings of a1 +5 % and coil resistance +3 %, noise-free, fitted
    from the config's values, come back to 1e-4 (the model is the data's own plant)."""
    from helpers import SMALL
    from hysteresis_ocp.config.loader import deep_merge, validate_config

    cfg = validate_config(deep_merge(load_config("oty77.yaml").model_dump(), SMALL), "small")
    true = {"force.a1_N_per_A_m": cfg.force.a1_N_per_A_m * 1.05,
            "coil.resistance_ohm": cfg.coil.resistance_ohm * 1.03}
    rig = with_values(cfg, true)
    n = 80
    V = 1.5 * np.sin(2 * np.pi * 300 * np.arange(n) / cfg.rig.sample_rate_Hz)
    p = build_plant(rig, compiled=False, quantize=False)
    sim = p.simulate(V, s0=protocol_state(p), noise=np.zeros((2, n)))
    rec = Recording(Path("rod.csv"), sim.t, sim["i_meas"], sim["y_meas"], V, None,
                    {"current": "i_meas_A", "displacement": "y_meas_m", "voltage": "V_dac_V"})
    r = fit(PlantProblem(cfg, list(true), [rec]), max_evaluations=20)
    for name, value in zip(r.names, r.values):
        assert value == pytest.approx(true[name], rel=1e-4), name
