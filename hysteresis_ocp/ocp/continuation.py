"""Solving with continuation in the design kernel's smoothing width.

IPOPT does not converge from a cold start on the 1 kA/m design kernel, but does on a
10 kA/m one; taking the width down in steps, each solve warm-started (primal and dual)
from the last, reaches the design width. All stages keep the same kernels as states
(those within the first, widest stage's margin of the field window), so they share one
shape and one scaling.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..config.loader import ConfigError, validate_config
from ..config.schema import ActuatorConfig
from .direct import MultipleShooting
from .problem import tracking_problem
from .result import OCPResult


@dataclass
class ContinuationResult:
    """The final result and one (width, result) pair per stage."""

    result: OCPResult
    stages: list = field(default_factory=list)
    transcription: MultipleShooting | None = None

    @property
    def success(self) -> bool:
        return self.result.success


def stage_configs(cfg: ActuatorConfig) -> list[tuple[float, ActuatorConfig]]:
    """(width, config) per stage: the continuation widths wider than the config's own,
    then the config's own width, all with the first stage's margin in field units."""
    own = cfg.material.smoothing_width_A_per_m
    if own is None:
        raise ConfigError(f"{cfg.name}: material.smoothing_width_A_per_m: the optimizer "
                          "needs a smoothed design kernel (> 0 A/m; the Table 1 kernel "
                          "switches within 0.06 A/m)")
    widths = [w for w in cfg.ocp.continuation_widths_A_per_m if w > own] + [own]
    margin = cfg.material.grid.window_margin_widths * widths[0]
    data = cfg.model_dump()
    out = []
    for w in widths:
        data["material"]["smoothing_width_A_per_m"] = w
        data["material"]["grid"]["window_margin_widths"] = margin / w
        out.append((w, validate_config(data, f"{cfg.name} (width {w:g} A/m)")))
    return out


def solve_with_continuation(cfg: ActuatorConfig, freq: float, amplitude: float | None = None,
                            periods: float | None = None, progress=None) -> ContinuationResult:
    """Solve the config's tracking problem at ``freq``; ``progress(width, result)`` is
    called after each stage."""
    prev = result = None
    stages = []
    for w, c in stage_configs(cfg):
        ms = MultipleShooting(tracking_problem(c, freq, amplitude, periods), scale_like=prev)
        result = ms.solve(warm=result)
        stages.append((w, result))
        if progress:
            progress(w, result)
        prev = ms
    total = replace(result, build_s=sum(r.build_s for _, r in stages),
                    solve_s=sum(r.solve_s for _, r in stages),
                    iterations=int(sum(r.iterations for _, r in stages)))
    return ContinuationResult(total, stages, prev)
