"""From the config's material section (SI) to the library HEM (absorbed convention)."""
from __future__ import annotations

from ..config.schema import LogNormalDensity, Material, NormalDensity
from ..hem import HEM, KernelParameters, LogNormal, Normal, Tabulated
from .coil import MU0


def kernel_parameters(m: Material) -> KernelParameters:
    return KernelParameters(eta=1 / m.chi_m, M_R=m.M_R_A_per_m, gamma=MU0 * m.gamma_m_s2_per_kg,
                            tau=m.tau_s, thermal_average=m.thermal_average,
                            mode=m.kernel)


def density(d):
    if isinstance(d, LogNormalDensity):
        return LogNormal(d.median_A_per_m, d.sigma, d.span_std)
    if isinstance(d, NormalDensity):
        return Normal(d.mean_A_per_m, d.std_A_per_m, d.span_std)
    return Tabulated(tuple(d.points_A_per_m), tuple(d.values))


def build_hem(m: Material) -> HEM:
    return HEM(kernel_parameters(m), density(m.coercive), density(m.interaction),
               m.grid.n_coercive, m.grid.n_interaction)
