"""Experiment settings (``settings:``): a random reference revealed online, a load at the
tip, the real-time column; validated like the rest of the file."""
import json

import numpy as np
import pytest
import scipy.linalg

from conftest import variant
from helpers import assert_clean_error, experiment, hocp, table
from hysteresis_ocp import io
from hysteresis_ocp.control.references import band_limited_reference
from hysteresis_ocp.plant import build_plant

RANDOM = "{band_Hz: [50, 1000], rms_m: 3.0e-6, duration_s: 0.02, fade_in_s: 0.003, seed: 2}"
SETTINGS = f"""controllers: [pi, open_loop, hybrid, inverse_pi]
real_time: {{repeats: 2}}
settings:
  - name: online
    online: true
    cases: [{{random: {RANDOM}}}]
  - name: load
    disturbance: {{kind: step, amplitude_N: 30, start_s: 0.001}}
    cases: [{{frequency_Hz: 500}}]
"""


def settings_experiment(tmp_path, settings=SETTINGS):
    exp = experiment(tmp_path, cases="[{frequency_Hz: 500}]", extra=settings)
    exp.write_text(exp.read_text().replace("controllers: [pi, open_loop, hybrid]\n", ""))
    return exp


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    d = tmp_path_factory.mktemp("settings")
    out = d / "res"
    proc = hocp("run", str(settings_experiment(d)), "--out", str(out), "--quiet", "--jobs", "1")
    assert proc.returncode == 0, proc.stderr
    return out


def test_each_setting_has_its_tables_and_figures(swept):
    for name in ("tiny.csv", "tiny.md", "tiny_online.csv", "tiny_online.md", "tiny_load.csv",
                 "tiny_load.md", "figure9_tracking.png", "online_figure9_tracking.png",
                 "load_figure10_zoom.png", "load_figure11_currents.png"):
        assert (swept / name).exists(), name
    main, online, load = (table(swept, n) for n in ("tiny", "tiny_online", "tiny_load"))
    assert {r["run"] for r in main} == {"500Hz"} and {r["run"] for r in load} == {"load_500Hz"}
    assert all(r["status"] == "done" for r in main + online + load)
    known = {r["controller"]: r["reference_known"] for r in online}
    assert known == {"pi": "online", "open_loop": "in advance", "hybrid": "in advance",
                     "inverse_pi": "online"}
    assert "ref. in advance" in (swept / "tiny_online.md").read_text()
    assert all(r["load"] == "30 N step on the tip from 1 ms" for r in load)


def test_the_random_case_tracks_the_generated_reference(swept):
    pi = io.read_table(swept / "runs/online_random50-1000Hz-3um-20ms-seed2/pi.csv")
    r = band_limited_reference(1e-4, 0.02, (50, 1000), 3e-6, 2, 0.003)
    tracked = pi["t_s"] >= -1e-12
    np.testing.assert_allclose(pi["r_m"][tracked], r, rtol=1e-9, atol=0)   # (10 digits)


def test_the_load_moves_the_open_loop_by_the_structures_step_response(swept):
    """The open loop plays the same optimal input with and without the load (the load
    case shares the 500 Hz case's solve); the true tip displacement then differs by the
    structure's exact response to the held force from its start, whatever the material
    does (the load does not act back on it), and the sensor noise does not enter it."""
    free, loaded = (io.read_table(swept / f"runs/{c}/open_loop.csv") for c in ("500Hz", "load_500Hz"))
    np.testing.assert_array_equal(free["u_V"], loaded["u_V"])
    act = build_plant(variant(material={"grid": {"n_coercive": 2, "n_interaction": 8}},
                              protocol={"magnetization": None}, numerics={"substeps": 1}))
    ss, F = act.structure, 30.0
    t = loaded["t_s"] - 0.001
    Ainv_B = np.linalg.solve(ss.A, ss.B)
    exact = np.array([(ss.C @ (scipy.linalg.expm(ss.A * tk) @ Ainv_B - Ainv_B)).item() * F
                      if tk > -1e-12 else 0.0 for tk in t])
    np.testing.assert_allclose(loaded["y_m"] - free["y_m"], exact, rtol=0,
                               atol=1e-9 * np.max(np.abs(exact)))
    assert np.max(np.abs(exact)) > 0.05 * np.ptp(free["y_m"])
    assert np.array_equal(loaded["F_load_N"][:-1], np.where(t[:-1] >= -1e-12, F, 0.0))


def test_every_run_is_timed_against_its_period(swept):
    rows = table(swept, "tiny_load")
    for r in rows:
        assert float(r["period_us"]) == pytest.approx(100.0)
        assert 0 < float(r["compute_us"]) <= float(r["compute_p99_us"])
        assert r["real_time"] == ("yes" if float(r["compute_p99_us"]) < 100 else "no")
    unit = json.loads((swept / "runs/500Hz/unit.json").read_text())
    samples = io.read_table(swept / "runs/500Hz/inverse_pi.csv")["t_s"].size - 1
    assert unit["runs"]["inverse_pi"]["timing"]["updates"] == 2 * samples   # repeats x samples
    assert "| controller | compute_us (median) |" in (swept / "tiny.md").read_text()


@pytest.mark.parametrize("settings, fragments", [
    ("settings: [{name: a, cases: [{random: {band_Hz: [1000, 50]}}]}]\n",
     ["settings.0.cases.0.random.band_Hz", "needs 0 < low < high"]),
    ("settings: [{name: a, cases: [{random: {duration_s: 0.1, fade_in_s: 0.5}}]}]\n",
     ["fade_in_s 0.5: must be within [0, duration_s = 0.1]"]),
    ("settings: [{name: a, cases: [{frequency_Hz: 500, random: {}}]}]\n",
     ["settings.0.cases.0", "one of frequency_Hz (a sine) and random"]),
    ("settings: [{name: a, disturbance: {kind: step, amplitude_N: 1, frequency_Hz: 5}, "
     "cases: [{frequency_Hz: 500}]}]\n", ["settings.0.disturbance", "only with it"]),
    ("settings: [{name: a, disturbance: {kind: sine, amplitude_N: 1, frequency_Hz: 6000}, "
     "cases: [{frequency_Hz: 500}]}]\n", ["disturbance.frequency_Hz 6000", "Nyquist"]),
    ("settings: [{name: a, disturbance: {kind: step, amplitude_N: 1, start_s: 0.5}, "
     "cases: [{frequency_Hz: 500}]}]\n", ["disturbance.start_s 0.5", "before the reference ends"]),
    ("settings: [{name: a, disturbance: {kind: step, amplitude_N: 1, input: F_x}, "
     "cases: [{frequency_Hz: 500}]}]\n", ["disturbance.input 'F_x'", "F_load_N"]),
    ("settings: [{name: a, disturbance: {kind: step, amplitude_N: 0}, "
     "cases: [{frequency_Hz: 500}]}]\n", ["amplitude_N 0", "nonzero"]),
    ("settings: [{name: a, cases: [{frequency_Hz: 500}]}, {name: a, cases: [{frequency_Hz: 9}]}]\n",
     ["settings", "each name once"]),
    ("real_time: {repeats: 0}\n", ["real_time.repeats", "greater than or equal to 1"]),
])
def test_a_bad_setting_is_one_line_naming_it(tmp_path, settings, fragments):
    exp = settings_experiment(tmp_path, "controllers: [pi]\n" + settings)
    assert_clean_error(hocp("run", str(exp), "--out", str(tmp_path / "res")), *fragments)


def test_a_plant_without_a_disturbance_input_is_refused_a_load(tmp_path):
    import yaml
    from test_extending import hocp as toy_hocp, toy_data, toy_plant
    (tmp_path / "toy.yaml").write_text(yaml.safe_dump(toy_data()))
    exp = tmp_path / "toyload.yaml"
    exp.write_text(f"name: toyload\ndesign: {tmp_path / 'toy.yaml'}\nplant: {tmp_path / 'toy.yaml'}\n"
                   "controllers: [pi]\ncases: [{frequency_Hz: 500}]\nsettings: [{name: a, "
                   "disturbance: {kind: step, amplitude_N: 1}, cases: [{frequency_Hz: 500}]}]\n")
    assert_clean_error(toy_hocp("run", str(exp), "--out", str(tmp_path / "res"), cwd=tmp_path),
                       "disturbance", f"plant type {toy_plant.TYPE!r} has no disturbance input")
