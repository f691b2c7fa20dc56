"""From the config's material section (SI) to the library HEM (absorbed convention)."""
from __future__ import annotations

from ..config.loader import ConfigError
from ..config.schema import LogNormalDensity, Material, NormalDensity
from ..hem import HEM, KernelParameters, LogNormal, Normal, Tabulated
from .coil import MU0


def kernel_parameters(m: Material) -> KernelParameters:
    """Kernel in the absorbed convention: eta = 1/chi_m, gamma = mu0 gamma_SI.

    With ``smoothing_width_A_per_m`` = w the kernel's switching width sqrt(2 eta/gamma) is
    widened to w (gamma_eff = 2 eta / w^2) while the likelihood at the threshold,
    (1/tau) sqrt(2 gamma eta / pi), keeps its Table 1 value (tau_eff = tau
    sqrt(gamma_eff / gamma)). A kernel then switches over about 3 w around its coercive
    field within one 10 kHz sample, instead of within 0.1 A/m."""
    keys = "material.chi_m, gamma_m_s2_per_kg, tau_s"
    try:
        eta, gamma, tau = 1 / m.chi_m, MU0 * m.gamma_m_s2_per_kg, m.tau_s
        if m.smoothing_width_A_per_m is not None:
            keys += ", smoothing_width_A_per_m"
            gamma_eff = 2 * eta / m.smoothing_width_A_per_m**2
            gamma, tau = gamma_eff, tau * (gamma_eff / gamma) ** 0.5
        return KernelParameters(eta=eta, M_R=m.M_R_A_per_m, gamma=gamma, tau=tau,
                                thermal_average=m.thermal_average, mode=m.kernel)
    except (ZeroDivisionError, OverflowError, ValueError) as exc:
        detail = str(exc) if isinstance(exc, ValueError) else "out of floating-point range"
        raise ConfigError(f"{keys}: no usable kernel from these values ({detail})") from None


def density(d):
    if isinstance(d, LogNormalDensity):
        return LogNormal(d.median_A_per_m, d.sigma, d.span_std)
    if isinstance(d, NormalDensity):
        return Normal(d.mean_A_per_m, d.std_A_per_m, d.span_std)
    return Tabulated(tuple(d.points_A_per_m), tuple(d.values))


def build_hem(m: Material) -> HEM:
    try:
        return HEM(kernel_parameters(m), density(m.coercive), density(m.interaction),
                   m.grid.n_coercive, m.grid.n_interaction)
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(f"material: {exc}") from None
