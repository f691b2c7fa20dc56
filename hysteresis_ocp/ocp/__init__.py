"""Optimal open-loop tracking: the problem, direct multiple shooting with IPOPT (condensed
or with every moment fraction a state), and the paper's indirect method as a reference."""
from .condensed import Condensed
from .direct import MultipleShooting
from .methods import METHODS, method_class, register, solve, transcribe
from .indirect import Indirect
from ..metrics import percent_rms_error
from .problem import TrackingProblem, tracking_problem
from .result import OCPResult

__all__ = ["METHODS", "Condensed", "Indirect", "MultipleShooting", "method_class", "register",
           "transcribe", "OCPResult", "TrackingProblem", "percent_rms_error",
           "solve", "tracking_problem"]
