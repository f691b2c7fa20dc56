"""Hardware chain of the test rig (paper Section 2): converters, amplifiers, sensors.

Converters quantize to their bits over -range..+range and saturate there. Amplifier,
probe and signal amplifier are first-order low-passes at their printed bandwidths (the
paper gives bandwidths only; a first-order roll-off is the assumption, see docs/model.md).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..config.schema import Converter, Filter, Rig
from .structure import StateSpace


def lsb(conv: Converter) -> float:
    """Least significant bit of a converter, V."""
    return 2 * conv.range_V / 2**conv.bits


def quantize(v, conv: Converter):
    """Saturate to +-range_V and round to the converter's least significant bit (V)."""
    step = lsb(conv)
    v = ca.fmin(ca.fmax(v, -conv.range_V), conv.range_V - step)
    return step * ca.floor(v / step + 0.5)


def amplifier_step(v_out, u, amp: Filter, dt: float):
    """Power amplifier over one sample with its input u held (zero-order hold).

    Returns (output at the end of the step, mean output over the step), both exact for the
    first-order model v' = w (G u - v)."""
    wdt = 2 * math.pi * amp.bandwidth_Hz * dt
    target = amp.gain_V_per_V * u
    e = math.exp(-wdt)
    v_end = target + (v_out - target) * e
    v_mean = target + (v_out - target) * (1 - e) / wdt
    return v_end, v_mean


def sensor_state_space(rig: Rig) -> StateSpace:
    """Displacement (m) -> ADC input voltage (V): probe then signal amplifier."""
    wp = 2 * math.pi * rig.probe.bandwidth_Hz
    ws = 2 * math.pi * rig.signal_amplifier.bandwidth_Hz
    kp = 1.0 / rig.probe.m_per_V
    A = np.array([[-wp, 0.0], [ws, -ws]])
    B = np.array([[wp * kp], [0.0]])
    C = np.array([[0.0, rig.signal_amplifier.gain_V_per_V]])
    return StateSpace(A, B, C)


def displacement_from_adc(v, rig: Rig):
    """Displacement (m) that the rig reports for an ADC voltage v."""
    return v * rig.probe.m_per_V / rig.signal_amplifier.gain_V_per_V


def adc_from_current(i, rig: Rig):
    return i / rig.current_monitor.A_per_V


def current_from_adc(v, rig: Rig):
    return v * rig.current_monitor.A_per_V
