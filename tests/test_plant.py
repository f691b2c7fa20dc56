"""The plant: linear limit against an independent analytic transfer function, exact
structural discretization, stability with Table 2 at 10 kHz, convergence under step
refinement, the distributed rod's first mode."""
import numpy as np
import pytest
import scipy.signal as sig
from scipy.integrate import solve_ivp

from conftest import variant
from hysteresis_ocp.plant import Actuator
from hysteresis_ocp.plant.actuator import OUTPUTS
from hysteresis_ocp.plant.coil import MU0
from hysteresis_ocp.plant.structure import (first_mode_Hz, foh_discretize, lumped_state_space,
                                            rod_state_space, static_compliance,
                                            structure_state_space)


def steady_response(act, u_of_t, f, amplitude, signal="y"):
    """Complex gain from a DAC sine to ``signal`` at sample instants, after settling."""
    w, dt = 2 * np.pi * f, act.dt
    periods = max(3, int(0.05 * f))
    n = int(round((int(np.ceil(0.02 * f)) + periods) / (f * dt)))
    res = act.simulate(amplitude * np.sin(w * dt * np.arange(n)))
    t, y = res.t[1:], res[signal][1:]
    keep = t > t[-1] - periods / f
    A = np.column_stack([np.sin(w * t[keep]), np.cos(w * t[keep]), np.ones(keep.sum())])
    c = np.linalg.lstsq(A, y[keep], rcond=None)[0]
    return (c[0] + 1j * c[1]) / amplitude


def analytic_zoh_response(cfg, f):
    """DAC volts -> displacement of amplifier, coil and lumped structure in the linear
    limit, written out here from the parameters (not from the package), discretized
    exactly for the DAC's zero-order hold by scipy."""
    n, A, chi = cfg.coil.turns_per_m, cfg.geometry.area_m2, cfg.material.chi_m
    N = n * cfg.geometry.length_m
    L = N * A * MU0 * n * (1 + chi)                    # solenoid with mu_r = 1 + chi
    R = cfg.coil.resistance_ohm
    Ga, wa = cfg.rig.amplifier.gain_V_per_V, 2 * np.pi * cfg.rig.amplifier.bandwidth_Hz
    s = cfg.structure.lumped
    num = [Ga * wa * A * cfg.force.a1_N_per_A_m * chi * n]
    den = np.polymul(np.polymul([1, wa], [L, R]),
                     [s.mass_kg, s.damping_N_s_per_m, s.stiffness_N_per_m])
    numd, dend, _ = sig.cont2discrete((num, den), 1 / cfg.rig.sample_rate_Hz, "zoh")
    z = np.exp(2j * np.pi * f / cfg.rig.sample_rate_Hz)
    return np.polyval(numd.ravel(), z) / np.polyval(dend, z)


@pytest.mark.parametrize("f", [10, 100, 300, 500, 1000])
def test_linear_limit_matches_analytic_transfer_function(linear_cfg, f):
    act = Actuator(linear_cfg, quantize=False)
    G = steady_response(act, None, f, 0.1)
    ref = analytic_zoh_response(linear_cfg, f)
    print(f"\nlinear limit, {f} Hz, {act.substeps} substeps: |G/G_ref - 1| = {abs(G / ref - 1):.2e}")
    assert abs(G / ref - 1) <= 0.01          # measured: 0.37 % at 1 kHz, 2 substeps


def test_linear_limit_error_falls_at_second_order_with_substeps(linear_cfg):
    errs = []
    for m in (1, 2, 4):
        cfg = variant(material={"kernel": "reversible"}, protocol={"magnetization": None},
                      numerics={"substeps": m})
        G = steady_response(Actuator(cfg, quantize=False), None, 1000, 0.1)
        errs.append(abs(G / analytic_zoh_response(cfg, 1000) - 1))
    print(f"\nlinear limit at 1 kHz, substeps 1, 2, 4: {[f'{e:.2e}' for e in errs]}")
    order = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(order > 1.4), (errs, order)  # measured 1.1e-2, 3.8e-3, 1.1e-3: 1.6, 1.7


def test_foh_discretization_is_exact_for_a_ramp():
    ss = lumped_state_space(variant().structure.lumped)
    dt = 1e-4
    Phi, G0, G1 = foh_discretize(ss, dt)
    x0, u0, u1 = np.array([1e-6, -2e-3]), 3.0, -5.0
    ref = solve_ivp(lambda t, x: ss.A @ x + ss.B[:, 0] * (u0 + (u1 - u0) * t / dt), (0, dt),
                    x0, method="Radau", rtol=1e-12, atol=1e-18).y[:, -1]
    got = Phi @ x0 + G0[:, 0] * u0 + G1[:, 0] * u1
    assert np.allclose(got, ref, rtol=1e-8, atol=1e-16)


def test_table2_structure_is_stiff_yet_the_discretization_is_stable(default_cfg):
    act = Actuator(default_cfg)
    poles = np.linalg.eigvals(act.structure.A)
    assert poles.real.min() * act.dt < -16    # fast pole -1.68e5 rad/s: RK4 would need substeps
    assert np.max(np.abs(np.linalg.eigvals(act.Phi))) < 1
    # a constant force held for many samples settles at the static deflection F/k
    z = np.zeros(act.mech.n)
    for _ in range(400):
        z = act.Phi @ z + (act.G0 + act.G1)[:, 0] * 1.0
    assert (act.C_y @ z).item() == pytest.approx(1 / default_cfg.structure.lumped.stiffness_N_per_m,
                                                 rel=1e-9)


def test_hysteretic_plant_converges_under_substep_refinement():
    """Default (rate-dependent, hysteretic) plant, a 500 Hz drive: the sampled
    displacement converges as the integration step is refined. First order: the HEM
    fractions advance with the end-of-step field (measured 1.5e-7, 7.8e-8, 3.9e-8 m
    against 16 substeps, on a 32 um peak-to-peak response)."""
    def run(m):
        cfg = variant(protocol={"magnetization": None}, numerics={"substeps": m})
        act = Actuator(cfg, quantize=False)
        u = 0.8 * np.sin(2 * np.pi * 500 * act.dt * np.arange(100))
        return act.simulate(u)["y"]
    ref = run(16)
    errs = [np.max(np.abs(run(m) - ref)) for m in (1, 2, 4)]
    print(f"\nhysteretic plant, 500 Hz, substeps 1, 2, 4 against 16: "
          f"{[f'{e:.2e} m' for e in errs]} on {np.ptp(ref):.2e} m peak to peak")
    assert errs[0] / errs[1] > 1.6 and errs[1] / errs[2] > 1.6
    assert errs[0] < 0.01 * np.ptp(ref)


FULL_ROD = {"structure": {"rod": {"modes": None}}}      # every finite-element state


def test_rod_first_mode_near_4kHz_and_mesh_converged():
    cfg = variant("oty77-rod.yaml", **FULL_ROD)
    ss = structure_state_space(cfg)
    assert 3.8e3 <= first_mode_Hz(ss) <= 4.3e3
    f = np.linspace(500, 8000, 751)
    G = np.abs(ss.frequency_response(f))
    peak = f[np.argmax(G)]
    assert 3.8e3 <= peak <= 4.3e3 and G.max() > 2 * static_compliance(ss)
    fine = cfg.structure.rod.model_copy(update={"n_elements": 80})
    assert first_mode_Hz(rod_state_space(fine, 0.1, 1.27e-4)) == pytest.approx(first_mode_Hz(ss),
                                                                              rel=1e-3)


def test_rod_statics_match_a_clamped_bar():
    cfg = variant("oty77-rod.yaml", **FULL_ROD)
    rod = cfg.structure.rod
    ss = structure_state_space(cfg)
    assert static_compliance(ss) == pytest.approx(
        cfg.geometry.length_m / (rod.youngs_modulus_Pa * cfg.geometry.area_m2), rel=1e-9)
    # without tip mass and damping the first mode is the quarter wave c/(4 l)
    bare = rod.model_copy(update={"tip_mass_kg": 0.0, "damping_Pa_s": 0.0, "n_elements": 80})
    c = np.sqrt(rod.youngs_modulus_Pa / rod.density_kg_per_m3)
    assert first_mode_Hz(rod_state_space(bare, 0.1, 1.27e-4)) == pytest.approx(c / 0.4, rel=1e-3)


def test_reduced_rod_converges_to_the_finite_element_rod():
    """The design model's reduction (structure.rod.modes): exact statics and first mode,
    frequency response converging to the full FE rod's as modes are added."""
    full = structure_state_space(variant("oty77-rod.yaml", **FULL_ROD))
    f = np.linspace(0.0, 5e3, 501)                      # up to the rig's Nyquist frequency
    G = full.frequency_response(f)
    errs = []
    for m in (1, 2, 3, 4):
        red = structure_state_space(variant("oty77-rod.yaml",
                                            structure={"rod": {"modes": m}}))
        assert red.n == 2 * (m + 1)
        assert static_compliance(red) == pytest.approx(static_compliance(full), rel=1e-12)
        assert first_mode_Hz(red) == pytest.approx(first_mode_Hz(full), rel=1e-12)
        errs.append(np.max(np.abs(red.frequency_response(f) / G - 1)))
    print(f"\nreduced rod, 0-5 kHz, max relative error for 1-4 modes: "
          f"{[f'{e:.1e}' for e in errs]}")
    assert all(a > 5 * b for a, b in zip(errs, errs[1:]))
    assert errs[1] < 1e-4                               # the design model's 2 modes


def test_rod_plant_simulates(default_cfg):
    cfg = variant("oty77-rod.yaml", protocol={"magnetization": None})
    act = Actuator(cfg)
    res = act.simulate(0.5 * np.sin(2 * np.pi * 200 * act.dt * np.arange(200)))
    assert np.all(np.isfinite(res["y"])) and 5e-6 < np.ptp(res["y"]) < 2e-4


def test_field_window_freezes_kernels_without_changing_results():
    runs = {}
    for name, window in (("all", None), ("window", [5e3, 75e3])):
        cfg = variant(material={"grid": {"field_window_A_per_m": window}},
                      protocol={"magnetization": {"frequency_Hz": 20.0, "amplitude_V": 1.0,
                                                  "cycles": 0.5}})
        act = Actuator(cfg)
        from hysteresis_ocp.plant.protocol import run_drive
        runs[name] = (act.hem.n, run_drive(act, 0.8 * np.sin(2 * np.pi * 300 * act.dt
                                                             * np.arange(300))))
    assert runs["window"][0] < runs["all"][0] / 2         # 85 of 256 kernels stay states
    y_all, y_win = runs["all"][1]["y"], runs["window"][1]["y"]
    assert np.max(np.abs(y_all - y_win)) <= 1e-9 * np.ptp(y_all)


def test_leaving_the_field_window_is_an_error():
    from hysteresis_ocp.plant.actuator import ModelRangeError
    cfg = variant(material={"grid": {"field_window_A_per_m": [30e3, 50e3]}},
                  protocol={"magnetization": None})
    act = Actuator(cfg)
    with pytest.raises(ModelRangeError, match=r"field_window_A_per_m \[3e\+04, 5e\+04\]"):
        act.simulate(np.full(50, 1.0))
    # the run that left it is named: here the 1 V magnetization half cycle (4.6 A)
    from hysteresis_ocp.plant.protocol import prepare
    cfg = variant(material={"grid": {"n_coercive": 2, "n_interaction": 8,
                                     "field_window_A_per_m": [30e3, 50e3]}})
    with pytest.raises(ModelRangeError, match=r"^the magnetization protocol \(protocol\.magnetization\): "
                       ".* the field reached"):
        prepare(Actuator(cfg), cache=False)


def test_a_run_with_non_finite_values_is_an_error_not_a_result():
    """A config built in code skips validation; a NaN in it must not come out as a run.
    A NaN command is refused too (the DAC's clamp would turn it into full scale)."""
    from hysteresis_ocp.plant.actuator import ModelRangeError
    cfg = variant(material={"grid": {"n_coercive": 2, "n_interaction": 8}},
                  protocol={"magnetization": None})
    u = np.full(20, 0.5)
    Actuator(cfg).simulate(u)
    broken = cfg.model_copy(update={"force": cfg.force.model_copy(update={"a1_N_per_A_m": np.nan})})
    with pytest.raises(ModelRangeError, match="non-finite values of .*y"):
        Actuator(broken).simulate(u)
    u[7] = np.nan
    with pytest.raises(ModelRangeError, match="sample 7"):
        Actuator(cfg).simulate(u)


def test_unsolved_coil_flux_balance_is_an_error_not_a_result():
    """The sharp kernel pins the field at kernel flips; too few coil iterations leave the
    flux balance unsolved, which the simulator refuses; enough iterations solve it, and
    more change nothing."""
    from hysteresis_ocp.plant.actuator import COIL_RESIDUAL_LIMIT, CoilSolveError

    def run(iterations):
        cfg = variant(material={"smoothing_width_A_per_m": None},
                      protocol={"magnetization": None},
                      numerics={"coil_newton_iterations": iterations})
        act = Actuator(cfg)
        return act.simulate(1.5 * np.sin(2 * np.pi * 300 * act.dt * np.arange(100)))

    with pytest.raises(CoilSolveError, match="numerics.coil_newton_iterations = 2"):
        run(2)
    solved, more = run(30), run(60)
    assert np.max(solved["coil_residual"]) <= COIL_RESIDUAL_LIMIT
    assert np.max(np.abs(solved["y"] - more["y"])) <= 1e-6 * np.ptp(more["y"])


def test_smooth_default_solves_the_coil_to_its_tolerance(default_cfg):
    act = Actuator(variant(protocol={"magnetization": None}))
    res = act.simulate(1.5 * np.sin(2 * np.pi * 1000 * act.dt * np.arange(60)))
    assert np.max(res["coil_residual"]) < 1e-4       # RESIDUAL_TOL 1e-6 up to rounding


def test_coil_solve_does_not_cycle_where_the_slope_jumps(default_cfg):
    """A magnetization whose slope rises 7-20x across a narrow band (a heavy kernel flip,
    as on coarse grids). In these cases the earlier rule (Newton whenever it stays inside
    the bracket) cycled between two points on either side of the root and stopped
    2.7e4-1.1e5 A/m short after 30 iterations; the safeguarded iteration reaches it."""
    import casadi as ca
    from hysteresis_ocp.plant.coil import CoilModel, CoilParameters

    act = Actuator(variant(protocol={"magnetization": None}))
    coil, h = CoilModel(CoilParameters.from_config(act.cfg), act.hem.kernel.eta), act.h
    cases = [  # flip amplitude A (A/m), width w (A/m), centre H0 (A/m), current (A), V
        (2e4, 1e3, 30e3, -1.0, -100.0), (2e4, 1e3, 35e3, 0.0, -60.0),
        (2e4, 1e3, 45e3, -1.0, 110.0), (6e4, 1e3, 30e3, 0.0, -100.0),
        (6e4, 3e3, 35e3, 1.0, -140.0)]
    for A, w, H0, i_k, v_mean in cases:
        def update(x, H, dt, A=A, w=w, H0=H0):
            t = ca.tanh((H - H0) / w)
            return x, 3.3 * H + A * t, 3.3 + A / w * (1 - t ** 2)
        H_k = coil.field(i_k)
        M_k = float(update(None, H_k, h)[1])
        lam_k = coil.flux(H_k, M_k)
        H, _, M, r = coil.solve_field(ca.DM(lam_k), ca.DM(i_k), ca.DM(M_k), ca.DM(v_mean), h,
                                      ca.DM([0.5]), update, 30)
        balance = float(coil.flux_residual(lam_k, i_k, v_mean, h, H, M))
        assert abs(balance) < 1e-6 and abs(float(r)) < 1e-6, (A, w, H0, i_k, v_mean, balance)


def test_first_row_is_measured_like_the_others():
    """Row 0 of a run is what the ADCs read of the initial state: quantized like every
    later row (it was the exact displacement and current before)."""
    from hysteresis_ocp.plant import chain
    act = Actuator(variant(protocol={"magnetization": None}))
    res = act.simulate(0.2 * np.ones(3))
    rig = act.cfg.rig
    steps = {"y_meas": chain.lsb(rig.adc) * rig.probe.m_per_V / rig.signal_amplifier.gain_V_per_V,
             "i_meas": chain.lsb(rig.adc) * rig.current_monitor.A_per_V}
    assert abs(res["y"][0]) > 1e-7                       # a displacement the ADC must round
    for name, step in steps.items():
        counts = res[name] / step
        assert np.allclose(counts, np.round(counts), rtol=0, atol=1e-6), (name, counts)


def test_early_exit_of_the_coil_iteration_changes_nothing():
    """The compiled step skips coil iterations once the residual is below tolerance or
    as small as rounding allows (a sharp kernel: one ulp of H moves it by more than the
    tolerance). The same step written in SX runs every iteration; both give the same run,
    including where the residual stalls above the tolerance."""
    import casadi as ca
    from hysteresis_ocp.plant.coil import RESIDUAL_TOL

    cfg = variant(material={"smoothing_width_A_per_m": None,
                            "grid": {"n_coercive": 4, "n_interaction": 16}},
                  protocol={"magnetization": None})
    act = Actuator(cfg)
    u = 1.5 * np.sin(2 * np.pi * 300 * act.dt * np.arange(120))
    fast = act.simulate(u, noise=np.zeros((2, u.size)), keep_states=True)
    s, v, nz = ca.SX.sym("s", act.layout.size), ca.SX.sym("u"), ca.SX.sym("n", 2)
    every = ca.Function("every", [s, v, nz], list(act.step_expr(s, v, nz)))
    S, Y = every.mapaccum(u.size)(act.initial_state(), u.reshape(1, -1), np.zeros((2, u.size)))
    S, Y = np.array(S), np.array(Y)
    residual = fast["coil_residual"][1:]
    assert np.mean(residual > RESIDUAL_TOL) > 0.02          # stalled steps are exercised
    assert np.allclose(Y[-1], residual, rtol=1e-6, atol=1e-9)
    assert np.max(np.abs(S - fast.states[:, 1:]), axis=1).max() <= 1e-9 * np.abs(S).max()


def test_a_run_is_bitwise_the_step_function_mapped_over_it():
    """simulate() (runs of power-of-two lengths, codegen.Accumulator) against one
    mapaccum of the compiled step over the whole drive, with sensor noise on."""
    act = Actuator(variant(rig={"noise": {"displacement_V_rms": 1e-3, "current_V_rms": 1e-3,
                                          "seed": 4}}))
    n = 1300
    u = 0.8 * np.sin(2 * np.pi * 400 * act.dt * np.arange(n))
    noise = act.noise(n)
    s0 = act.initial_state()
    res = act.simulate(u, s0=s0, noise=noise, keep_states=True)
    S, Y = (np.array(v) for v in act.step_function.mapaccum(n)(s0, u[None, :], noise,
                                                                 np.zeros((1, n))))
    assert np.array_equal(res.states[:, 1:], S) and np.array_equal(res.state, S[:, -1])
    assert np.array_equal(res["y_meas"][1:], Y[OUTPUTS.index("y_meas")])
    assert np.array_equal(res["i"][1:], Y[OUTPUTS.index("i")])


def test_a_run_of_no_samples_returns_the_initial_state():
    act = Actuator(variant(protocol={"magnetization": None}))
    s0 = act.initial_state()
    for keep in (False, True):
        res = act.simulate(np.zeros(0), s0=s0, keep_states=keep)
        assert np.array_equal(res.state, s0) and res.t.size == 1
        assert res["y"].size == 1 and (not keep or res.states.shape == (s0.size, 1))
