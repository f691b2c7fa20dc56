"""Optimal open-loop tracking: the problem, direct multiple shooting with IPOPT."""
from .direct import MultipleShooting, solve
from ..metrics import percent_rms_error
from .problem import TrackingProblem, tracking_problem
from .result import OCPResult

__all__ = ["MultipleShooting", "OCPResult", "TrackingProblem", "percent_rms_error", "solve",
           "tracking_problem"]
