"""The substeps of a plant whose electrical side is one implicit balance behind the rig's
amplifier: the magnetostrictive actuator's coil (flux linkage) and the piezo stack's
charge. Both are, in the balance's variables,

    lambda(H', M') - lambda_k = h v_mean - h R (d_k + d') / 2,   d = (H - H_bias) / n,
    lambda = g (H + M),

with the amplifier's exact mean output v_mean, the drive d (a coil current; a stack
voltage about its bias) and the HEM's M at the end-of-step field H'
(:class:`~hysteresis_ocp.plant.coil.CoilModel` holds the balance and its safeguarded
Newton solve). The hysteresis output drives a force on the linear structure, held as a
straight line over the substep (first-order hold).

A plant using :class:`BalanceSteps` sets ``balance`` (a ``CoilModel``), ``layout`` (drive,
``lam``, M, ``v_amp``, fractions, structure), ``Phi``, ``G0``, ``G1`` (the FOH of its
structure and sensor), ``C_v`` (the sensor's ADC input row), ``newton_iterations``,
``residual_limit`` and ``balance_label`` (for the refusal of an unsolved run), and
``force_of(M)`` and ``measured_current(s)`` (what the current monitor sees).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import CoilSolveError
from . import chain
from .base import Layout
from .structure import foh_discretize, foh_step


@dataclass
class BalanceLayout(Layout):
    """State: the drive, the balance variable ``lam``, M, the amplifier output ``v_amp``,
    then the fractions and the structure."""

    lam: int = 1
    v_amp: int = 3


class BalanceSteps:
    """The interface's substeps (``Plant.substep``, ``substep_given_field``,
    ``substep_given_drive``) for an amplifier, an implicit balance and a force."""

    def _build_chain(self, structure, layout_type=BalanceLayout) -> None:
        """The structure (a StateSpace from force to displacement) followed by the rig's
        sensor, discretized for a force held as a line over a substep, the layout, and
        the output rows: ``C_y`` (true displacement), ``C_v`` (ADC input), ``C_meas``
        (what the rig reports, noise-free and unquantized: the sensor lags)."""
        cfg = self.cfg
        self.structure = structure
        self.sensor = chain.sensor_state_space(cfg.rig)
        self.mech = structure.series(self.sensor)
        self.newton_iterations = cfg.numerics.coil_newton_iterations
        self.layout = layout_type(self.hem.n, self.mech.n)
        self.Phi, self.G0, self.G1 = foh_discretize(self.mech, self.h)
        self.C_y = np.hstack([structure.C, np.zeros((1, self.sensor.n))])
        self.C_v = self.mech.C
        self.C_meas = chain.displacement_from_adc(self.C_v, cfg.rig)

    #: the load on the structure's tip (N, along the displacement), which the design
    #: model does not know: added to the actuator's force on the structure
    disturbances = ("F_load_N",)

    def substep(self, s, u_held, disturbance=None):
        """One integration step of length h with the DAC output u_held (simulator: the
        end-of-step field comes from the balance's Newton solve); also the residual
        (field units) that solve left. ``disturbance``: the tip load (N, one value held
        over the sample), or None."""
        L, h = self.layout, self.h
        v_end, v_mean = chain.amplifier_step(s[L.v_amp], u_held, self.cfg.rig.amplifier, h)
        H_new, x_new, M_new, r = self.balance.solve_field(s[L.lam], s[L.drive], s[L.M], v_mean,
                                                          h, s[L.x], self._hem_update,
                                                          self.newton_iterations)
        return self._advance(s, v_end, v_mean, H_new, x_new, M_new, disturbance), r

    def _hem_update(self, x, H, dt):
        """The HEM step of the simulator's solve: on the active set unless the plant was
        built without it."""
        return self.hem.update(x, H, dt, active=self.active_set)

    def substep_given_field(self, s, u_held, H_new, M_new=None):
        """(state after one substep, residuals) for a trial end-of-substep field.

        The optimizer imposes residuals = 0 as constraints instead of solving for H_new:
        the same equations as the simulator's step, without its inner iteration. The
        residual is the balance; with a trial hysteresis output M_new as well, it is
        (balance, M_new minus the HEM's), and the rest of the step sees M only through
        M_new, which keeps the optimizer's Jacobian sparse (the structure then couples to
        one variable, not to every moment fraction)."""
        L, h = self.layout, self.h
        v_end, v_mean = chain.amplifier_step(s[L.v_amp], u_held, self.cfg.rig.amplifier, h)
        x_new, M_hem, _ = self.hem.update(s[L.x], H_new, h)
        if M_new is None:
            r = self.balance.flux_residual(s[L.lam], s[L.drive], v_mean, h, H_new, M_hem)
            return self._advance(s, v_end, v_mean, H_new, x_new, M_hem), r
        r = self.balance.flux_residual(s[L.lam], s[L.drive], v_mean, h, H_new, M_new)
        return (self._advance(s, v_end, v_mean, H_new, x_new, M_new),
                ca.vertcat(r, M_new - M_hem))

    def substep_given_current(self, s, H_new, M_new):
        """(state after one substep, hysteresis defect) with the field prescribed: the
        paper's route, where the drive is the input. The balance then needs the mean
        amplifier output ``voltage_for`` (32), which the state records as v_amp."""
        L, h = self.layout, self.h
        x_new, M_hem, _ = self.hem.update(s[L.x], H_new, h)
        v_mean = self.balance.voltage_for(s[L.lam], s[L.drive], h, H_new, M_new)
        return self._advance(s, v_mean, v_mean, H_new, x_new, M_new), M_new - M_hem

    def substep_given_drive(self, s, H_new, M_new):
        """``substep_given_current``, and the mean amplifier output (32) it needs (V)."""
        s, r = self.substep_given_current(s, H_new, M_new)
        return s, r, s[self.layout.v_amp]

    def _advance(self, s, v_end, v_mean, H_new, x_new, M_new, load=None):
        """The explicit part of a substep, given the end-of-substep field and HEM state;
        ``load``: a tip force (N) held over the substep, added to the actuator's (the
        first-order hold of a constant is exact: a zero-order-held load)."""
        L, h = self.layout, self.h
        d, lam, M, z = s[L.drive], s[L.lam], s[L.M], s[L.z]
        d_new = self.balance.current(H_new)
        lam_new = self.balance.flux_after(lam, d, v_mean, h, d_new)
        F, F_new = self.force_of(M), self.force_of(M_new)
        if load is not None:
            F, F_new = F + load[0], F_new + load[0]
        z_new = foh_step(ca.DM(self.Phi), ca.DM(self.G0), ca.DM(self.G1), z, F, F_new)
        return ca.vertcat(d_new, lam_new, M_new, v_end, x_new, z_new)


    def _measured(self, s, noise):
        """(y_meas, i_meas): what the rig reports of state s, with noise (V) at the two
        ADC inputs: sensor chain, ADC quantization, back to metres and amperes."""
        rig, L = self.cfg.rig, self.layout
        v_y = ca.mtimes(ca.DM(self.C_v), s[L.z]) + noise[0]
        v_i = chain.adc_from_current(self.measured_current(s), rig) + noise[1]
        if self.quantize:
            v_y, v_i = chain.quantize(v_y, rig.adc), chain.quantize(v_i, rig.adc)
        return chain.displacement_from_adc(v_y, rig), chain.current_from_adc(v_i, rig)

    def _digest_extra(self) -> str:
        return repr((self.field_window, self.residual_limit, ca.__version__))

    def check_residual(self, r: np.ndarray) -> None:
        """Refuse a run in which the balance was not solved."""
        k = int(np.argmax(r))
        if r[k] > self.residual_limit:
            raise CoilSolveError(
                f"{self.cfg.name}: {self.balance_label} was left unsolved at sample {k} "
                f"(residual {r[k]:.3g} {self.field_unit}, limit {self.residual_limit:g}) after "
                f"numerics.coil_newton_iterations = {self.newton_iterations}; raise it "
                "(at most 100) or numerics.substeps")
