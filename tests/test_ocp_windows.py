"""Long horizons in windows: the windows tile the drive, the stitched solution is the
design model's own trajectory, it is close to the full-horizon solve, and a window that
fails fails the solve."""
import json

import numpy as np
import pytest

from conftest import variant
from hysteresis_ocp.config.loader import ConfigError
from hysteresis_ocp.ocp import MultipleShooting, tracking_problem
from hysteresis_ocp.ocp.windows import solve_in_windows, solve_tracking, window_bounds
from hysteresis_ocp.plant import Actuator
from helpers import SMALL, assert_clean_error, cost_by_simulation, hocp


@pytest.mark.parametrize("N, samples, overlap", [(45, 15, 10), (45, 20, 0), (30, 40, 10),
                                                 (101, 10, 25)])
def test_windows_tile_the_drive(N, samples, overlap):
    b = window_bounds(N, samples, overlap)
    assert b[0][0] == 0 and b[-1][1] == N
    assert sum(kept for _, _, kept in b) == N
    for (s0, e0, k0), (s1, _, _) in zip(b, b[1:]):
        assert s1 == s0 + k0 and k0 == samples and e0 - s0 == samples + overlap
    assert all(end - start <= samples + overlap for start, end, _ in b)


@pytest.fixture(scope="module")
def case():
    # R = 1e-3: the input is well defined (at 1e-6 near-free inputs make it many-valued)
    cfg = variant(**SMALL, ocp={"weights": {"R_per_V2_s": 1e-3}})
    act = Actuator(cfg, quantize=False)
    problem = tracking_problem(cfg, 1000, periods=4, actuator=act)       # 45 samples
    return act, problem, MultipleShooting(problem).solve()


def test_a_window_is_the_matching_part_of_the_problem(case):
    _, p, _ = case
    parts = [p.window(start, end, p.prepared.state) for start, end, _ in window_bounds(p.N, 15, 10)]
    assert [w.N for w in parts] == [end - start for start, end, _ in window_bounds(p.N, 15, 10)]
    assert parts[0].lead_in == p.lead_in and all(w.lead_in == 0 for w in parts[1:])
    assert [w.P for w in parts] == [0.0] * (len(parts) - 1) + [p.P]
    assert all(w.y_offset == p.y_offset for w in parts)
    for (start, _, _), w in zip(window_bounds(p.N, 15, 10), parts):
        # the window's reference is the problem's on the same drive samples and times
        np.testing.assert_array_equal(w.reference_full, p.reference_full[start:start + w.N + 1])
        k = max(start - p.lead_in, 0)
        assert w.t0_s == pytest.approx(k * p.dt)


def test_stitched_solution_is_the_design_models_trajectory(case):
    act, p, full = case
    win = solve_in_windows(p, 15, 10)
    assert win.success and win.reference_achieved, win.status
    assert len(win.stats["windows"]) == 3 and "3 windows" in win.method
    assert win.percent_rms_error < 0.1
    # one set of equations: the simulator driven by the stitched input gives its states,
    # and the cost evaluated independently is the reported one
    sim = act.simulate(win.u, s0=p.prepared.state, keep_states=True)
    assert np.max(np.abs(sim.states - win.states)) <= 1e-8 * np.max(np.abs(win.states))
    J, feasible = cost_by_simulation(p, act, win.u)
    assert feasible and J == pytest.approx(win.cost, rel=1e-6)
    assert np.max(np.abs(win.u)) <= p.u_max


@pytest.mark.parametrize("method, overlaps", [("full", (0, 5, 10, 20)), ("condensed", (5, 10, 20))])
def test_windows_converge_to_the_full_horizon_solve_as_the_overlap_grows(case, method, overlaps):
    """Measured (2 x 8 grid, 15 kept samples): cost ratio 1.98, 1.17, 1.03, 1.002 and input
    gap 0.87, 0.33, 0.11, 0.017 of the full solve's peak for overlaps 0, 5, 10, 20. (Without
    overlap the windows' residuals are large; the condensed method's exact-Hessian phase
    does not converge in one of them within 200 iterations, the full one's does.)"""
    _, _, full = case
    cfg = variant(**SMALL, ocp={"weights": {"R_per_V2_s": 1e-3}, "method": method})
    p = tracking_problem(cfg, 1000, periods=4, actuator=Actuator(cfg, quantize=False))
    assert full.success
    ratio, gap = [], []
    for overlap in overlaps:
        w = solve_in_windows(p, 15, overlap)
        assert w.success, w.status
        ratio.append(w.cost / full.cost)
        gap.append(np.max(np.abs(w.u - full.u)) / np.max(np.abs(full.u)))
    # a feasible point of the full problem, so not below its optimum beyond the tolerance
    assert min(ratio) > 1 - 1e-6
    assert all(a > b for a, b in zip(ratio, ratio[1:])) and ratio[-1] < 1.01
    assert all(a > b for a, b in zip(gap, gap[1:])) and gap[-1] < 0.05


def test_a_window_that_does_not_converge_fails_the_solve(case):
    act, p, _ = case
    cfg = variant(**SMALL, ocp={"ipopt": {"max_iter": 2}})
    p2 = tracking_problem(cfg, 1000, periods=4, actuator=Actuator(cfg, quantize=False))
    r = solve_in_windows(p2, 15, 10)
    assert not r.success and not r.usable
    assert r.status == "window 1 of 3: Maximum_Iterations_Exceeded"
    assert np.isnan(r.u).all() and np.isnan(r.percent_rms_error)


def test_the_config_chooses_windows_only_for_longer_horizons():
    cfg = variant(**SMALL, ocp={"window_samples": 15, "window_overlap_samples": 10})
    act = Actuator(cfg, quantize=False)
    long, ms = solve_tracking(tracking_problem(cfg, 1000, periods=4, actuator=act))
    assert ms is None and len(long.stats["windows"]) == 3
    short, ms = solve_tracking(tracking_problem(cfg, 1000, periods=2, actuator=act))  # 25
    assert ms is not None and "windows" not in short.stats and short.success


def test_the_field_route_stays_one_nlp():
    cfg = variant(**SMALL, ocp={"window_samples": 15, "window_overlap_samples": 10})
    act = Actuator(cfg, quantize=False)
    r, ms = solve_tracking(tracking_problem(cfg, 1000, periods=4, actuator=act, route="field"))
    assert ms is not None and "windows" not in r.stats and "field input" in r.method
    with pytest.raises(ValueError, match="voltage input"):
        solve_in_windows(ms.problem, 15, 10)


@pytest.mark.parametrize("ocp, fragment", [
    ({"window_samples": 5}, "greater than or equal to 10"),
    ({"window_samples": 15, "window_overlap_samples": -1}, "greater than or equal to 0")])
def test_bad_window_settings_are_refused(ocp, fragment):
    with pytest.raises(ConfigError, match=fragment):
        variant(**SMALL, ocp=ocp)


def test_hocp_solve_in_windows_reports_them(tmp_path, quick_config):
    cfg = tmp_path / "win.yaml"
    cfg.write_text(f"extends: {quick_config}\nname: win\n"
                   "ocp: {window_samples: 40, window_overlap_samples: 20}\n")
    out = tmp_path / "out"
    proc = hocp("solve", "--freq", "1000", "--periods", "10", "--config", str(cfg),
                "--out", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["success"] and [w["kept"] for w in s["windows"]] == [40, 40, 25]
    assert "3 windows of 40 kept + 20 overlap" in s["method"]
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"extends: {quick_config}\nname: bad\nocp: {{window_samples: 4}}\n")
    assert_clean_error(hocp("solve", "--freq", "1000", "--config", str(bad),
                            "--out", str(tmp_path / "b")), "ocp.window_samples", "10")


def test_hocp_solve_window_option_is_validated(tmp_path, quick_config):
    base = ("solve", "--freq", "1000", "--config", str(quick_config))
    assert_clean_error(hocp(*base, "--window", "3", "--out", str(tmp_path / "a")),
                       "--window 3", "ocp.window_samples", "10")
    assert_clean_error(hocp(*base, "--window", "40", "--input", "field",
                            "--out", str(tmp_path / "b")), "--window 40", "voltage input")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
