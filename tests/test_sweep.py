"""hocp run: experiment files, parallel sweeps that resume, failures recorded per case."""
import csv
import json
import os

import pytest

from conftest import CONFIGS
from test_cli import assert_clean_error, hocp

TINY = {"material": "{grid: {n_coercive: 2, n_interaction: 8}}",
        "protocol": "{magnetization: null}", "numerics": "{substeps: 1}"}


def experiment(tmp_path, name="tiny", cases="[{frequency_Hz: 500}, {frequency_Hz: 1000}]",
               extra=""):
    overrides = "\n".join(f"  {k}: {v}" for k, v in TINY.items())
    f = tmp_path / f"{name}.yaml"
    f.write_text(f"name: {name}\ndesign: {CONFIGS / 'oty77.yaml'}\nplant: {CONFIGS / 'oty77.yaml'}\n"
                 f"design_overrides:\n{overrides}\n  ocp: {{output: measurement}}\n"
                 f"plant_overrides:\n{overrides}\n  rig: {{noise: {{displacement_V_rms: 4.0e-4}}}}\n"
                 "controllers: [pi, open_loop, hybrid]\n"
                 "reference: {amplitude_m: 10.0e-6, periods: 1}\n"
                 f"cases: {cases}\n{extra}")
    return f


def table(folder, name="tiny"):
    return list(csv.DictReader(open(folder / f"{name}.csv")))


def test_sweep_writes_tables_and_figures_and_hybrid_beats_pi(tmp_path):
    out = tmp_path / "res"
    proc = hocp("run", str(experiment(tmp_path)), "--out", str(out), "--quiet", "--jobs", "2")
    assert proc.returncode == 0, proc.stderr
    rows = table(out)
    assert [(r["frequency_Hz"], r["controller"]) for r in rows] == [
        (f, c) for f in ("500.0", "1000.0") for c in ("pi", "open_loop", "hybrid")]
    assert all(r["status"] == "done" for r in rows)
    err = {(float(r["frequency_Hz"]), r["controller"]): float(r["percent_rms_error"]) for r in rows}
    for f in (500.0, 1000.0):       # plant = design model up to noise and quantization
        assert err[f, "hybrid"] < err[f, "pi"] / 5 and err[f, "open_loop"] < 0.5
    for name in ("tiny.md", "summary.json", "figure9_tracking.png", "figure10_zoom.png",
                 "figure11_currents.png", "runs/500Hz/pi.csv", "runs/500Hz/ocp.csv"):
        assert (out / name).exists(), name


def test_interrupted_sweep_resumes_and_same_seed_gives_same_numbers(tmp_path):
    exp = experiment(tmp_path)
    out = tmp_path / "res"
    assert hocp("run", str(exp), "--out", str(out), "--quiet").returncode == 0
    first = table(out)
    kept = (out / "runs/500Hz/unit.json").stat().st_mtime_ns
    (out / "runs/1000Hz/unit.json").write_text('{"status": "done"}')  # not a record: rerun
    again = hocp("run", str(exp), "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert "1 of 2 cases already finished" in again.stdout
    assert (out / "runs/500Hz/unit.json").stat().st_mtime_ns == kept
    assert table(out) == first                               # the rerun case: same numbers
    other = tmp_path / "other"                               # a fresh folder, same files
    assert hocp("run", str(exp), "--out", str(other), "--quiet", "--jobs", "1").returncode == 0
    assert table(other) == first


def first_unit(exp, uid):
    u = next(u for u in exp.units if u["id"] == uid)
    return {k: u[k] for k in ("id", "frequency_Hz", "periods", "amplitude_m", "values")}


def test_tables_of_a_stopped_sweep_list_the_cases_not_run(tmp_path):
    """What `hocp run` writes after an interrupt: the cases without a record are "not
    run" rows, and the finished ones keep their numbers."""
    from hysteresis_ocp.experiment import tables
    from hysteresis_ocp.experiment.sweep import Experiment
    exp_file = experiment(tmp_path)
    out = tmp_path / "res"
    assert hocp("run", str(exp_file), "--out", str(out), "--quiet").returncode == 0
    first = {(r["run"], r["controller"]): r for r in table(out)}
    (out / "runs/1000Hz/unit.json").unlink()                 # as if stopped mid-case
    exp = Experiment.load(exp_file)
    records = tables.load_records(out / "runs", exp.units)
    rows = tables.rows(records, exp.spec)
    tables.write_tables(tmp_path, "again", rows, exp.spec, records)
    again = {(r["run"], r["controller"]): r for r in table(tmp_path, "again")}
    assert again.keys() == first.keys()
    for key, row in again.items():
        if key[0] == "500Hz":
            assert row == first[key]
        else:
            assert (row["status"], row["reason"], row["percent_rms_error"]) == ("failed", "not run", "nan")
    assert "failed: not run" in (tmp_path / "again.md").read_text()
    # a record its worker returned but could not write is reported with its reason
    lost = {"1000Hz": {**first_unit(exp, "1000Hz"), "status": "failed", "runs": {},
                       "reason": "cannot write runs/1000Hz: Read-only file system"}}
    rec = tables.load_records(out / "runs", exp.units, lost)
    assert rec[1]["reason"].startswith("cannot write") and rec[0]["status"] == "done"
    # a record edited into something hocp run did not write counts as not run
    unit = next(u for u in exp.units if u["id"] == "500Hz")
    good = json.loads((out / "runs/500Hz/unit.json").read_text())
    assert tables.read_record(out / "runs/500Hz", unit) == good
    (tmp_path / "edited").mkdir()
    for edit in (lambda r: r["ocp"].__setitem__("build_s", "slow"), lambda r: r.pop("runs"),
                 lambda r: r.__setitem__("periods", 2.0), lambda r: r.__setitem__("status", "ok"),
                 lambda r: r["runs"]["pi"].__setitem__("percent_rms_error", "x"),
                 lambda r: r["ocp"].__setitem__("build_s", "1.5"),
                 lambda r: r.__setitem__("ocp", None),
                 lambda r: r["runs"]["pi"].__setitem__("reason", 3)):
        rec = json.loads(json.dumps(good))
        edit(rec)
        (tmp_path / "edited/unit.json").write_text(json.dumps(rec))
        assert tables.read_record(tmp_path / "edited", unit) is None


def test_a_failing_case_is_recorded_and_the_others_finish(tmp_path):
    exp = experiment(tmp_path, cases="[{frequency_Hz: 500}, {frequency_Hz: 500, amplitude_m: 500.0e-6}]")
    out = tmp_path / "res"
    proc = hocp("run", str(exp), "--out", str(out), "--quiet")
    assert proc.returncode == 1 and "1 of 2 cases failed" in proc.stderr
    assert "Traceback" not in proc.stderr
    rows = table(out)
    ok = [r for r in rows if r["run"] == "500Hz"]
    bad = [r for r in rows if r["run"] != "500Hz"]
    assert all(r["status"] == "done" for r in ok)
    assert {r["status"] for r in bad} == {"failed"} and all(r["reason"] for r in bad)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] == 1 and summary["failed"][0]["reason"]


def test_runs_differing_only_in_gains_or_plant_keys_share_one_solve(tmp_path):
    sweep = ("sweep:\n  design.control.pi.K_P_V_per_ppm: [0.005, 0.02]\n"
             "  plant.rig.noise.seed: [1, 2]\n")
    exp = experiment(tmp_path, cases="[{frequency_Hz: 1000}]", extra=sweep)
    out = tmp_path / "res"
    assert hocp("run", str(exp), "--out", str(out), "--quiet", "--jobs", "2").returncode == 0
    ids = [f"1000Hz_K_P_V_per_ppm={k}_seed={s}" for k in (0.005, 0.02) for s in (1, 2)]
    units = [json.loads((out / "runs" / i / "unit.json").read_text()) for i in ids]
    assert {u["ocp"]["solved_in"] for u in units} == {ids[0]}
    assert len({(out / "runs" / i / "ocp.csv").read_bytes() for i in ids}) == 1
    assert (out / "tiny.md").read_text().count("| Solve_Succeeded |") == 1
    hybrid = [u["runs"]["hybrid"]["percent_rms_error"] for u in units]
    assert len(set(hybrid)) == 4           # the gains and the noise seeds do take effect
    # the shared solve is the one an unswept file computes for the same design
    one = experiment(tmp_path, name="one", cases="[{frequency_Hz: 1000}]")
    assert hocp("run", str(one), "--out", str(tmp_path / "one"), "--quiet").returncode == 0
    assert ((tmp_path / "one/runs/1000Hz/ocp.csv").read_bytes()
            == (out / "runs" / ids[3] / "ocp.csv").read_bytes())


def test_a_failing_solve_fails_every_run_that_shares_it(tmp_path):
    exp = experiment(tmp_path, cases="[{frequency_Hz: 500, amplitude_m: 500.0e-6}]",
                     extra="sweep: {design.control.pi.K_P_V_per_ppm: [0.005, 0.02]}\n")
    out = tmp_path / "res"
    proc = hocp("run", str(exp), "--out", str(out), "--quiet")
    assert proc.returncode == 1 and "2 of 2 cases failed" in proc.stderr
    units = [json.loads(f.read_text()) for f in sorted((out / "runs").glob("*/unit.json"))]
    assert [u["status"] for u in units] == ["failed", "failed"]
    assert len({u["ocp"]["solved_in"] for u in units}) == 1
    assert all("above ocp.acceptable_error_percent" in u["ocp"]["reason"] for u in units)


def test_a_folder_of_another_experiment_is_not_touched_without_force(tmp_path):
    out = tmp_path / "res"
    one = experiment(tmp_path, cases="[{frequency_Hz: 1000}]")
    assert hocp("run", str(one), "--out", str(out), "--quiet").returncode == 0
    before = (out / "tiny.csv").read_bytes()
    two = experiment(tmp_path, cases="[{frequency_Hz: 700}]")          # edited file
    assert_clean_error(hocp("run", str(two), "--out", str(out)), "different experiment", "--force")
    assert (out / "tiny.csv").read_bytes() == before
    (out / "notes.txt").write_text("mine")                    # a user's file: never discarded
    assert_clean_error(hocp("run", str(two), "--out", str(out), "--force"), "notes.txt",
                       "never replaced")
    assert (out / "tiny.csv").read_bytes() == before and (out / "notes.txt").exists()
    (out / "notes.txt").unlink()
    assert hocp("run", str(two), "--out", str(out), "--quiet", "--force").returncode == 0
    assert [r["run"] for r in table(out)] == ["700Hz"] * 3


@pytest.mark.parametrize("extra, cases, fragments", [
    ("colour: red\n", None, ["colour", "unknown key"]),
    ("", "[{frequency_Hz: 6000}]", ["frequency_Hz 6000", "Nyquist"]),
    ("", "[]", ["cases", "at least 1"]),
    ("sweep: {ocp.weights.R_per_V2_s: [1.0]}\n", None, ["sweep", "design.<key path>"]),
    ("sweep: {design.ocp.weights.R_per_V2_s: [-1.0]}\n", None,
     ["ocp.weights.R_per_V2_s", "greater than or equal to 0"]),
    ("sweep: {design.ocp.no_such_key: [1.0]}\n", None, ["ocp.no_such_key", "unknown key"]),
    ("sweep: {design.ocp.reference.periods: [2.0]}\n", None, ["ocp.reference.periods", "no effect"]),
    ("sweep: {plant.rig.sample_rate_Hz: [20000.0]}\n", None, ["sample_rate_Hz", "equal"]),
    ("name: other\n", None, ["key 'name' given twice"]),
    ("paper: {bang_bang: {500: 1.0}}\n", None, ["paper", "'bang_bang': not a controller"]),
    ("", "[{frequency_Hz: 500, periods: 1.0e+300}]", ["cases (500Hz_1e+300p-10um): periods 1e+300",
                                                   "at most 10000000"]),
])
def test_malformed_experiment_files_give_one_line_naming_the_key(tmp_path, extra, cases, fragments):
    kw = {"extra": extra} if cases is None else {"extra": extra, "cases": cases}
    exp = experiment(tmp_path, **kw)
    assert_clean_error(hocp("run", str(exp), "--out", str(tmp_path / "res")), *fragments)
    assert not (tmp_path / "res").exists()


def test_a_long_swept_value_gets_a_short_folder_name():
    from hysteresis_ocp.experiment.sweep import _id_value
    long = "x" * 300
    assert _id_value(0.005) == "0.005" and _id_value("y" * 32) == "y" * 32
    assert len(_id_value(long)) == 32 and _id_value(long) != _id_value(long[:-1] + "z")


def test_jobs_must_be_positive(tmp_path):
    assert_clean_error(hocp("run", str(experiment(tmp_path)), "--jobs", "0",
                            "--out", str(tmp_path / "res")), "--jobs 0", ">= 1")


def test_bad_controller_and_missing_config(tmp_path):
    exp = experiment(tmp_path)
    exp.write_text(exp.read_text().replace("[pi, open_loop, hybrid]", "[pi, bang_bang]"))
    assert_clean_error(hocp("run", str(exp)), "controllers", "bang_bang")
    exp.write_text(exp.read_text().replace("[pi, bang_bang]", "[pi]")
                   .replace(str(CONFIGS / "oty77.yaml"), "missing.yaml", 1))
    assert_clean_error(hocp("run", str(exp)), "missing.yaml")
    assert_clean_error(hocp("run", str(tmp_path / "nope.yaml")), "nope.yaml", "no such")


def test_workers_get_one_blas_thread_unless_the_user_chose(monkeypatch):
    from hysteresis_ocp.cli.run import limit_blas_threads
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    limit_blas_threads()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    limit_blas_threads()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "4"


@pytest.mark.parametrize("path", sorted((CONFIGS.parent / "experiments").glob("*.yaml")),
                         ids=lambda p: p.name)
def test_shipped_experiment_files_are_valid(path):
    """Every experiment file in experiments/ validates, with every case's design and plant
    config, and names its results folder after the file."""
    from hysteresis_ocp.experiment.sweep import Experiment
    exp = Experiment.load(path)
    assert exp.units and exp.spec.name == path.stem
