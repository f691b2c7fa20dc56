"""IPOPT's iterations reported through :mod:`logging`, for progress displays.

Every iteration of a direct solve is logged at INFO level on the logger
``hysteresis_ocp.ocp`` as "<Hessian>: objective <f>, infeasibility <max violation>" (the
objective as IPOPT sees it, J over the problem's cost scale; the largest violation of
the scaled constraints). Nothing is computed while the logger is not enabled for INFO.
``hocp solve`` shows these as a progress bar; from Python::

    import logging
    logging.basicConfig(level=logging.INFO)
"""
from __future__ import annotations

import logging

import casadi as ca
import numpy as np

LOG = logging.getLogger("hysteresis_ocp.ocp")


class IterationLog(ca.Callback):
    """An IPOPT ``iteration_callback`` that logs each iteration; never stops the solve."""

    def __init__(self, name: str, label: str, nx: int, lbg: np.ndarray, ubg: np.ndarray):
        ca.Callback.__init__(self)
        self.label, self.nx = label, nx
        self.lbg, self.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        size = {"f": 1, "x": self.nx, "lam_x": self.nx, "g": self.lbg.size,
                "lam_g": self.lbg.size}.get(name, 0)
        return ca.Sparsity.dense(size, 1) if size else ca.Sparsity(0, 0)

    def eval(self, arg):
        if LOG.isEnabledFor(logging.INFO):
            names = ca.nlpsol_out()
            g = np.array(arg[names.index("g")]).ravel()
            violation = np.max(np.maximum(self.lbg - g, g - self.ubg), initial=0.0)
            LOG.info("%s: objective %.3g, infeasibility %.2g", self.label,
                     float(arg[names.index("f")]), violation)
        return [0]
