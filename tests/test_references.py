"""The band-limited random reference (control.references): its RMS, where its power
lies, its start at rest, and that a seed gives the same signal."""
import numpy as np
import pytest

from hysteresis_ocp.control.references import band_leakage, band_limited_reference
from hysteresis_ocp.errors import InputError

DT = 1e-4


def test_rms_is_exact_and_it_starts_at_rest():
    r = band_limited_reference(DT, 0.1, (50, 1000), 30e-6, seed=3, fade_in_s=0.005)
    assert r.size == 1001
    assert np.sqrt(np.mean(r ** 2)) == pytest.approx(30e-6, rel=1e-12)
    assert r[0] == 0.0
    # the raised cosine's slope is zero at t = 0: the first step is second order in dt
    assert abs(r[1]) < 1e-3 * np.max(np.abs(r))


def test_without_fade_all_power_is_in_the_band_on_the_grid():
    """On the record's frequency grid the multisine has no leakage: outside the band the
    periodogram is rounding (relative 1e-20), inside every line is there with equal
    power."""
    r = band_limited_reference(DT, 0.1, (50, 1000), 1.0, seed=1, fade_in_s=0.0)
    assert band_leakage(r, DT, (50, 1000)) < 1e-20
    P = np.abs(np.fft.rfft(r[:-1])) ** 2
    f = np.fft.rfftfreq(1000, DT)
    lines = P[(f >= 50 - 1e-9) & (f <= 1000 + 1e-9)]
    assert lines.size == 96 and np.ptp(lines) < 1e-9 * lines.max()


@pytest.mark.parametrize("fade", [0.002, 0.005, 0.01])
def test_the_fade_in_leaks_under_one_percent_of_the_power(fade):
    r = band_limited_reference(DT, 0.1, (50, 1000), 1.0, seed=0, fade_in_s=fade)
    leak = band_leakage(r, DT, (50, 1000))
    assert 0 < leak < 0.01
    # and most of what leaks stays near the band: outside 25-1500 Hz below 0.2 % (the
    # periodogram's rest is the record's wrap-around from its last sample to r_0 = 0)
    assert band_leakage(r, DT, (25, 1500)) < 2e-3


def test_a_seed_gives_the_same_signal_and_another_seed_another():
    a = band_limited_reference(DT, 0.05, (50, 1000), 1e-5, seed=7)
    assert np.array_equal(a, band_limited_reference(DT, 0.05, (50, 1000), 1e-5, seed=7))
    b = band_limited_reference(DT, 0.05, (50, 1000), 1e-5, seed=8)
    assert np.max(np.abs(a - b)) > 0.5 * np.max(np.abs(a))


@pytest.mark.parametrize("args, match", [
    (dict(band_Hz=(50, 6000)), r"band_Hz \[50, 6000\]: needs 0 < low < high < the Nyquist"),
    (dict(band_Hz=(310, 390), duration_s=0.01), "duration_s 0.01: no frequency of its grid"),
    (dict(fade_in_s=0.2), r"fade_in_s 0.2: must be within \[0, duration_s = 0.1\]"),
])
def test_bad_arguments_are_refused_by_name(args, match):
    kw = dict(duration_s=0.1, band_Hz=(50, 1000), rms_m=1e-5, seed=0, fade_in_s=0.005) | args
    with pytest.raises(InputError, match=match):
        band_limited_reference(DT, **kw)
