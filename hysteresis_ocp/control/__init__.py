"""Feedback on the rig: the discrete PI law (26), the closed loop running PI, open-loop
and hybrid (33)-(34) control on the plant's own step, and the PI design (Figures 6-8).

    loop = ClosedLoop(build_plant(load_config("oty77-rig.yaml")))
    r = sine_reference(500, 30e-6, 4.25, loop.dt)       # m, n + 1 samples
    loop.run(r).percent_rms_error()                       # PI with the paper's gains
    loop.run(r, u_star).percent_rms_error()               # hybrid: u* plus PI perturbation
"""
from .closed_loop import ClosedLoop, ClosedLoopResult
from .controllers import CONTROLLERS, Controller, controller, register
from .inverse_pi import InversePI        # registers inverse_pi
from .hybrid_ltv import HybridLTV        # registers hybrid_ltv
from .mpc import MPC                     # registers mpc
from .hybrid_mpc import HybridMPC        # registers hybrid_mpc
from .pi import PIGains

__all__ = ["CONTROLLERS", "ClosedLoop", "ClosedLoopResult", "Controller", "HybridLTV", "HybridMPC",
           "InversePI", "MPC", "PIGains",
           "controller", "register"]
