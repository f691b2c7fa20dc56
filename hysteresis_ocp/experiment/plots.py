"""Figures saved as PNG files (matplotlib, no display needed)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def loops(path: Path, V, i, y, title: str) -> None:
    """Displacement-current and current-voltage loops (analogues of paper Figs. 4 and 5).

    V: amplifier output voltage (V), i: current (A), y: displacement (m)."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
    ax[0].plot(i, y * 1e6, lw=1)
    ax[0].set(xlabel="current (A)", ylabel="displacement (µm)", title="displacement-current")
    ax[1].plot(V, i, lw=1)
    ax[1].set(xlabel="amplifier voltage (V)", ylabel="current (A)", title="current-voltage")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def signals(path: Path, t, traces: list[tuple[str, object, str]], title: str) -> None:
    """Stacked time series; traces are (label, values, unit)."""
    fig, ax = plt.subplots(len(traces), 1, figsize=(9, 2.0 * len(traces)), sharex=True)
    for a, (label, v, unit) in zip(ax, traces):
        a.plot(t * 1e3, v, lw=1)
        a.set_ylabel(f"{label} ({unit})")
        a.grid(alpha=0.3)
    ax[-1].set_xlabel("time (ms)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
