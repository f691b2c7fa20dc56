"""The controllers that run on the rig, as objects found by name.

A controller says what the loop of :class:`~hysteresis_ocp.control.closed_loop.ClosedLoop`
plays and closes: whether it plays an optimal feedforward u* (so it needs a solve),
whether it closes a feedback, about what, and by which law (``Controller.law``: the PI
law (26) unless a subclass says otherwise). The CLI (``hocp track --controller``),
experiment files (``controllers:``) and the sweep find them here by name; a new one is a
module that calls :func:`register` (docs/extending.md).

==============  =========================================================================
``pi``          the discrete PI law (26) on reference minus measurement
``open_loop``   the optimal input u* alone
``hybrid``      u* plus the PI perturbation (33)-(34) about the nominal predicted measurement
``inverse_pi``  the design model's inverse compensator with a PI around it (``inverse_pi``)
``mpc``         receding-horizon control on the design model with an observer (``mpc``)
``hybrid_ltv``  u* plus an LTV LQG perturbation feedback designed along the optimal
                trajectory (``hybrid_ltv``)
``hybrid_mpc``  u* plus receding-horizon control of the deviation from the nominal (``hybrid_mpc``)
==============  =========================================================================
"""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import InputError
import numpy as np

from .pi import ZERO, PIGains, loop_sample, pi_update


@dataclass(frozen=True)
class Controller:
    """A control law of the loop u_k = u*_k + (feedback of e_k) (closed_loop's one step).

    Parameters
    ----------
    name : the name it is found by (CLI, YAML); a CLI may write it with "-" for "_".
    label : how tables and figures name it.
    feedforward : plays an optimal open-loop input u*; then it needs a solve.
    feedback : closes the PI loop; without it the gains are zero.
    """

    name: str
    label: str
    feedforward: bool
    feedback: bool

    def gains(self, gains: PIGains) -> PIGains:
        """The gains the loop runs with: ``gains``, or none without feedback."""
        return gains if self.feedback else ZERO

    @property
    def perturbation(self) -> bool:
        """Its feedback is a perturbation loop about a feedforward's nominal trajectory:
        it runs with ``control.hybrid``'s gains (``PIGains.from_config``)."""
        return self.feedforward and self.feedback

    def config_gains(self, cfg) -> PIGains:
        """The gains it runs with by the config ``cfg``: ``control.pi``'s, a perturbation
        loop's ``control.hybrid`` (default ``control.pi``'s), none without feedback."""
        return self.gains(PIGains.from_config(cfg, self.perturbation))

    def feedback_about(self, nominal_given: bool) -> str | None:
        """What the feedback subtracts the measurement from: the reference, the nominal
        predicted measurement (``y_meas_nominal_m``, when given), or None (no feedback)."""
        if not self.feedback:
            return None
        return "y_meas_nominal_m" if self.feedforward and nominal_given else "reference"

    #: runs a model of the plant inside (the design model, ``ClosedLoop.run(design=)``)
    needs_model = False

    def model_of(self, design):
        """What ``command`` needs of the design model (None: nothing)."""
        return None

    def model_key(self, model) -> str:
        """What distinguishes one model of a design from another (its loop is compiled
        once per design and key)."""
        return ""

    def state_size(self, model) -> int:
        """The size of the controller's own state (the PI law's: its integral)."""
        return 1

    def preview(self, model) -> int:
        """How many samples ahead of t_k ``command`` reads the output fed back about
        (``y_next`` = y*_k+1..y*_k+P, a column of P values; 1: one value, y*_k+1)."""
        return 1

    def update_interval(self, model) -> int:
        """Samples per update of the command: 1 (every sample), or M for a law that
        computes every M samples and holds its result between (its compute then has M
        sample periods; ``control.timing``)."""
        return 1

    def initial_state(self, model) -> np.ndarray:
        """The controller's state at the start of the drive."""
        return np.zeros(self.state_size(model))

    def schedule_size(self, model) -> int:
        """How many values per sample ``command`` reads of a schedule computed before the
        run (``schedule``; 0: none, ``command`` is called without one)."""
        return 0

    def schedule(self, model, u_ff, y_nominal, reference) -> np.ndarray:
        """(schedule_size, n) values fed to ``command`` at samples 0..n-1 (``schedule=``, a
        column per sample): what a time-varying law designs offline from the feedforward
        u*_0..u*_n-1, the output fed back about y*_0..y*_n and the reference r_0..r_n."""
        return np.zeros((0, np.size(u_ff)))

    def command(self, y_star, y_next, y_meas, u_ff, state, gains: PIGains, dt: float, model):
        """One sample of the loop: (u_k, e_k, state_k+1, flag_k) as CasADi expressions,
        from the output fed back about at t_k (``y_star``) and ahead of it (``y_next``,
        ``preview`` samples: y*_k+1..y*_k+P), the measurement, the feedforward and the controller's state;
        ``flag_k`` is 0, or 1 where the controller could not do what it computes (an
        inversion at a bound): the run counts those samples. A controller with a
        schedule (``schedule_size`` > 0) gets its column of the sample as ``schedule=``.
        Default: ``pi.loop_sample`` with this controller's ``law``, never flagged."""
        u, e, state_next = loop_sample(y_star, y_meas, state, u_ff, gains, dt, self.law)
        return u, e, state_next, 0

    def describe_gains(self, gains: PIGains, length_m: float, model=None) -> dict:
        """The gains for summaries and records, with their units; ``model``: what the
        controller runs of the design model (``model_of``), for one whose settings are
        there."""
        return gains.as_dict(length_m)

    def law(self, e, state, gains: PIGains, dt: float):
        """The feedback of one sample: (u_fb_k, state_k+1) from the error e_k (m) and the
        controller's state (one value, V), as CasADi expressions of ``gains`` (SI) and the
        sample period ``dt`` (s). Default: the PI law (26), the state its integral."""
        return pi_update(e, state, gains, dt)

    @property
    def exportable(self) -> bool:
        """Its loop is ``pi.loop_sample`` with its ``law`` on a one-value state and no
        model inside: what ``hocp export`` writes as C."""
        kind = type(self)
        return kind.command is Controller.command and not self.needs_model

    @property
    def law_key(self) -> str:
        """Controllers whose ``law`` and ``command`` are the same share one compiled loop
        (a subclass: per instance, its fields included)."""
        kind = type(self)
        plain = kind.law is Controller.law and kind.command is Controller.command
        return "pi" if plain else f"{kind.__module__}.{kind.__qualname__}:{self!r}"


CONTROLLERS: dict[str, Controller] = {}


def register(controller: Controller) -> Controller:
    """Make ``controller`` available by its name."""
    CONTROLLERS[controller.name] = controller
    return controller


def controller(name: str, argument: str = "controller") -> Controller:
    """The controller called ``name`` ("-" read as "_"); an InputError names the known
    ones."""
    key = str(name).replace("-", "_")
    if key not in CONTROLLERS:
        raise InputError(f"{argument} {name!r}: must be one of {', '.join(CONTROLLERS)}")
    return CONTROLLERS[key]


PI = register(Controller("pi", "PI", feedforward=False, feedback=True))
OPEN_LOOP = register(Controller("open_loop", "open-loop optimal", feedforward=True, feedback=False))
HYBRID = register(Controller("hybrid", "optimal + PI perturbation", feedforward=True, feedback=True))
