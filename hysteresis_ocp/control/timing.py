"""Real-time feasibility: what a controller's law costs per sample (or per update)
against the time it has.

A controller's ``command`` (``Controller.command``) is built as a standalone CasADi
Function, as the loop builds it (``ClosedLoop.step_function``: the controller's own
compiled parts, such as the inverse compensator's, compiled as there), and called on a
run's recorded inputs, sample after sample, its own state carried from call to call as
in the loop. Each call is timed in CPU time of the calling thread
(``time.thread_time_ns``), through the Function's buffer (no conversion of its
arguments inside the timed part). A controller that updates every M samples
(``Controller.update_interval``) has the sum of its M calls per update and M sample
periods for it. The figures include the clock's own cost (``clock_us``, reported
beside them), so they are upper bounds.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from .closed_loop import ClosedLoopResult, preview_window
from .controllers import Controller
from .pi import PIGains

#: the percentile of the time per update that decides "real time" (a hard deadline is
#: missed by the slow calls, not the median ones)
PERCENTILE = 99.0


@dataclass(frozen=True)
class CommandTiming:
    """A controller's measured compute against its period (s; ``as_record`` in us).

    Parameters
    ----------
    controller : its name.
    median_s, high_s : CPU time per update: median and ``PERCENTILE``-th percentile.
    period_s : the time available per update: dt x ``update_interval``.
    update_interval : samples per update.
    updates : updates timed (all repeats together).
    clock_s : the median of an empty timed region (included in the figures).
    """

    controller: str
    median_s: float
    high_s: float
    period_s: float
    update_interval: int
    updates: int
    clock_s: float

    @property
    def real_time(self) -> bool:
        """The high percentile fits the period."""
        return self.high_s < self.period_s

    def as_record(self) -> dict:
        """The figures in microseconds, as the sweep's records and tables hold them."""
        d = asdict(self)
        return {"compute_us": 1e6 * d["median_s"], f"compute_p{PERCENTILE:g}_us": 1e6 * d["high_s"],
                "period_us": 1e6 * d["period_s"], "real_time": self.real_time,
                "update_interval": self.update_interval, "updates": self.updates,
                "clock_us": 1e6 * d["clock_s"]}


def command_function(law: Controller, model, dt: float) -> ca.Function:
    """controller_command(y_star, y_next, y_meas, u_ff, state, gains) -> (u, e,
    state_next, flag): one sample of ``law`` with its design ``model``, as in the loop."""
    P, nc = law.preview(model), law.state_size(model)
    y_star, y_next = ca.MX.sym("y_star"), ca.MX.sym("y_next", P)
    y_meas, u_ff = ca.MX.sym("y_meas"), ca.MX.sym("u_ff")
    state, gains = ca.MX.sym("state", nc), ca.MX.sym("gains", 2)
    inputs = [y_star, y_next, y_meas, u_ff, state, gains]
    names = ["y_star", "y_next", "y_meas", "u_ff", "state", "gains"]
    extra = {}
    if law.schedule_size(model):         # a time-varying law's column of the sample
        extra["schedule"] = ca.MX.sym("schedule", law.schedule_size(model))
        inputs.append(extra["schedule"])
        names.append("schedule")
    u, e, state_next, flag = law.command(y_star, y_next, y_meas, u_ff, state,
                                         PIGains(gains[0], gains[1]), dt, model, **extra)
    return ca.Function("controller_command", inputs,
                       [u, e, state_next, flag if isinstance(flag, ca.MX) else ca.MX(flag)],
                       names, ["u", "e", "state_next", "flag"])


def time_command(law: Controller, model, result: ClosedLoopResult, dt: float,
                 online: bool = False, repeats: int = 3) -> CommandTiming:
    """Time ``law``'s command (``command_function``) on the inputs ``result`` recorded
    (the output fed back about and its preview, as ``ClosedLoop.run(online=)`` gave
    them, the measurement, the feedforward, the gains), ``repeats`` passes over the
    run after one untimed pass (a loop running in real time is warm), each from the
    controller's initial state."""
    f = command_function(law, model, dt)
    target = np.asarray(result["y_meas_nominal"], float)
    n = target.size - 1
    args = [np.ascontiguousarray(a, float) for a in (
        target[:-1].reshape(-1, 1), preview_window(target, law.preview(model), online).T,
        np.asarray(result["y_meas"], float)[:-1].reshape(-1, 1),
        np.asarray(result["u_ff"], float)[:-1].reshape(-1, 1))]
    if law.schedule_size(model):
        if result.schedule is None:
            raise ValueError(f"time_command: controller {law.name}'s run kept no schedule")
        args.append(np.ascontiguousarray(result.schedule.T))
    gains = np.array([result.gains.K_P_V_per_m, result.gains.K_I_V_per_m_s], float)
    outs = [np.empty(f.numel_out(j)) for j in range(4)]
    buf, evaluate = f.buffer()
    for j in range(4):
        buf.set_res(j, memoryview(outs[j]))
    buf.set_arg(5, memoryview(gains))
    clock = [_empty_region() for _ in range(200)]
    per_call = np.empty((repeats + 1, n))
    for rep in range(repeats + 1):            # the first pass warms the caches, untimed
        state = np.array(law.initial_state(model), float)
        buf.set_arg(4, memoryview(state))
        for k in range(n):
            for j, a in zip((0, 1, 2, 3, 6), args):
                buf.set_arg(j, memoryview(a[k]))
            t0 = time.thread_time_ns()
            evaluate()
            per_call[rep, k] = time.thread_time_ns() - t0
            if buf.ret() != 0:
                raise RuntimeError(f"controller {law.name}: its command failed at sample {k}")
            state[:] = outs[2]
    per_call = per_call[1:]
    M = law.update_interval(model)
    whole = (n // M) * M
    updates = per_call[:, :whole].reshape(repeats, -1, M).sum(axis=2).ravel() * 1e-9
    if updates.size == 0:
        raise ValueError(f"time_command: a run of {n} samples has no whole update of {M}")
    return CommandTiming(law.name, float(np.median(updates)),
                         float(np.percentile(updates, PERCENTILE)), dt * M, M, updates.size,
                         float(np.median(clock)) * 1e-9)


def _empty_region() -> int:
    t0 = time.thread_time_ns()
    return time.thread_time_ns() - t0
