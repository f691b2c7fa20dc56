"""hocp fit: the model Jacobian against differences, recovery of known parameters (exact
without noise, within the intervals with noise), the identifiability report, clean
errors for unusable data, and a fitted config that every command can load.

Small grid (4 x 8), short recordings, the default two substeps (with a voltage the fit
model solves the field inside each sample from the flux balance, as the plant does, and
is the plant given the current; without one it interpolates)."""
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIGS, variant
from hysteresis_ocp.config import load_config
from hysteresis_ocp.errors import InputError
from hysteresis_ocp.fit import Parameters, Problem, Recording, fit, read_recording
from hysteresis_ocp.fit.estimate import statistics
from hysteresis_ocp.fit.report import report_text
from hysteresis_ocp.plant import Actuator
from hysteresis_ocp.plant.protocol import run_drive
from helpers import assert_clean_error, hocp

QUICK = {"material": {"grid": {"n_coercive": 4, "n_interaction": 8}}}
SMOOTH = ["force.a1_N_per_A_m", "material.coercive.median_A_per_m",
          "structure.lumped.damping_N_s_per_m"]
DRIVES = [(300, 1.113, 3), (500, 1.767, 3)]        # Hz, DAC V (60 um loops), periods


def quick(**sections):
    merged = {**QUICK, **sections}
    merged["material"] = {**QUICK["material"], **sections.get("material", {})}
    return variant(**merged)


def recordings(cfg, drives=DRIVES):
    """Plant runs after the protocol, as hocp simulate records them."""
    act = Actuator(cfg)
    out = []
    for f, amp, periods in drives:
        n = int(round(periods * cfg.rig.sample_rate_Hz / f))
        res = run_drive(act, amp * np.sin(2 * np.pi * f * act.dt * np.arange(n)))
        out.append(Recording(Path(f"{f}Hz.csv"), res.t, res["i_meas"], res["y_meas"],
                             res["V_dac"][:-1], res["V_amp"], {}))
    return out


def perturbed(cfg, names, factors):
    P = Parameters(cfg, names)
    return P.config(np.log(factors))


@pytest.fixture(scope="module")
def truth():
    return quick()


@pytest.fixture(scope="module")
def clean(truth):
    return recordings(truth)


def test_jacobian_matches_central_differences(truth, clean):
    names = SMOOTH + ["material.chi_m", "coil.resistance_ohm", "material.interaction.std_A_per_m"]
    prob = Problem(perturbed(truth, names, [1.1, 0.9, 1.2, 0.95, 1.05, 1.1]), names,
                   clean[1:])
    q = prob.start() + 0.01
    _, J = prob.weighted(q)
    for j in range(prob.n_q):
        dq = np.zeros(prob.n_q)
        dq[j] = 1e-6
        fd = (prob.residuals(q + dq) - prob.residuals(q - dq)) / 2e-6
        err = np.linalg.norm(fd - J[:, j]) / np.linalg.norm(fd)
        print(f"\ncolumn {j}: |J - FD| / |FD| = {err:.1e}")
        assert err < 1e-5


def test_an_unsolved_flux_balance_is_refused_not_fitted(truth, clean, monkeypatch):
    """Compiled, the fit's inner Newton cannot raise; with too few steps it leaves the
    flux balance unsolved, which must stop the fit with a clear error, not feed it."""
    import hysteresis_ocp.fit.model as fm
    names = ["force.a1_N_per_A_m"]
    Problem(truth, names, clean[:1]).start()              # solved with the default steps
    monkeypatch.setattr(fm, "NEWTON_ITERATIONS", 0)
    with pytest.raises(InputError, match="300Hz.csv: the start config's model is not finite"):
        Problem(truth, names, clean[:1]).start()


def test_noise_free_recovery_is_exact(truth, clean):
    """Data from the fit model itself at the true values: the fit returns them."""
    names = SMOOTH
    prob = Problem(truth, names, clean, use_voltage=False)
    exact = [Recording(r.path, r.t, r.i, y, None, None, {})
             for r, (y, _) in zip(clean, prob.evaluate(np.zeros(prob.n_q), jacobian=False))]
    start = perturbed(truth, names, [1.3, 0.7, 1.3])
    result = fit(Problem(start, names, exact))
    true = [truth.force.a1_N_per_A_m, truth.material.coercive.median_A_per_m,
            truth.structure.lumped.damping_N_s_per_m]
    print(f"\nnoise-free: relative errors {np.array(result.values) / true - 1}")
    assert result.success
    np.testing.assert_allclose(result.values, true, rtol=1e-7)


def test_recovery_with_noise_within_intervals(truth, clean):
    """Plant data with seeded sensor noise, start 30 % off: the true values lie in the 95 %
    intervals and the loops are fitted to the noise level."""
    noisy = quick(rig={"noise": {"displacement_V_rms": 0.004, "current_V_rms": 0.0003, "seed": 7}})
    data = recordings(noisy)
    names = SMOOTH + ["material.chi_m"]
    true = [truth.force.a1_N_per_A_m, truth.material.coercive.median_A_per_m,
            truth.structure.lumped.damping_N_s_per_m, truth.material.chi_m]
    result = fit(Problem(perturbed(truth, names, [1.3, 0.7, 1.3, 0.7]), names, data))
    assert result.success
    for name, v, (lo, hi), t in zip(names, result.values, result.ci95, true):
        print(f"\n{name}: true {t:.6g}, fitted {v:.6g}, 95 % [{lo:.6g}, {hi:.6g}]")
        assert lo <= t <= hi
        assert hi / lo < 1.1                        # and the intervals are informative
    for rec, d, c in zip(result.recordings, data, clean):
        noise = d.y - c.y                            # the noise this recording drew
        ratio = rec["displacement_rms_error_m"] / np.std(noise)
        print(f"{rec['file']}: displacement rms error / its sensor noise = {ratio:.3f}")
        assert 0.95 < ratio < 1.02


def test_displacement_alone_cannot_fix_the_scale_of_M(truth, clean):
    """chi_m, M_R, tau and a1 from displacement only: the report finds the exact scaling
    direction (chi_m, M_R by s, tau by 1/sqrt(s), a1 by 1/s); with the voltage the same
    parameters are determined."""
    names = ["material.chi_m", "material.M_R_A_per_m", "material.tau_s", "force.a1_N_per_A_m"]
    blind = Problem(truth, names, clean[1:], use_voltage=False)
    r = statistics(blind, np.zeros(blind.n_q))
    text = report_text(blind, r, "test")
    assert "scale of M is not measured" in text and "not determined" in text
    (weak,) = r.weak_directions
    assert weak["relative_singular_value"] < 1e-9
    direction = dict(weak["direction"])
    v = np.array([direction[n] for n in names])
    np.testing.assert_allclose(v / v[0], [1, 1, -0.5, -1], atol=1e-4)
    seeing = Problem(truth, names, clean[1:], use_voltage=True)
    r2 = statistics(seeing, np.zeros(seeing.n_q))
    print(f"\nsmallest relative singular value: displacement only "
          f"{min(r.singular_values):.1e}, with the voltage {min(r2.singular_values):.2f}")
    assert not r2.weak_directions and min(r2.singular_values) > 0.1


def write_csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(v if isinstance(v, str) else f"{v:.8g}" for v in row) + "\n"
                                                      for row in rows))
    return path


def good_rows(n=40, dt=1e-4):
    return [[k * dt, 0.1 * np.sin(0.3 * k), 1e-6 * np.sin(0.3 * k)] for k in range(n)]


@pytest.mark.parametrize("header, rows, fragment", [
    (["t_s", "i_A", "volts"], good_rows(), "no displacement column (y_meas_m or y_m)"),
    (["t_s", "x_m", "y_m"], good_rows(), "no current column (i_meas_A or i_A)"),
    (["time", "i_A", "y_m"], good_rows(), "no column 't_s'"),
    (["t_s", "i_A", "y_m"], [r if k != 7 else [r[0] + 3e-5, *r[1:]] for k, r in enumerate(good_rows())],
     "not uniformly spaced"),
    (["t_s", "i_A", "y_m"], good_rows(dt=2e-4), "sampled at 5000 Hz"),
    (["t_s", "i_A", "y_m"], [r if k != 5 else [r[0], np.nan, r[2]] for k, r in enumerate(good_rows())],
     "column 'i_A' has NaN or infinite values (first at row 7,"),
    (["t_s", "i_A", "y_m"], good_rows(10), "10 samples; a recording needs at least 20"),
    (["t_s", "i_A", "y_m"], [[t, i, 2e-6] for t, i, _ in good_rows()], "column 'y_m' is constant"),
    (["t_s", "i_A", "y_m"], [r if k != 3 else [r[0], "0.1x", r[2]] for k, r in enumerate(good_rows())],
     "row 5, column 'i_A': '0.1x' is not a number"),
    (["t_s", "i_A", "y_m"], [r if k != 3 else r[:2] for k, r in enumerate(good_rows())],
     "row 5 has 2 values; the header has 3"),
])
def test_unusable_recordings_are_refused(tmp_path, header, rows, fragment):
    f = write_csv(tmp_path / "rec.csv", header, rows)
    with pytest.raises(InputError) as err:
        read_recording(f, 1e4)
    assert str(f) in str(err.value) and fragment in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("names, fragment", [
    (["force.a3"], "unknown parameter 'force.a3'; allowed: material.coercive.median_A_per_m"),
    (["structure.rod.youngs_modulus_Pa"], "needs structure.model=rod"),
    (["force.a1_N_per_A_m", "force.a1_N_per_A_m"], "named twice"),
    (["coil.resistance_ohm"], "no recording has a voltage column"),
])
def test_bad_parameter_lists_are_refused(truth, clean, names, fragment):
    with pytest.raises(InputError) as err:
        Problem(truth, names, clean, use_voltage=False)
    assert fragment in str(err.value)


@pytest.fixture(scope="module")
def cli_case(tmp_path_factory):
    """A quick plant config, a start 30 % off in a1, and one simulated recording."""
    d = tmp_path_factory.mktemp("fitcli")
    (d / "quick.yaml").write_text(
        f"extends: {CONFIGS / 'oty77.yaml'}\nname: quick\n"
        "material: {grid: {n_coercive: 4, n_interaction: 8}}\n"
        "rig: {noise: {displacement_V_rms: 0.004, current_V_rms: 0.001, seed: 3}}\n")
    (d / "start.yaml").write_text("extends: quick.yaml\nforce: {a1_N_per_A_m: 85.0}\n")
    proc = hocp("simulate", "--plant", "quick.yaml", "--freq", "500", "--amplitude", "1.767",
                "--periods", "3", "--out", "rec", "--quiet", cwd=d)
    assert proc.returncode == 0, proc.stderr
    return d


def test_cli_writes_a_config_every_command_loads(cli_case):
    d = cli_case
    proc = hocp("fit", "rec/simulate.csv", "--config", "start.yaml", "--params",
                "force.a1_N_per_A_m", "--out", "fitted.yaml", "--quiet", cwd=d)
    assert proc.returncode == 0 and proc.stdout == "", proc.stderr
    fitted = load_config(d / "fitted.yaml")
    assert fitted.force.a1_N_per_A_m == pytest.approx(65.4, rel=2e-3)
    assert "\n# solver: " in (d / "fitted.yaml").read_text() and "(converged)" in (d / "fitted.yaml").read_text()
    assert fitted.description.startswith("Fitted by hocp fit from start.yaml")
    assert fitted.model_dump(exclude={"force", "description"}) == load_config(
        d / "start.yaml").model_dump(exclude={"force", "description"})
    assert {p.name for p in (d / "fitted-report").iterdir()} == {
        ".hocp-results", "report.txt", "report.json", "fit-simulate.csv", "fit-simulate.mat",
        "loops-simulate.png"}
    # nothing is overwritten without --force, and errors are one line with exit code 2
    before = (d / "fitted.yaml").read_bytes()
    again = hocp("fit", "rec/simulate.csv", "--config", "start.yaml", "--params",
                 "force.a1_N_per_A_m", "--out", "fitted.yaml", cwd=d)
    assert_clean_error(again, "fitted.yaml", "--force")
    assert_clean_error(hocp("fit", "rec/simulate.csv", "--config", "start.yaml", "--params",
                            "force.b1", "--out", "other.yaml", cwd=d),
                       "unknown parameter 'force.b1'", "allowed:")
    (d / "bad.csv").write_text("t_s,i_A\n" + "".join(f"{k * 1e-4},0\n" for k in range(30)))
    assert_clean_error(hocp("fit", "bad.csv", "--config", "start.yaml", "--params",
                            "force.a1_N_per_A_m", "--out", "other.yaml", cwd=d),
                       "bad.csv", "no displacement column")
    assert (d / "fitted.yaml").read_bytes() == before and not (d / "other.yaml").exists()
    assert not (d / "other-report").exists()
    # even --force replaces only a config hocp fit wrote: never the start config itself
    start = (d / "start.yaml").read_bytes()
    assert_clean_error(hocp("fit", "rec/simulate.csv", "--config", "start.yaml", "--params",
                            "force.a1_N_per_A_m", "--out", "start.yaml", "--force", cwd=d),
                       "--out start.yaml", "hocp fit did not write", "never replaced")
    assert (d / "start.yaml").read_bytes() == start and not (d / "start-report").exists()
    (d / "afile").write_text("mine")       # --report is named when it is the culprit
    assert_clean_error(hocp("fit", "rec/simulate.csv", "--config", "start.yaml", "--params",
                            "force.a1_N_per_A_m", "--out", "other.yaml", "--report", "afile", cwd=d),
                       "--report afile: exists and is not a folder")
    # a fit stopped before converging says so where the next command will read it
    short = hocp("fit", "rec/simulate.csv", "--config", "start.yaml", "--params",
                 "force.a1_N_per_A_m", "--out", "short.yaml", "--max-evaluations", "1", cwd=d)
    assert short.returncode == 1 and "before converging" in short.stderr
    assert "NOT CONVERGED" in (d / "short.yaml").read_text()


def test_cli_scale_recovers_a_force_coefficient_30_percent_off(cli_case):
    """hocp fit --scale: the start's a1 is 85 against the recording plant's 65.4, nothing
    else differs, so the closed-form scale is 65.4 / 85 (within the noise and the ADC's
    quantization), the interval holds it, and the written config says how it was made."""
    d = cli_case
    proc = hocp("fit", "rec/simulate.csv", "--config", "start.yaml", "--scale",
                "--out", "scaled.yaml", cwd=d)
    assert proc.returncode == 0, proc.stderr
    report = json.loads((d / "scaled-report/report.json").read_text())
    truth = 65.4 / 85.0
    assert report["scale"] == pytest.approx(truth, rel=1e-3)
    assert report["ci95"][0] <= truth <= report["ci95"][1]
    scaled = load_config(d / "scaled.yaml")
    assert scaled.force.a1_N_per_A_m == pytest.approx(85.0 * report["scale"])
    assert (d / "scaled.yaml").read_text().startswith("# Fitted by hocp fit --scale from start.yaml")
    assert f"scale {report['scale']:.6g}" in proc.stdout
    # replaced only with --force; refused without a DAC column or with the fit's options
    assert_clean_error(hocp("fit", "rec/simulate.csv", "--config", "start.yaml", "--scale",
                            "--out", "scaled.yaml", cwd=d), "scaled.yaml", "--force")
    assert_clean_error(hocp("fit", "rec/simulate.csv", "--config", "start.yaml", "--scale",
                            "--skip-s", "0.001", "--out", "s2.yaml", cwd=d),
                       "--skip-s", "not with --scale")
    rows = (d / "rec/simulate.csv").read_text().splitlines()
    cols = rows[0].split(",")
    keep = [j for j, c in enumerate(cols) if c != "V_dac_V"]
    (d / "nodac.csv").write_text("\n".join(",".join(r.split(",")[j] for j in keep)
                                           for r in rows) + "\n")
    assert_clean_error(hocp("fit", "nodac.csv", "--config", "start.yaml", "--scale",
                            "--out", "s3.yaml", cwd=d), "nodac.csv", "V_dac_V")
    assert_clean_error(hocp("fit", "rec/simulate.csv", "--config", "start.yaml", "--scale",
                            "--params", "force.a1_N_per_A_m", "--out", "s4.yaml", cwd=d),
                       "--scale", "--params")
    assert not any((d / n).exists() for n in ("s2.yaml", "s3.yaml", "s4.yaml"))


def test_cli_scale_refuses_a_recording_the_model_does_not_explain(cli_case):
    d = cli_case
    rows = (d / "rec/simulate.csv").read_text().splitlines()
    j = rows[0].split(",").index("y_meas_m")
    out = [rows[0]]
    for k, r in enumerate(rows[1:]):    # a disturbance three times the stroke, not the drive's
        cells = r.split(",")
        cells[j] = f"{float(cells[j]) + 2e-4 * np.sin(2 * np.pi * 0.1234 * k):.9e}"
        out.append(",".join(cells))
    (d / "noise.csv").write_text("\n".join(out) + "\n")
    assert_clean_error(hocp("fit", "noise.csv", "--config", "start.yaml", "--scale",
                            "--out", "n.yaml", cwd=d), "explains", "no calibration")
    assert not (d / "n.yaml").exists()
