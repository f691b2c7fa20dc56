"""A plant type and a controller added through the interfaces alone (tests/toy_plant.py,
docs/extending.md): ``hocp solve``, ``hocp track``, ``hocp simulate`` and a sweep
(``hocp run``) run on them,
and their numbers agree with the toy's own equations."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.io import loadmat

from hysteresis_ocp import io
from hysteresis_ocp.config import load_config
from hysteresis_ocp.plant import PLANTS, build_plant

TESTS = Path(__file__).parent
sys.path.insert(0, str(TESTS))
import toy_plant  # noqa: E402  (registers the toy plant and the leaky controller)


def toy_data(**toy) -> dict:
    """A toy config: the packaged rig without its noise, no protocol, the toy's section."""
    base = load_config("oty77.yaml").model_dump()
    rig = {**base["rig"], "noise": {"displacement_V_rms": 0.0, "current_V_rms": 0.0, "seed": 0}}
    return {"type": toy_plant.TYPE, "name": "toy", "geometry": base["geometry"], "rig": rig,
            "protocol": {"magnetization": None, "subtract_remnant": True},
            "ocp": {"reference": {"amplitude_m": 5e-6, "periods": 2}}, "toy": toy}


def hocp(*args, cwd):
    """The CLI in a fresh process that finds the toy's module only by the config's type."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(TESTS), *filter(None, [os.environ.get("PYTHONPATH")])])}
    return subprocess.run([sys.executable, "-m", "hysteresis_ocp.cli.main", *args],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


@pytest.fixture(scope="module")
def toy_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("toy")
    (d / "toy.yaml").write_text(yaml.safe_dump(toy_data()))
    return d


def test_the_toy_is_a_plant_type_found_by_its_config(toy_dir):
    cfg = load_config(toy_dir / "toy.yaml")
    assert isinstance(build_plant(cfg), PLANTS[toy_plant.TYPE])


def test_toy_step_is_its_own_equations(toy_dir):
    """The compiled sample step against the toy's equations written in numpy: the drive's
    exact first-order response to the held DAC voltage, the HEM's magnetization along
    it, and the output's first-order response to M held straight per substep."""
    cfg = load_config(toy_dir / "toy.yaml")
    p = build_plant(cfg, quantize=False)
    u = 0.4 * np.sin(2 * np.pi * 150 * p.dt * np.arange(300))
    sim = p.simulate(u, keep_states=True)
    t = cfg.toy
    G, ad, ay = cfg.rig.amplifier.gain_V_per_V, np.exp(-p.h / t.drive_time_constant_s), \
        np.exp(-p.h / t.actuator_time_constant_s)
    d, y, x = 0.0, sim.states[p.layout.z, 0][0], sim.states[p.layout.x, 0]
    M = float(p.hem.magnetization_function(x, 0.0))
    for k, uk in enumerate(u):
        for _ in range(p.substeps):
            d = ad * d + (1 - ad) * G * uk
            x_new, M_new, _ = p.hem.update(x, t.field_per_drive_A_per_m_per_V * d, p.h)
            x, M_new = np.array(x_new).ravel(), float(M_new)
            y = ay * y + (1 - ay) * t.displacement_per_M_m * 0.5 * (M + M_new)
            M = M_new
        assert sim["d"][k + 1] == pytest.approx(d, rel=1e-12, abs=1e-15)
        assert sim["y"][k + 1] == pytest.approx(y, rel=1e-10, abs=1e-18)


def test_solve_track_and_sweep_on_the_toy(toy_dir):
    d = toy_dir
    solve = hocp("solve", "--config", "toy.yaml", "--freq", "200", "--out", "solve",
                 "--quiet", cwd=d)
    assert solve.returncode == 0, solve.stderr
    summary = json.loads((d / "solve" / "summary.json").read_text())
    assert summary["success"]
    control = io.read_table(d / "solve" / "control.csv")
    assert {"d_V", "H_A_per_m"} <= set(control)        # the toy's columns, by its units

    # the optimizer's prediction is what the toy's simulator gives for that input (without
    # the DAC's rounding, which the optimizer does not see)
    cfg = load_config(d / "toy.yaml")
    p = build_plant(cfg, quantize=False)
    u = control["V_dac_V"][:-1]
    replay = p.simulate(u)
    y = replay["y"] - replay["y"][0]
    scale = np.max(np.abs(control["r_m"][np.isfinite(control["r_m"])]))
    assert np.max(np.abs(y - control["y_pred_m"])) < 1e-6 * scale
    assert summary["percent_rms_error_predicted"] < 0.01
    assert "max_abs_d_V" in summary and "rms_d_V" in summary

    track = hocp("track", "--config", "toy.yaml", "--freq", "200", "--feedforward",
                 "solve/control.csv", "--controller", "leaky_hybrid", "--out", "track",
                 "--quiet", cwd=d)
    assert track.returncode == 0, track.stderr
    tr = {k: np.ravel(v) for k, v in loadmat(d / "track" / "track.mat").items()
          if not k.startswith("__")}           # doubles (the CSV keeps 10 digits)
    # the leaky law, recomputed from the errors the loop fed back: u = u_ff + K_P e + I
    gains = json.loads((d / "track" / "summary.json").read_text())["gains"]
    KP, KI, dt = gains["K_P_V_per_m"], gains["K_I_V_per_m_s"], p.dt
    integral, u_fb = 0.0, []
    for e in tr["e_m"][:-1]:
        u_fb.append(KP * e + integral)
        integral = toy_plant.LeakyPI.leak * integral + KI * dt * e
    assert np.allclose(tr["u_V"][:-1] - tr["u_ff_V"][:-1], u_fb, rtol=1e-12, atol=1e-15)
    # on the design model itself, with no noise, the perturbation feedback stays at zero
    assert np.max(np.abs(u_fb)) < 1e-3 * np.max(np.abs(tr["u_ff_V"][:-1]))

    sim = hocp("simulate", "--plant", "toy.yaml", "--freq", "200", "--periods", "1", "--out",
               "sim", "--quiet", cwd=d)
    assert sim.returncode == 0, sim.stderr
    assert {"d_V", "H_A_per_m", "y_meas_m"} <= set(io.read_table(d / "sim" / "simulate.csv"))

    (d / "sweep.yaml").write_text(yaml.safe_dump({
        "name": "toy_sweep", "design": "toy.yaml", "plant": "toy.yaml",
        "controllers": ["pi", "open_loop", "leaky_hybrid"],
        "reference": {"amplitude_m": 5e-6, "periods": 2},
        "cases": [{"frequency_Hz": 200}]}))
    run = hocp("run", "sweep.yaml", "--out", "results", "--jobs", "1", "--quiet", cwd=d)
    assert run.returncode == 0, run.stderr
    table = (d / "results" / "toy_sweep.csv").read_text().splitlines()
    record = json.loads((d / "results" / "runs" / "200Hz" / "unit.json").read_text())
    errors = {c: r["percent_rms_error"] for c, r in record["runs"].items()}
    # on the noise-free design model as plant only the DAC's and ADC's rounding is left to
    # the open loop; the feedback takes some of it out; PI alone lags the reference
    assert errors["open_loop"] < 0.05
    assert errors["leaky_hybrid"] <= errors["open_loop"] * 1.01
    assert errors["leaky_hybrid"] < 0.1 * errors["pi"]
    assert [row.split(",")[4] for row in table[1:]] == ["pi", "open_loop", "leaky_hybrid"]
    assert record["drive_column"] == "d_V"


def test_plugins_named_by_the_environment_register_before_the_cli_reads_anything(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(TESTS), *filter(None, [os.environ.get("PYTHONPATH")])])}
    run = lambda *a, **e: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "hysteresis_ocp.cli.main", *a], capture_output=True, text=True,
        cwd=tmp_path, env={**env, **e}, timeout=120)
    listed = run("track", "--help", HOCP_PLUGINS="toy_plant")
    # (argparse may wrap the help line at the name's hyphen)
    assert listed.returncode == 0 and "leaky" in listed.stdout
    assert "leaky" not in run("track", "--help").stdout
    (tmp_path / "broken_plugin.py").write_text("raise ValueError('half-written plugin')\n")
    for name in ("no_such_plugin", "broken_plugin"):
        proc = run("solve", "--freq", "100", HOCP_PLUGINS=name,
                   PYTHONPATH=f"{tmp_path}{os.pathsep}{env['PYTHONPATH']}")
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert f"HOCP_PLUGINS: cannot import '{name}'" in proc.stderr


def test_a_plant_without_disturbance_inputs_takes_none(toy_dir):
    """The toy declares no ``disturbances``: its step takes an empty d, a zero load is
    accepted and changes nothing, a nonzero one is refused in one line."""
    from hysteresis_ocp.errors import InputError
    p = build_plant(load_config(toy_dir / "toy.yaml"))
    assert p.disturbances == () and p.step_function.numel_in(3) == 0
    u = 0.3 * np.ones(20)
    np.testing.assert_array_equal(p.simulate(u, disturbance=np.zeros(20))["y"],
                                  p.simulate(u)["y"])
    with pytest.raises(InputError, match="disturbance: plant type .* has no disturbance input"):
        p.simulate(u, disturbance=np.ones(20))
