"""control.timing: the Function it times is the loop's command, replayed on a run's
inputs; an update of M samples sums M calls against M sample periods. (What the times
are is measured by the sweep and printed, never asserted.)"""
from dataclasses import dataclass

import numpy as np
import pytest

from conftest import variant
from hysteresis_ocp.control import ClosedLoop
from hysteresis_ocp.control.closed_loop import preview_window
from hysteresis_ocp.control.controllers import CONTROLLERS, Controller
from hysteresis_ocp.control.timing import PERCENTILE, command_function, time_command
from hysteresis_ocp.plant import build_plant

SMALL = dict(material={"grid": {"n_coercive": 2, "n_interaction": 8}},
             protocol={"magnetization": None}, numerics={"substeps": 1})


@pytest.fixture(scope="module")
def loop_and_design():
    cfg = variant(**SMALL)
    return ClosedLoop(build_plant(cfg)), build_plant(cfg)


@pytest.mark.parametrize("name", ["pi", "inverse_pi"])
def test_the_timed_function_replays_the_loops_commands(loop_and_design, name):
    """Evaluated on the run's recorded output fed back about, measurement and feedforward,
    its state carried from call to call, the standalone command gives the loop's u_k."""
    loop, design = loop_and_design
    law = CONTROLLERS[name]
    n = 120
    r = 5e-6 * np.sin(2 * np.pi * 300 * loop.dt * np.arange(n + 1))
    res = loop.run(r, controller=name, **({"design": design} if law.needs_model else {}))
    model = loop.model_for(law, design)[0] if law.needs_model else None
    f = command_function(law, model, loop.dt)
    state = law.initial_state(model)
    window = preview_window(res["y_meas_nominal"], law.preview(model))
    gains = [res.gains.K_P_V_per_m, res.gains.K_I_V_per_m_s]
    u = []
    for k in range(n):
        out = f(res["y_meas_nominal"][k], window[:, k], res["y_meas"][k], 0.0, state, gains)
        u.append(float(out[0]))
        state = np.array(out[2]).ravel()
    np.testing.assert_allclose(u, res["u"][:-1], rtol=1e-12, atol=1e-12)
    t = time_command(law, model, res, loop.dt, repeats=2)
    assert t.updates == 2 * n and t.period_s == loop.dt
    assert 0 < t.clock_s and t.median_s <= t.high_s
    rec = t.as_record()
    assert rec["real_time"] == (rec[f"compute_p{PERCENTILE:g}_us"] < rec["period_us"])


@dataclass(frozen=True)
class EveryFour(Controller):
    def update_interval(self, model) -> int:
        return 4


def test_an_update_of_m_samples_has_m_periods(loop_and_design):
    loop, _ = loop_and_design
    law = EveryFour("every_four", "PI updated every 4", feedforward=False, feedback=True)
    r = np.zeros(43)
    res = loop.run(r, controller="pi")
    t = time_command(law, None, res, loop.dt, repeats=3)
    assert t.update_interval == 4 and t.period_s == 4 * loop.dt
    assert t.updates == 3 * (42 // 4)
