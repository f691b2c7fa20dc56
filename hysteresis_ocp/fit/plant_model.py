"""The fit model of any plant type: the plant itself, driven by the recorded DAC command.

For a plant type without a field-driven model of its own (``fit.model`` is the
magnetostrictive actuator's), the model of a recording is the config's plant
(``plant.build_plant``: the same CasADi step the simulator, the optimizer and the
closed loop run) after its protocol, driven by the recording's DAC command: what its
sensor chain reports, noise-free and unquantized (the recorded command is already on the
DAC's grid), and, where the plant has a current monitor (output ``i_meas``) and the
recording a current, what the monitor reports. Nothing of the plant's equations is
written here. The parameters enter through the config: each evaluation builds the plant
of the config with the trial values (the HEM is shared within the process while the
material is unchanged, ``plant.base.shared_hem``) and runs the protocol and the drives
again; the Jacobian is the central difference of those simulations in the fit
coordinates (step ``FD_STEP``; tests compare it with smaller steps).

Residual channels per recording: the displacement (with one offset per recording, as
``fit.estimate``'s) and the measured current, each divided by its noise level.
"""
from __future__ import annotations

import numpy as np

from ..config.schema import PlantConfig
from ..errors import InputError
from ..plant import PLANTS, build_plant
from .data import Recording
from .estimate import Problem, _Rec
from .params import Parameters

FD_STEP = 1e-4          # central-difference step in fit coordinates (0.01 % in a log one)


def protocol_state(plant) -> np.ndarray:
    """The plant's state after its protocol, run noise-free (the model of a recording
    is noise-free; ``plant.protocol.prepare`` would draw the config's noise)."""
    u = plant.protocol_voltage()
    s0 = plant.initial_state()
    if u.size == 0:
        return s0
    return plant.simulate(u, s0=s0, noise=np.zeros((2, u.size))).state


class PlantProblem(Problem):
    """The least squares of ``names`` (keys of the plant type's ``Plant.fittable``) of
    ``cfg`` on recordings with a DAC command (column V_dac_V): as
    :class:`~hysteresis_ocp.fit.estimate.Problem`, the model the plant itself.

    ``use_current``: fit the current monitor's channel too (if the plant has one)."""

    second_channel = ("current", "A")

    def __init__(self, cfg: PlantConfig, names: list[str], recordings: list[Recording],
                 skip_s: float = 0.0, use_current: bool = True):
        self.params = Parameters(cfg, names)
        self.cfg = cfg
        self.use_voltage = False            # no flux-balance voltage residual here
        has_current = "i_meas" in PLANTS[cfg.type].outputs
        self.use_current = use_current and has_current
        for n, s in zip(self.params.names, self.params.specs):
            if s.voltage_only and not self.use_current:
                raise InputError(f"params {n}: changes only the electrical side, which this "
                                 "fit does not see without the current channel")
        self.recs = []
        for r in recordings:
            if r.V_dac is None:
                raise InputError(f"{r.path}: a {cfg.type} fit is driven by the DAC command "
                                 f"(column V_dac_V); has {', '.join(r.columns.values())}")
            mask_y = r.t >= skip_s
            if mask_y.sum() < 2:
                raise InputError(f"skip_s {skip_s:g}: leaves fewer than 2 samples of {r.path}")
            mask_i = mask_y if self.use_current else None
            scale_y = max(float(np.ptp(r.y[mask_y])), 1e-12)
            scale_i = max(float(np.ptp(r.i[mask_y])), 1e-12) if mask_i is not None else None
            self.recs.append(_Rec(r, None, mask_y, mask_i, scale_y, scale_i))
        self._count()

    def simulate(self, p) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per recording (measured displacement, current residual) of the plant at fit
        coordinates p: the displacement in m as the sensor chain reports it, and the
        modelled minus the recorded current (A; empty without the current channel)."""
        plant = build_plant(self.params.config(p, "<fit>"), quantize=False, compiled=False)
        s0 = protocol_state(plant)
        out = []
        for r in self.recs:
            V = r.rec.V_dac
            sim = plant.simulate(V, s0=s0, noise=np.zeros((2, V.size)))
            i = (sim["i_meas"] - r.rec.i) if r.mask_V is not None else np.zeros(0)
            out.append((np.asarray(sim["y_meas"], float), np.asarray(i, float)))
        return out

    def _outputs(self, p, jacobian: bool):
        base = self.simulate(p)
        if not jacobian:
            return base
        cols = []
        for j in range(self.n_p):
            dp = np.zeros(self.n_p)
            dp[j] = FD_STEP
            plus, minus = self.simulate(p + dp), self.simulate(p - dp)
            cols.append([((a[0] - b[0]) / (2 * FD_STEP), (a[1] - b[1]) / (2 * FD_STEP))
                         for a, b in zip(plus, minus)])
        out = []
        for k, (y, ri) in enumerate(base):
            Jy = np.column_stack([c[k][0] for c in cols]) if cols else np.zeros((y.size, 0))
            Ji = np.column_stack([c[k][1] for c in cols]) if cols else np.zeros((ri.size, 0))
            out.append((y, ri, Jy, Ji))
        return out


# plant types with a fit model of their own, driven by the recorded current (fit.model)
FIELD_DRIVEN = ("magnetostrictive",)


def make_problem(cfg: PlantConfig, names: list[str], recordings: list[Recording],
                 skip_s: float = 0.0, displacement_only: bool = False) -> Problem:
    """The least-squares problem ``hocp fit --params`` poses for the config's plant type:
    the magnetostrictive actuator's field-driven model (``displacement_only``: without
    the current-voltage loop), else the plant driven by the DAC command
    (``displacement_only``: without the current channel)."""
    if cfg.type in FIELD_DRIVEN:
        return Problem(cfg, names, recordings, skip_s=skip_s, use_voltage=not displacement_only)
    return PlantProblem(cfg, names, recordings, skip_s=skip_s, use_current=not displacement_only)


__all__ = ["FD_STEP", "FIELD_DRIVEN", "PlantProblem", "make_problem", "protocol_state"]
