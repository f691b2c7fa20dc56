"""Recordings to fit: CSV files of a drive sampled at the rig's rate.

Columns (SI units, unit in the name, header row first):

* ``t_s``: sample times, uniformly spaced at the config's ``rig.sample_rate_Hz``;
* the coil current: ``i_meas_A`` (what the rig's monitor measured) or ``i_A``;
* the displacement as the probe chain reports it: ``y_meas_m`` or ``y_m``, relative to
  any constant (the fit estimates one offset per recording);
* optionally a voltage: ``V_dac_V`` (the DAC command held over each sample; hocp's own
  files leave its last row empty, NaN) or ``V_amp_V`` (the amplifier output at the
  samples). With a voltage the current-voltage loop is fitted too.

``hocp simulate`` writes all of these; where a file has both forms, the measured one is
used. Sample 0 is the start of the drive, right after the config's magnetization
protocol (as ``hocp simulate`` records it).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import csv_header, describe_columns, numeric_rows, read_csv_rows

CURRENT = ("i_meas_A", "i_A")
DISPLACEMENT = ("y_meas_m", "y_m")
VOLTAGE = ("V_dac_V", "V_amp_V")
MIN_SAMPLES = 20
# every evaluation of the fit simulates every sample of every recording, and a fit makes
# tens of them: 2e5 samples (20 s at 10 kHz) is hundreds of periods of any drive a fit
# needs (docs/fit.md's recordings: 3-5 periods)
MAX_SAMPLES = 200_000
COLUMNS_HELP = ("t_s, a current (i_meas_A or i_A), a displacement (y_meas_m or y_m), "
                "optionally V_dac_V or V_amp_V")


@dataclass
class Recording:
    """One drive: N + 1 samples of current (A) and displacement (m); V_dac (N values,
    held over each interval) and/or V_amp (N + 1 values) if recorded."""

    path: Path
    t: np.ndarray
    i: np.ndarray
    y: np.ndarray
    V_dac: np.ndarray | None
    V_amp: np.ndarray | None
    columns: dict

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def has_voltage(self) -> bool:
        return self.V_dac is not None or self.V_amp is not None

    @property
    def N(self) -> int:
        return self.t.size - 1


def read_recording(path: str | Path, sample_rate_Hz: float) -> Recording:
    """Read and check a recording; any problem is an InputError naming the file and
    the column."""
    path = Path(path)
    rows = read_csv_rows(path, MAX_SAMPLES, "samples a recording may have: every fit "
                         "evaluation simulates each")
    if not rows:
        raise InputError(f"{path}: empty file (needs columns {COLUMNS_HELP})")
    header = csv_header(rows, path)
    cols = {}
    for role, options in (("current", CURRENT), ("displacement", DISPLACEMENT)):
        found = [c for c in options if c in header]
        if not found:
            raise InputError(f"{path}: no {role} column ({' or '.join(options)}); needs "
                             f"{COLUMNS_HELP}; has {describe_columns(header)}")
        cols[role] = found[0]
    if "t_s" not in header:
        raise InputError(f"{path}: no column 't_s'; needs {COLUMNS_HELP}; has "
                         f"{describe_columns(header)}")
    data = numeric_rows(rows, header, path)
    n = data.shape[0]
    if n < MIN_SAMPLES:
        raise InputError(f"{path}: {n} samples; a recording needs at least {MIN_SAMPLES}")

    def column(name, allow_last_nan=False):
        v = data[:, header.index(name)]
        check = v[:-1] if allow_last_nan else v
        bad = np.flatnonzero(~np.isfinite(check))
        if bad.size:
            raise InputError(f"{path}: column '{name}' has NaN or infinite values "
                             f"(first at row {bad[0] + 2}, the header being row 1)")
        return v

    t = column("t_s")
    dt = 1.0 / sample_rate_Hz
    steps = np.diff(t)
    if np.max(np.abs(steps - dt)) > 1e-6 * dt:
        if np.max(np.abs(steps - steps.mean())) <= 1e-6 * abs(steps.mean()) and steps.mean() > 0:
            raise InputError(f"{path}: sampled at {1 / steps.mean():g} Hz; the config's rig "
                             f"samples at {sample_rate_Hz:g} Hz (rig.sample_rate_Hz)")
        k = int(np.argmax(np.abs(steps - dt)))
        raise InputError(f"{path}: t_s is not uniformly spaced at {dt:g} s (step {steps[k]:g} s "
                         f"after row {k + 2})")
    V_dac = V_amp = None
    if "V_dac_V" in header:
        V_dac = column("V_dac_V", allow_last_nan=True)[:-1]
        cols["voltage"] = "V_dac_V"
    if "V_amp_V" in header:
        V_amp = column("V_amp_V")
        cols.setdefault("voltage", "V_amp_V")
    y = column(cols["displacement"])
    if np.ptp(y) == 0.0:       # the fit's errors are in percent of the peak to peak
        raise InputError(f"{path}: column '{cols['displacement']}' is constant; a recording "
                         "needs a displacement that varies")
    return Recording(path, t - t[0], column(cols["current"]), y, V_dac, V_amp, cols)
