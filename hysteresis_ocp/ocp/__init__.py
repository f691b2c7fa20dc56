"""Optimal open-loop tracking: the problem, direct multiple shooting with IPOPT, and the
paper's indirect method as a reference."""
from .direct import MultipleShooting, solve
from .indirect import Indirect
from ..metrics import percent_rms_error
from .problem import TrackingProblem, tracking_problem
from .result import OCPResult

__all__ = ["Indirect", "MultipleShooting", "OCPResult", "TrackingProblem", "percent_rms_error",
           "solve", "tracking_problem"]
