"""Figures for PNG files: matplotlib ``Figure`` objects without pyplot.

No display, no global figure registry to close, and matplotlib is imported on the first
figure, so commands and library calls that draw nothing do not pay its import time.
"""
from __future__ import annotations


def subplots(nrows: int = 1, ncols: int = 1, *, figsize=None, **kwargs):
    """A new figure and its axes, as ``matplotlib.pyplot.subplots`` returns them."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kwargs)
