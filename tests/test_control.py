"""Control: the discrete PI law against the continuous one, the closed loop and the
linearization against an independent scipy computation in the linear limit, margins of
a loop with known margins, and the perturbation loop (33)-(34)."""
import csv
import json

import numpy as np
import pytest
import scipy.optimize
import scipy.signal as sig

from conftest import variant
from hysteresis_ocp.control import ClosedLoop, PIGains
from hysteresis_ocp.control import design as D
from hysteresis_ocp.control.pi import pi_frequency_response, pi_response
from hysteresis_ocp.errors import InputError
from hysteresis_ocp.ocp import MultipleShooting, tracking_problem
from hysteresis_ocp.plant import Actuator
from hysteresis_ocp.plant.chain import quantize
from hysteresis_ocp.plant.coil import MU0
from helpers import assert_clean_error, hocp

PAPER = PIGains.from_ppm(2e-2, 30.0, 0.1)
DT = 1e-4


@pytest.fixture(scope="module")
def quick_cfg():
    """Hysteretic default actuator on a small grid, short protocol, sensor noise on."""
    return variant(material={"grid": {"n_coercive": 4, "n_interaction": 16}},
                   protocol={"magnetization": {"frequency_Hz": 20.0, "amplitude_V": 1.0,
                                               "cycles": 0.5}},
                   rig={"noise": {"displacement_V_rms": 4e-4, "current_V_rms": 1e-3, "seed": 3}})


@pytest.fixture(scope="module")
def linear_loop(linear_cfg):
    return ClosedLoop(Actuator(linear_cfg, quantize=False))


# --- the PI law --------------------------------------------------------------------------
def test_paper_gains_in_si():
    assert PAPER.K_P_V_per_m == pytest.approx(2e5)          # 2e-2 V per 0.1 um
    assert PAPER.K_I_V_per_m_s == pytest.approx(2e5 / 30)
    assert PIGains.from_config(variant()) == PAPER


def test_discrete_pi_step_response_is_the_continuous_one_at_the_samples():
    k = np.arange(200)
    u = pi_response(np.ones(k.size), PAPER, DT)
    np.testing.assert_allclose(u, PAPER.K_P_V_per_m + PAPER.K_I_V_per_m_s * k * DT, rtol=1e-13)
    # ramp e = t: continuous K_P t + K_I t^2/2; the held error integrates to K_I t (t - dt)/2
    t = k * DT
    u = pi_response(t, PAPER, DT)
    np.testing.assert_allclose(u, PAPER.K_P_V_per_m * t + PAPER.K_I_V_per_m_s * t * (t - DT) / 2,
                               rtol=1e-12, atol=1e-12)


def test_discrete_pi_frequency_response_tends_to_the_continuous_one():
    g = PIGains(2e5, 2e7)                     # integral corner at 16 Hz, to see it
    for f in (1.0, 10.0, 100.0):
        Dz = pi_frequency_response(f, g, DT)
        Ds = g.K_P_V_per_m + g.K_I_V_per_m_s / (2j * np.pi * f)
        # dt/(z - 1) = 1/(j w) - dt/2 + O(w dt^2)
        assert abs(Dz - (Ds - g.K_I_V_per_m_s * DT / 2)) <= 1e-3 * abs(Ds)


def test_the_closed_loop_runs_the_discrete_law(quick_cfg):
    """Quantized, noisy, hysteretic: the DAC gets exactly pi_response(e), quantized."""
    loop = ClosedLoop(Actuator(quick_cfg))
    r = 20e-6 * np.sin(2 * np.pi * 300 * DT * np.arange(81))
    res = loop.run(r)
    u = pi_response(res["e"][:-1], PAPER, DT)
    np.testing.assert_allclose(res["u"][:-1], u, rtol=1e-12, atol=1e-12)
    dac = np.array(quantize(u, quick_cfg.rig.dac)).ravel()
    np.testing.assert_array_equal(res["V_dac"][:-1], dac)
    assert res["y_meas"][0] == 0.0 and np.std(res["y_meas"] - res["y"]) > 0   # noise on


# --- independent linear reference ----------------------------------------------------------
def scipy_plant(cfg):
    """DAC volts -> measured displacement in the linear limit, written out here from the
    parameters (amplifier, coil with mu_r = 1 + chi, lumped structure, probe, signal
    amplifier; the converters' scale factors cancel), ZOH-discretized by scipy."""
    n, A, chi = cfg.coil.turns_per_m, cfg.geometry.area_m2, cfg.material.chi_m
    L = n * cfg.geometry.length_m * A * MU0 * n * (1 + chi)
    R = cfg.coil.resistance_ohm
    rig = cfg.rig
    wa, wp, ws = (2 * np.pi * b for b in (rig.amplifier.bandwidth_Hz, rig.probe.bandwidth_Hz,
                                          rig.signal_amplifier.bandwidth_Hz))
    s = cfg.structure.lumped
    num = [rig.amplifier.gain_V_per_V * wa * A * cfg.force.a1_N_per_A_m * chi * n * wp * ws]
    den = np.polymul(np.polymul(np.polymul([1, wa], [L, R]),
                                [s.mass_kg, s.damping_N_s_per_m, s.stiffness_N_per_m]),
                     np.polymul([1, wp], [1, ws]))
    numd, dend, _ = sig.cont2discrete((num, den), 1 / rig.sample_rate_Hz, "zoh")
    return numd.ravel(), dend


def scipy_loop(cfg, gains, f):
    """(P, T, S) at f: plant, closed loop and sensitivity with the discrete PI."""
    num, den = scipy_plant(cfg)
    z = np.exp(2j * np.pi * f * DT)
    P = np.polyval(num, z) / np.polyval(den, z)
    L = (gains.K_P_V_per_m + gains.K_I_V_per_m_s * DT / (z - 1)) * P
    return P, L / (1 + L), 1 / (1 + L)


def scipy_stable(cfg, gains) -> bool:
    """Roots of (z - 1) den + (K_P (z - 1) + K_I dt) num inside the unit circle."""
    num, den = scipy_plant(cfg)
    kp, ki = gains.K_P_V_per_m, gains.K_I_V_per_m_s
    char = np.polyadd(np.polymul([1, -1], den), np.polymul([kp, ki * DT - kp], num))
    return bool(np.max(np.abs(np.roots(char))) < 1)


def steady_amplitude(t, v, f, periods):
    """Complex amplitude of v at f (v ~ Im(c e^{jwt})) over the last periods, with an
    offset and a slow drift (the integrator's 30 s mode) fitted alongside."""
    w = 2 * np.pi * f
    keep = t > t[-1] - periods / f
    A = np.column_stack([np.sin(w * t[keep]), np.cos(w * t[keep]), np.ones(keep.sum()), t[keep]])
    c = np.linalg.lstsq(A, v[keep], rcond=None)[0]
    return c[0] + 1j * c[1]


def sine_run(loop, f, amplitude, gains=None, u_ff=None, controller=None, settle_s=0.03,
             periods=3):
    n = int(round((settle_s + periods / f) / DT))
    t = DT * np.arange(n + 1)
    r = amplitude * np.sin(2 * np.pi * f * t)
    return t, loop.run(r, u_ff=None if u_ff is None else u_ff(t[:-1]), gains=gains,
                       controller=controller)


@pytest.mark.parametrize("f", [100.0, 500.0])
def test_pi_closed_loop_linear_limit_matches_scipy(linear_cfg, linear_loop, f):
    gains = PAPER.scaled(0.5)
    t, res = sine_run(linear_loop, f, 10e-6, gains)
    T = steady_amplitude(t, res["y_meas"], f, 3) / 10e-6
    _, T_ref, _ = scipy_loop(linear_cfg, gains, f)
    print(f"\nPI linear limit {f:g} Hz: |T| {abs(T):.4f}, |T/T_ref - 1| = {abs(T / T_ref - 1):.1e}")
    assert abs(T / T_ref - 1) < 5e-3


def test_linearization_and_stability_match_scipy(linear_cfg):
    lin = D.linearize(linear_cfg)
    f = np.array([50.0, 300.0, 1000.0])
    P = lin.frequency_response(f)
    P_ref, _, _ = scipy_loop(linear_cfg, PAPER, f)
    err = np.abs(P / P_ref - 1)
    print(f"\nlinearization vs scipy at {f} Hz: {err}")
    assert np.all(err < 1e-2)  # the plant's own substep integration error (5e-3 at 1 kHz)
    for scale in (0.5, 1.0, 3.0):
        assert D.closed_loop_stable(lin, PAPER.scaled(scale)) == scipy_stable(linear_cfg, PAPER.scaled(scale))


def test_margins_of_a_loop_with_known_margins():
    """L(s) = 1/(s (s + 1)^2): phase -180 deg at w = 1 where |L| = 1/2 (gain margin 2);
    |L| = 1 at w (1 + w^2) = 1."""
    w = np.geomspace(1e-2, 1e2, 4000)
    L = 1 / (1j * w * (1j * w + 1) ** 2)
    m = D.margins(w / (2 * np.pi), L)
    wc = scipy.optimize.brentq(lambda x: x * (1 + x**2) - 1, 0.1, 1)
    assert m.gain_margin == pytest.approx(2.0, rel=1e-4)
    assert m.phase_crossover_Hz == pytest.approx(1 / (2 * np.pi), rel=1e-4)
    assert m.gain_crossover_Hz == pytest.approx(wc / (2 * np.pi), rel=1e-4)
    assert m.phase_margin_deg == pytest.approx(90 - 2 * np.degrees(np.arctan(wc)), abs=1e-2)
    T = np.abs(L / (1 + L))
    wb = w[np.argmax(T < T[0] / 2**0.5)]
    assert m.bandwidth_Hz == pytest.approx(wb / (2 * np.pi))


def test_gain_margin_rule_gives_the_margin():
    lin = D.linearize(variant(material={"kernel": "reversible"}, protocol={"magnetization": None}))
    f = D.frequency_grid(DT)
    P = lin.frequency_response(f)
    g = D.design_pi(f, P, DT, gain_margin=2.0, integral_time_s=30.0)
    assert g.integral_time_s == pytest.approx(30.0)
    assert D.margins(f, pi_frequency_response(f, g, DT) * P).gain_margin == pytest.approx(2.0, rel=1e-6)


@pytest.mark.parametrize("ms", [1.2, 1.4, 2.0])
def test_max_sensitivity_rule_on_a_delay_loop_is_the_closed_form(ms):
    """L = k e^(-s tau): the Nyquist curve is a circle of radius k about 0, nearest -1 at
    w tau = pi, so max |S| = 1 / (1 - k) and the rule's k is 1 - 1/Ms; for a gain c in
    the plant, (1 - 1/Ms) / c."""
    tau = 1e-3
    w = np.sort(np.append(np.geomspace(1.0, 4 * np.pi / tau, 3000), np.pi / tau))
    for c in (1.0, 3.5):
        L1 = c * np.exp(-1j * w * tau)
        k = D.max_sensitivity_gain(L1, ms)
        assert k == pytest.approx((1 - 1 / ms) / c, rel=1e-12)
        assert D.margins(w / (2 * np.pi), k * L1).max_sensitivity == pytest.approx(ms, rel=1e-12)


def test_max_sensitivity_rule_is_the_largest_gain_that_keeps_it():
    """A PI loop on a first-order-plus-delay plant, P = e^(-0.3 ms s) / (1 + s / (2 pi 500)):
    a direct scan of max |1/(1 + k L1)| over k (no quadratic) crosses Ms where the rule
    says, and every smaller gain keeps it below; and design_pi returns that K_P."""
    f = np.geomspace(1.0, 4999.0, 4000)
    s = 2j * np.pi * f
    P = np.exp(-3e-4 * s) / (1 + s / (2 * np.pi * 500))
    unit = PIGains(1.0, 1 / 30.0)
    L1 = pi_frequency_response(f, unit, DT) * P
    peak = lambda k: np.max(np.abs(1 / (1 + k * L1)))  # noqa: E731
    k = D.max_sensitivity_gain(L1, 1.6)
    ks = np.linspace(0, 1.5 * k, 3001)[1:]
    peaks = np.array([peak(x) for x in ks])
    first = ks[np.argmax(peaks > 1.6)]             # the scan's first gain beyond Ms
    assert first - ks[1] + ks[0] <= k < first
    assert peak(k) == pytest.approx(1.6, rel=1e-12) and np.all(peaks[ks < k] <= 1.6)
    g = D.design_pi(f, P, DT, integral_time_s=30.0, max_sensitivity=1.6)
    assert g.K_P_V_per_m == pytest.approx(k, rel=1e-15) and g.integral_time_s == pytest.approx(30.0)
    with pytest.raises(InputError, match="max_sensitivity 1: must be > 1"):
        D.design_pi(f, P, DT, max_sensitivity=1.0)
    with pytest.raises(InputError, match="never comes that close"):
        D.design_pi(f, np.full(f.size, 1e-9), DT, max_sensitivity=1.6)


def test_the_hybrid_runs_with_control_hybrid_gains_default_control_pi(quick_cfg):
    """control.hybrid is the perturbation loop's (any feedforward + feedback controller's)
    gains; without it they are control.pi's, so a config that does not set it runs the
    hybrid exactly as before; PI keeps control.pi, open loop none."""
    from hysteresis_ocp.config.loader import override_config
    from hysteresis_ocp.control.controllers import HYBRID, OPEN_LOOP, PI
    from hysteresis_ocp.control.pi import ZERO
    assert quick_cfg.control.hybrid is None
    pi = PIGains.from_config(quick_cfg)
    assert HYBRID.config_gains(quick_cfg) == pi == PI.config_gains(quick_cfg)
    assert OPEN_LOOP.config_gains(quick_cfg) == ZERO
    own = override_config(quick_cfg, ["control.hybrid.K_P_V_per_ppm=0.005",
                                      "control.hybrid.integral_time_s=10"])
    assert HYBRID.config_gains(own) == PIGains.from_ppm(0.005, 10.0, own.geometry.length_m)
    assert PI.config_gains(own) == pi
    loop = ClosedLoop(Actuator(own))
    r = np.sin(2 * np.pi * 500 * DT * np.arange(41)) * 5e-6
    quiet = np.zeros((2, 40))
    hyb = loop.run(r, np.full(40, 0.1), controller="hybrid", noise=quiet)
    assert hyb.gains == HYBRID.config_gains(own)
    same = loop.run(r, np.full(40, 0.1), gains=HYBRID.config_gains(own), noise=quiet)
    np.testing.assert_array_equal(hyb["u"], same["u"])
    assert loop.run(r, controller="pi", noise=quiet).gains == pi


# --- the perturbation loop -----------------------------------------------------------------
def test_hybrid_with_zero_tracking_error_applies_the_feedforward_exactly(quick_cfg):
    """Open loop first; then the hybrid law with the measured open-loop response as
    reference (same noise): the error is zero at every sample, so the DAC receives u*."""
    act = Actuator(quick_cfg)
    loop = ClosedLoop(act)
    n = 120
    u_ff = 0.6 * np.sin(2 * np.pi * 400 * DT * np.arange(n))
    noise = act.noise(n)
    ol = loop.run(np.zeros(n + 1), u_ff, controller="open_loop", noise=noise)
    hyb = loop.run(ol["y_meas"], u_ff, PAPER, "hybrid", noise=noise)
    assert np.all(hyb["e"] == 0.0)
    np.testing.assert_array_equal(hyb["u"][:-1], u_ff)
    np.testing.assert_array_equal(hyb["y"], ol["y"])
    # and with zero feedforward the hybrid law is PI
    r = 20e-6 * np.sin(2 * np.pi * 400 * DT * np.arange(n + 1))
    pi = loop.run(r, gains=PAPER, controller="pi", noise=noise)
    hyb0 = loop.run(r, np.zeros(n), PAPER, "hybrid", noise=noise)
    np.testing.assert_array_equal(hyb0["u"], pi["u"])
    np.testing.assert_array_equal(hyb0["y_meas"], pi["y_meas"])


def test_perturbation_feedback_reduces_a_mismatched_feedforward_error_by_the_sensitivity(linear_cfg):
    """Linear limit: u* inverts a design model whose a1 is 20 % high; on the true plant the
    open-loop error is e_ol = r - P u*, and the hybrid error must be S e_ol (S = 1/(1 + L)
    of the true plant, from scipy)."""
    f, amp = 300.0, 10e-6
    design = variant(material={"kernel": "reversible"}, protocol={"magnetization": None},
                     force={"a1_N_per_A_m": 1.2 * linear_cfg.force.a1_N_per_A_m})
    P_model, _, _ = scipy_loop(design, PAPER, f)
    U = 1 / P_model                                    # r = Im(e^{jwt}) amp
    u_ff = lambda t: amp * np.imag(U * np.exp(2j * np.pi * f * t))  # noqa: E731
    loop = ClosedLoop(Actuator(linear_cfg, quantize=False))
    t, ol = sine_run(loop, f, amp, u_ff=u_ff, controller="open_loop")
    _, hyb = sine_run(loop, f, amp, gains=PAPER, u_ff=u_ff, controller="hybrid")
    e_ol = steady_amplitude(t, ol["e"], f, 3)
    e_hyb = steady_amplitude(t, hyb["e"], f, 3)
    _, _, S = scipy_loop(linear_cfg, PAPER, f)
    print(f"\nperturbation loop {f:g} Hz: |e_ol| {abs(e_ol):.3e} m, |e_hyb/e_ol| "
          f"{abs(e_hyb / e_ol):.4f}, |S| {abs(S):.4f}")
    assert abs(e_ol) == pytest.approx(amp * abs(1 - 1 / 1.2), rel=0.02)
    assert abs(e_hyb / e_ol / S - 1) < 0.01


@pytest.mark.parametrize("output", ["displacement", "measurement"])
def test_the_hybrid_on_its_own_design_model_feeds_back_nothing(output):
    """The design model as plant, no noise, no quantization: the plant follows the optimal
    solution's trajectory, so the perturbation feedback (33) about its predicted
    measurement stays at zero (to the solver's tolerance) whichever output the input was
    designed for. Fed back about the reference instead, a design for the true
    displacement is fought by the sensor chain's lag; for the measurement the two agree."""
    cfg = variant(material={"grid": {"n_coercive": 2, "n_interaction": 8}},
                  protocol={"magnetization": None}, ocp={"output": output})
    act = Actuator(cfg, quantize=False)
    assert cfg.rig.noise.displacement_V_rms == 0
    problem = tracking_problem(cfg, 1000, periods=1, actuator=act)
    sol = MultipleShooting(problem).solve()
    assert sol.usable, sol.status
    nominal = problem.predicted_measurement(sol)
    lead, u_scale = problem.lead_in, np.max(np.abs(sol.u))
    loop, quiet = ClosedLoop(act), np.zeros((2, problem.N))
    hyb = loop.run(np.concatenate([np.zeros(lead), problem.reference]), sol.u, PAPER,
                   "hybrid", noise=quiet, y_nominal=nominal)
    feedback = hyb["u"][:-1] - sol.u
    assert np.max(np.abs(feedback)) < 1e-6 * u_scale
    assert np.max(np.abs(hyb["y_meas"] - nominal)) < 1e-8 * np.ptp(nominal)
    if output == "displacement":      # the rod follows the design's
        assert np.max(np.abs(hyb["y"] - sol.y)) < 1e-8 * np.ptp(sol.y)
    else:                             # the tracked output is the nominal itself
        assert np.max(np.abs(nominal - sol.y)) < 1e-8 * np.ptp(sol.y)
    about_r = loop.run(np.concatenate([sol.y[:lead], problem.reference]), sol.u, PAPER,
                       "hybrid", noise=quiet)
    fought = np.max(np.abs(about_r["u"][:-1] - sol.u)) / u_scale
    print(f"\nhybrid on the design model, output {output}: feedback about the nominal "
          f"{np.max(np.abs(feedback)) / u_scale:.2g}, about the reference {fought:.2g} of max |u*|")
    if output == "displacement":
        assert fought > 1e-2            # the sensor lag: 10 deg at 1 kHz
    else:
        assert fought < 1e-2 and np.max(np.abs(nominal[lead:] - problem.reference)) \
            < 1e-3 * np.ptp(problem.reference)


# --- command line --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def quick_plant(quick_config):
    return quick_config


@pytest.mark.parametrize("cmd, args, fragments", [
    ("track", ["--freq", "6000"], ["--freq 6000", "Nyquist"]),
    ("track", ["--freq", "100", "--controller", "hybrid"], ["--controller hybrid", "--feedforward"]),
    ("track", ["--freq", "100", "--kp", "-1"], ["--kp -1", "> 0"]),
    ("track", ["--freq", "100", "--controller", "lqr"], ["--controller", "must be one of"]),
    ("pi-design", ["--gain-margin", "0.5"], ["--gain-margin 0.5", "> 1"]),
    ("pi-design", ["--max-sensitivity", "1"], ["--max-sensitivity 1", "> 1"]),
    ("pi-design", ["--excitation", "5"], ["--excitation 5", "DAC range"]),
])
def test_bad_arguments(cmd, args, fragments, tmp_path):
    assert_clean_error(hocp(cmd, *args, "--out", str(tmp_path / "o")), *fragments)
    assert not (tmp_path / "o").exists()


def test_track_and_pi_design_write_their_files(quick_plant, tmp_path):
    out = tmp_path / "track"
    p = hocp("track", "--freq", "500", "--periods", "2", "--plant", str(quick_plant),
             "--out", str(out))
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["controller"] == "pi" and 0 < s["percent_rms_error_measured"] < 100
    assert (out / "track.png").stat().st_size > 0 and (out / "track.csv").exists()
    out = tmp_path / "design"
    p = hocp("pi-design", "--plant", str(quick_plant), "--config", str(quick_plant),
             "--max-sensitivity", "1.5", "--out", str(out))
    assert p.returncode == 0, p.stderr
    d = json.loads((out / "design.json").read_text())
    assert d["designed"]["linearization"]["gain_margin"] == pytest.approx(2.0, rel=1e-6)
    ms = d["max_sensitivity"]
    assert ms["linearization"]["max_sensitivity"] == pytest.approx(1.5, rel=1e-9)
    assert ms["gains"]["integral_time_s"] == pytest.approx(d["paper"]["gains"]["integral_time_s"])
    # (the swept sine sees the loop at 60 lines only: at most the grid's peak)
    assert 1.3 < ms["swept_sine"]["max_sensitivity"] <= 1.5 * (1 + 1e-2)
    assert "max_sensitivity: K_P" in p.stdout and "Ms 1.50" in p.stdout
    for name in ("fig6_plant.png", "fig7_loop.png", "fig8_closed_loop.png", "swept_sine.csv"):
        assert (out / name).stat().st_size > 0


def test_track_of_your_own_actuator_runs_on_it_with_its_reference(quick_plant, tmp_path):
    """A config of one's own is its own rig (only the packaged actuator has a mismatched
    one), and the reference defaults to its ocp.reference, as hocp solve's does."""
    mine = tmp_path / "mine.yaml"
    mine.write_text(f"extends: {quick_plant}\nname: mine\n"
                    "ocp: {reference: {amplitude_m: 10.0e-6, periods: 2}}\n")
    p = hocp("track", "--freq", "500", "--config", str(mine), "--out", str(tmp_path / "t"))
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "t/summary.json").read_text())
    assert s["plant"] == "mine" and "pi on mine" in p.stdout
    assert s["amplitude_m"] == pytest.approx(10e-6) and s["samples"] == 40


def test_track_aligns_a_solved_feedforward_with_its_lead_in(quick_plant, tmp_path):
    """hocp solve's control.csv starts 0.5 ms before the reference; hocp track must start
    the reference at its t = 0 (5 samples off would be a 90-degree phase error at 500 Hz)."""
    sol = tmp_path / "sol"
    p = hocp("solve", "--config", str(quick_plant), "--freq", "500", "--periods", "1",
             "--amplitude", "10", "--out", str(sol), "--quiet")
    assert p.returncode == 0, p.stderr
    out = tmp_path / "ol"
    p = hocp("track", "--freq", "500", "--amplitude", "10", "--controller", "open-loop",
             "--feedforward", str(sol / "control.csv"), "--plant", str(quick_plant),
             "--config", str(quick_plant), "--out", str(out))
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["lead_in_samples"] == 5
    assert s["percent_rms_error_true"] < 0.5       # the design model itself, DAC quantized
    again = hocp("track", "--freq", "500", "--amplitude", "10", "--periods", "1", "--controller",
                 "open-loop", "--feedforward", str(sol / "control.csv"), "--plant", str(quick_plant),
                 "--config", str(quick_plant), "--out", str(tmp_path / "ol1"))
    assert again.returncode == 0, again.stderr      # --periods counts from t = 0, not the lead-in
    for other in (["--freq", "250", "--periods", "0.5"], ["--freq", "500", "--amplitude", "20"]):
        args = {"--amplitude": "10", **dict(zip(other[::2], other[1::2]))}
        assert_clean_error(hocp("track", *[x for kv in args.items() for x in kv],
                                "--controller", "hybrid", "--feedforward", str(sol / "control.csv"),
                                "--plant", str(quick_plant), "--config", str(quick_plant),
                                "--out", str(tmp_path / "other")), "solved for another reference")
    # the same drive without hocp's empty last row: the same run
    rows = list(csv.reader(open(sol / "control.csv")))
    col = {name: j for j, name in enumerate(rows[0])}
    (tmp_path / "copy").mkdir()

    def edited(name, edit=None, summary=None):
        f = tmp_path / "copy" / name
        new = [list(r) for r in rows]
        if edit:
            edit(new)
        f.write_text("".join(",".join(r) + "\n" for r in new))
        if summary is not None:
            f.with_name("summary.json").write_text(json.dumps(summary))
        return f

    def track(ff, controller="open-loop", out="o"):
        return hocp("track", "--freq", "500", "--amplitude", "10", "--controller", controller,
                    "--feedforward", str(ff), "--plant", str(quick_plant), "--config",
                    str(quick_plant), "--out", str(tmp_path / out), "--quiet")

    short = edited("short.csv", lambda r: r.pop())
    assert track(short, out="short").returncode == 0
    assert json.loads((tmp_path / "short/summary.json").read_text())["percent_rms_error_true"] \
        == s["percent_rms_error_true"]
    # what no rig should be driven with is refused, naming the file
    far = edited("far.csv", lambda r: r[3].__setitem__(col["V_dac_V"], "50"))
    assert_clean_error(track(far), str(far), "50 V at row 4, beyond the DAC range")
    hole = edited("hole.csv", lambda r: r[2].__setitem__(col["y_meas_nominal_m"], "nan"))
    assert_clean_error(track(hole, "hybrid"), str(hole),
                       "'y_meas_nominal_m' is not a number at row 3")
    # a file without the nominal measurement (a user's own): the hybrid feeds back about
    # the reference, and y_pred_m over the lead-in, and says so once
    j = col["y_meas_nominal_m"]
    own = edited("own.csv", lambda r: [row.__delitem__(j) for row in r])
    p = track(own, "hybrid", out="own")
    assert p.returncode == 0 and p.stderr.count("no y_meas_nominal_m column") == 1, p.stderr
    assert json.loads((tmp_path / "own/summary.json").read_text())["feedback_about"] == "reference"
    hole = edited("hole_own.csv", lambda r: ([row.__delitem__(j) for row in r],
                                             r[2].__setitem__(col["y_pred_m"], "nan")))
    assert_clean_error(track(hole, "hybrid"), str(hole), "'y_pred_m' is not a number at row 3")
    assert_clean_error(hocp("track", "--freq", "500", "--amplitude", "10", "--controller",
                            "open-loop", "--periods", "nan", "--feedforward", str(short),
                            "--plant", str(quick_plant), "--out", str(tmp_path / "o")),
                       "--periods nan", "> 0 and finite")
    # empty cells (as pandas writes NaN) are read as NaN, like hocp's own "nan"
    blank = edited("blank.csv", lambda r: [row.__setitem__(col["r_m"], "") for row in r[1:6]])
    assert track(blank, out="blank").returncode == 0
    assert json.loads((tmp_path / "blank/summary.json").read_text())["percent_rms_error_true"] \
        == s["percent_rms_error_true"]
    # a playback file is for a real-time board: it starts with the protocol (this config
    # has none, so three rows of one are put before the drive)
    drive = list(csv.reader(open(sol / "playback.csv")))
    play = tmp_path / "copy" / "playback.csv"
    play.write_text("t_s,V_dac_V,drive\n" + "".join(
        f"{k * 1e-4:.4f},{0.0 if k < 3 else float(drive[k - 2][1])},{int(k >= 3)}\n"
        for k in range(len(drive) + 2)))
    assert_clean_error(track(play), str(play), "a playback file", "control.csv")
    failed = edited("control.csv", summary={"success": False, "status": "Maximum_Iterations_Exceeded"})
    assert_clean_error(track(failed, "hybrid"), str(failed), "did not succeed",
                       "Maximum_Iterations_Exceeded")
    assert not (tmp_path / "o").exists()


def test_the_protocol_read_from_the_cache_gives_the_same_runs(tmp_path, monkeypatch):
    """The rig's magnetization protocol is kept in the cache: a second rig of the same
    config reads it (no simulation) and then runs exactly what the first runs: the
    protocol's noisy last measurement included, which sets the loop's first error, and
    its own noise stream advanced past the protocol alike."""
    monkeypatch.setenv("HOCP_CACHE", str(tmp_path))
    cfg = variant(material={"grid": {"n_coercive": 2, "n_interaction": 8}},
                  numerics={"substeps": 1},
                  rig={"noise": {"displacement_V_rms": 4e-4, "current_V_rms": 1e-4, "seed": 3}})
    first = ClosedLoop(Actuator(cfg))
    computed = first.prepared()
    assert computed.magnetization is not None
    assert len(list((tmp_path / "protocol").glob("prepared-*.npz"))) == 1
    second = ClosedLoop(Actuator(cfg))
    simulated = []
    with monkeypatch.context() as m:
        m.setattr(second.act, "simulate", lambda *a, **k: simulated.append(1))
        read = second.prepared()
    assert simulated == []                       # read, not run again
    assert np.array_equal(read.state, computed.state)
    assert (read.y_remnant, read.y_meas_remnant) == (computed.y_remnant, computed.y_meas_remnant)
    assert np.array_equal(read.magnetization["y_meas"], computed.magnetization["y_meas"])
    n = 40
    r = 5e-6 * np.sin(2 * np.pi * 500 * first.dt * np.arange(n + 1))
    a, b = first.run(r), second.run(r)           # each rig's own noise, after the protocol
    assert np.array_equal(a["y_meas"], b["y_meas"]) and np.array_equal(a["u"], b["u"], equal_nan=True)
    other = variant(material={"grid": {"n_coercive": 2, "n_interaction": 8}},
                    numerics={"substeps": 1},
                    rig={"noise": {"displacement_V_rms": 4e-4, "current_V_rms": 1e-4, "seed": 4}})
    assert not np.array_equal(ClosedLoop(Actuator(other)).prepared().magnetization["y_meas"],
                              computed.magnetization["y_meas"])   # another seed: its own entry
    assert len(list((tmp_path / "protocol").glob("prepared-*.npz"))) == 2

def test_a_registered_controller_is_found_by_name_everywhere():
    """A controller added through the registry alone: the loop runs it, experiment files
    accept it and the tables label it; an unknown name lists the known ones."""
    from hysteresis_ocp.control import CONTROLLERS, Controller, controller, register
    from hysteresis_ocp.errors import InputError
    from hysteresis_ocp.experiment.sweep import ExperimentSpec

    toy = register(Controller("feedforward_pi", "u* plus PI about r", feedforward=True,
                              feedback=True))
    try:
        assert controller("feedforward-pi") is toy and CONTROLLERS["feedforward_pi"] is toy
        assert toy.feedback_about(nominal_given=False) == "reference"
        spec = ExperimentSpec.model_validate({
            "name": "t", "design": "oty77.yaml", "plant": "oty77.yaml",
            "controllers": ["pi", "feedforward_pi"], "cases": [{"frequency_Hz": 100}]})
        assert spec.controllers == ["pi", "feedforward_pi"]
        with pytest.raises(InputError, match="must be one of pi, open_loop, hybrid, .*feedforward_pi"):
            controller("lqr")
    finally:
        del CONTROLLERS["feedforward_pi"]
    with pytest.raises(Exception, match="not a controller"):
        ExperimentSpec.model_validate({"name": "t", "design": "a", "plant": "b",
                                       "controllers": ["feedforward_pi"],
                                       "cases": [{"frequency_Hz": 100}]})


def test_preview_window_reads_ahead_and_holds_past_the_end():
    from hysteresis_ocp.control.closed_loop import preview_window
    y = np.arange(6.0)                       # y*_0..y*_5: five samples
    W = preview_window(y, 3)
    assert W.shape == (3, 5)
    for k in range(5):
        assert list(W[:, k]) == [min(k + j, 5) for j in (1, 2, 3)]
    online = preview_window(y, 3, online=True)
    assert np.array_equal(online, np.tile(y[1:], (3, 1)))
    assert np.array_equal(preview_window(y, 1), y[None, 1:])
