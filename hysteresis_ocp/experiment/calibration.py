"""Identification in the operating regime: the design model calibrated on the rig's
response to the design's own optimal input, before the input is solved again.

The paper identified its parameters "for operating regimes used in the control design"
(Section 3.4): minor loops about the biased operating point the tracking runs at. A
smoothed kernel on a coarse grid cannot take the sharp loop of a rig everywhere
(docs/fit.md), so what fits best depends on the drive it is fitted to; fitted to
symmetric characterization loops, the displacement scale comes out where the tracking
needs it least (docs/fit.md, "The displacement scale alone"). Here the drive is the one
the controllers apply: the uncalibrated design's optimal input, played open loop on the
rig and recorded as a rig records it (measured current and displacement, DAC command).
Nothing here reads the rig's parameters or a tracking error: only the recording.

Two methods:

* ``output_scale`` (default; ``fit.scale``): the design model, driven by the recorded DAC
  command, with its output (the force coefficients of eq. 11) scaled by the least-squares
  ratio of the recorded displacement to the model's noise-free measurement (plus an
  offset). The displacement is exactly proportional to that scale, so the fit is
  closed-form and exact on the design model itself, and it sees the whole chain the
  optimizer uses: amplifier, electrical side, material, structure, sensor.
* ``fit``: ``hocp fit``'s least squares (``fit.fit``) of any ``params``: for the
  magnetostrictive actuator driven by the recorded current (its model interpolates the
  current between samples, which biases it at high frequency: on the design model
  itself, the displacement scale comes out 0.3 % high at 700 Hz and 0.7 % at 1 kHz;
  docs/experiments.md); for another plant type its own plant driven by the recorded DAC
  command (``fit.plant_model``).

Command-line equivalent (docs/experiments.md, "Calibrated in the operating regime"):
``hocp solve`` -> ``hocp simulate --plant RIG --input control.csv`` (or the real rig)
-> ``hocp fit simulate.csv --scale`` (``output_scale``) or ``--params ... --no-voltage``
(``fit``) -> ``hocp solve --config fitted.yaml``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config.schema import PlantConfig
from ..control.closed_loop import ClosedLoopResult
from ..fit import SCALE_PARAMS, FitResult, Recording, fit
from ..fit.plant_model import make_problem
from ..fit.scale import ScaleFit, fit_scale
from ..plant import Plant

DEFAULT_PARAMS = SCALE_PARAMS


@dataclass
class ScaleCalibration:
    """The design's force coefficients scaled to the recording (method ``output_scale``,
    ``fit.scale``)."""

    design: PlantConfig          # the design with the scaled coefficients
    result: ScaleFit

    def summary(self) -> dict:
        """JSON-ready, in the form of ``Calibration.summary``."""
        r = self.result
        lo, hi = r.ci95
        return {"method": "output_scale", "status": "closed form", "success": True,
                "evaluations": 1, "seconds": r.seconds, "scale": r.scale,
                "scale_ci95": [lo, hi], "r2": r.r2,
                "params": {k: {"start": v, "value": r.values[k], "ci95": sorted([v * lo, v * hi])}
                           for k, v in r.start.items()},
                "recordings": [{"samples": r.samples[0], "offset_m": r.offsets_m[0],
                                "displacement_rms_error_m": r.rms_error_m[0]}]}


def output_scale(design: PlantConfig, run: ClosedLoopResult,
                 actuator: Plant | None = None, state0=None) -> ScaleCalibration:
    """Method ``output_scale`` on an open-loop run (``fit.scale.fit_scale`` on its DAC
    command and measured displacement): ``design`` with its output scale multiplied by
    the least-squares scale. ``state0``: the design's state after its protocol, if known."""
    r = fit_scale(design, [(run["V_dac"][:-1], run["y_meas"])], actuator,
                  f"{design.name} (force scaled to the rig)", state0)
    return ScaleCalibration(r.config, r)


@dataclass
class Calibration:
    """A fit of ``params`` of the design to one open-loop recording on the rig."""

    design: PlantConfig          # the design with the fitted values
    result: FitResult
    recording: Recording

    def summary(self) -> dict:
        """JSON-ready: per parameter its start, fitted value and 95 % interval; the
        solver's status, evaluations and time; the recording's misfit."""
        r = self.result
        return {"method": "fit", "status": r.status, "success": r.success,
                "evaluations": r.evaluations,
                "seconds": r.seconds, "residual_variance": r.residual_variance,
                "params": {n: {"start": s, "value": v, "ci95": [float(lo), float(hi)]}
                           for n, s, v, (lo, hi) in zip(r.names, r.start, r.values, r.ci95)},
                "recordings": r.recordings}


def recording_of(run: ClosedLoopResult, name: str = "open_loop") -> Recording:
    """A closed-loop run as ``hocp fit`` reads a recording: the rig's measured current
    and displacement (with their noise and quantization) and the DAC command, from the
    first sample after the magnetization protocol."""
    return Recording(Path(name), run.t, np.asarray(run["i_meas"], float),
                     np.asarray(run["y_meas"], float), np.asarray(run["V_dac"][:-1], float),
                     None, {"current": "i_meas_A", "displacement": "y_meas_m",
                            "voltage": "V_dac_V"})


def recording_columns(run: ClosedLoopResult) -> dict:
    """The recording's columns as ``hocp fit`` reads them from a CSV (``io.write_csv``)."""
    return {"t_s": run.t, "V_dac_V": run["V_dac"], "i_meas_A": run["i_meas"],
            "y_meas_m": run["y_meas"]}


def calibrate(design: PlantConfig, recording: Recording,
              params: tuple[str, ...] | list[str] = DEFAULT_PARAMS,
              use_voltage: bool = False, max_evaluations: int = 60) -> Calibration:
    """Fit ``params`` (config key paths, the plant type's ``Plant.fittable``) of ``design``
    to ``recording``. ``use_voltage``: also fit the electrical channel (``hocp fit``
    without ``--no-voltage``: the current-voltage relation, a stack's current). The fit's
    own status says whether it converged."""
    problem = make_problem(design, list(params), [recording],
                           displacement_only=not use_voltage)
    result = fit(problem, max_evaluations=max_evaluations)
    return Calibration(result.config, result, recording)


__all__ = ["Calibration", "DEFAULT_PARAMS", "ScaleCalibration", "calibrate", "output_scale",
           "recording_columns", "recording_of"]
