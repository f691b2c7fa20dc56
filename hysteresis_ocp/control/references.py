"""References beyond the sine: a band-limited random reference for controllers that see
it only online (docs/control.md, "Three settings").

The signal is a random-phase multisine: every frequency of the record's grid j / T
(T = n dt, the record's length) inside the band, with equal amplitudes and phases drawn
from a seeded generator, faded in by a raised cosine so that it starts at rest (r_0 = 0,
zero slope), then scaled so that its RMS over the record's samples is the one asked for
exactly. On the grid the n samples of a multisine are periodic, so its discrete spectrum
has no leakage outside the band; the fade-in is the only part that spreads beyond it
(``band_leakage`` measures how much).
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError


def band_lines(band_Hz, n: int, dt: float) -> np.ndarray:
    """The frequencies j / (n dt) within [band_Hz[0], band_Hz[1]], Hz."""
    df = 1.0 / (n * dt)
    j = np.arange(int(np.ceil(band_Hz[0] / df - 1e-9)), int(np.floor(band_Hz[1] / df + 1e-9)) + 1)
    return j[j >= 1] * df


def band_limited_reference(dt: float, duration_s: float, band_Hz=(50.0, 1000.0),
                           rms_m: float = 30e-6, seed: int = 0,
                           fade_in_s: float = 0.005) -> np.ndarray:
    """A random-phase multisine over ``band_Hz`` at the samples 0, dt, ..., n dt
    (n = round(duration_s / dt); n + 1 values, m): RMS ``rms_m`` over them exactly,
    faded in over ``fade_in_s`` by 0.5 (1 - cos(pi t / fade_in_s)), phases from
    ``numpy.random.default_rng(seed)``. The same arguments give the same signal."""
    n = int(round(duration_s / dt))
    lo, hi = float(band_Hz[0]), float(band_Hz[1])
    if not (0 < lo < hi < 0.5 / dt):
        raise InputError(f"band_Hz [{lo:g}, {hi:g}]: needs 0 < low < high < the Nyquist "
                         f"frequency {0.5 / dt:g} Hz")
    f = band_lines((lo, hi), n, dt) if n > 0 else np.zeros(0)
    if f.size == 0:
        raise InputError(f"duration_s {duration_s:g}: no frequency of its grid 1/T = "
                         f"{1 / max(n * dt, 1e-300):g} Hz falls in band_Hz [{lo:g}, {hi:g}]; "
                         "make it longer")
    if not 0 <= fade_in_s <= n * dt:
        raise InputError(f"fade_in_s {fade_in_s:g}: must be within [0, duration_s = {n * dt:g}]")
    phase = np.random.default_rng(seed).uniform(0.0, 2 * np.pi, f.size)
    t = dt * np.arange(n + 1)
    x = np.cos(2 * np.pi * np.outer(t, f) + phase).sum(axis=1)
    fade = np.ones_like(t) if fade_in_s == 0 else np.where(
        t < fade_in_s, 0.5 * (1 - np.cos(np.pi * np.minimum(t / fade_in_s, 1.0))), 1.0)
    r = fade * x
    return r * (rms_m / np.sqrt(np.mean(r * r)))


def band_leakage(r: np.ndarray, dt: float, band_Hz) -> float:
    """The share of a record's power (its first n of n + 1 samples, rectangular window,
    mean included) at frequencies outside ``band_Hz``."""
    x = np.asarray(r, float)[:-1]
    P = np.abs(np.fft.rfft(x)) ** 2
    P[1:] *= 2
    f = np.fft.rfftfreq(x.size, dt)
    outside = (f < band_Hz[0] - 1e-9) | (f > band_Hz[1] + 1e-9)
    return float(P[outside].sum() / P.sum())
