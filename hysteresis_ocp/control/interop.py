"""The rig's linearization, its measured swept-sine response and the PI design as
python-control objects (``pip install 'hysteresis_ocp[control]'``).

All are discrete-time at the rig's sample period dt (s), from the DAC voltage (V) to the
measured displacement (m), and the controller from the displacement error (m) to the DAC
voltage (V)::

    from hysteresis_ocp.control import design as D, interop
    lin = D.linearize(rig_config)
    P = interop.plant(lin)                          # control.StateSpace, dt
    C = interop.pi_controller(gains, lin.dt)        # control.TransferFunction
    gm, pm, wpc, wgc = control.stability_margins(interop.loop(lin, gains))[:4]
    frd = interop.measured_response(f_Hz, P_measured)   # control.FrequencyResponseData
"""
from __future__ import annotations

import numpy as np

from .design import DiscreteLinearization
from .pi import PIGains


def _control():
    try:
        import control
    except ImportError:
        from ..errors import InputError
        raise InputError("python-control is not installed: pip install "
                         "'hysteresis_ocp[control]' (or pip install control)") from None
    return control


def plant(lin: DiscreteLinearization):
    """The linearization as a discrete ``control.StateSpace`` (DAC V -> measured m).

    The linearization gives y_k+1 = Cs s_k + Du u_k, one sample behind the state, so the
    measurement is a state of its own here: x = [s; y], as the rig samples it."""
    ct = _control()
    n = lin.A.shape[0]
    A = np.block([[lin.A, np.zeros((n, 1))], [lin.Cs, np.zeros((1, 1))]])
    B = np.vstack([lin.B, [[lin.Du]]])
    C = np.hstack([np.zeros((1, n)), [[1.0]]])
    return ct.ss(A, B, C, np.zeros((1, 1)), lin.dt)


def pi_controller(gains: PIGains, dt: float):
    """The discrete PI law (26), D(z) = K_P + K_I dt / (z - 1), as a
    ``control.TransferFunction`` from the error (m) to the DAC voltage (V)."""
    ct = _control()
    kp, ki = gains.K_P_V_per_m, gains.K_I_V_per_m_s
    return ct.tf([kp, ki * dt - kp], [1.0, -1.0], dt)


def loop(lin: DiscreteLinearization, gains: PIGains):
    """The open loop D(z) P(z) of the PI design on the linearization."""
    return pi_controller(gains, lin.dt) * plant(lin)


def measured_response(f_Hz, P) -> object:
    """A swept-sine response P (complex, m/V) at the frequencies f_Hz as a
    ``control.FrequencyResponseData``."""
    ct = _control()
    return ct.frd(np.asarray(P, complex), 2 * np.pi * np.asarray(f_Hz, float))
