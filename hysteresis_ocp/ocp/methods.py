"""The optimal-control methods behind one interface, chosen by name.

A method is a class built from a :class:`~hysteresis_ocp.ocp.problem.TrackingProblem`
whose ``solve()`` returns an :class:`~hysteresis_ocp.ocp.result.OCPResult` (status,
success and the solution). The direct transcriptions also take ``scale_like`` (a
previous transcription whose scaling they reuse, so that its results warm-start them) and
``solve(warm=..., output_gain=..., hessian=...)``; windows (``ocp.windows``) and
continuation (``ocp.continuation``) wrap any of them.

=============  ==========================================================================
``condensed``  direct multiple shooting, the HEM's fractions condensed out (default)
``full``       direct multiple shooting with every fraction a shooting state
``indirect``   the paper's adjoint method with L-BFGS-B on the field, a reference
=============  ==========================================================================

A new method is a module with such a class and one :func:`register` call: then
:func:`transcribe` (a direct one) and ``hocp solve --method`` find it by name; the YAML
key ``ocp.method`` takes the built-in direct methods.
"""
from __future__ import annotations

from .condensed import Condensed
from .direct import MultipleShooting
from .indirect import Indirect
from .problem import TrackingProblem
from .result import OCPResult

METHODS: dict[str, type] = {}
DIRECT: set[str] = set()     # the methods that transcribe for IPOPT (warm starts, windows)


def register(name: str, cls: type, direct: bool = False) -> None:
    """Make ``cls`` available as method ``name`` (``transcribe``, ``hocp solve --method``)."""
    METHODS[name] = cls
    if direct:
        DIRECT.add(name)


register("condensed", Condensed, direct=True)
register("full", MultipleShooting, direct=True)
register("indirect", Indirect)


def method_class(name: str) -> type:
    """The class of method ``name``; a ValueError names the known ones."""
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"method {name!r}: one of {', '.join(sorted(METHODS))}") from None


def transcribe(problem: TrackingProblem, scale_like=None, method: str | None = None,
               **options) -> MultipleShooting:
    """The direct transcription of ``problem`` by ``method`` (default: the config's
    ``ocp.method``); ``scale_like`` is used when it is a transcription of that method."""
    name = method or problem.actuator.cfg.ocp.method
    if name not in DIRECT:
        raise ValueError(f"method {name!r}: a direct method is needed here "
                         f"({', '.join(sorted(DIRECT))})")
    cls = METHODS[name]
    if scale_like is not None and type(scale_like) is not cls:
        scale_like = None
    return cls(problem, scale_like=scale_like, **options)


def solve(problem: TrackingProblem, warm: OCPResult | None = None,
          method: str | None = None) -> OCPResult:
    """Build and solve a tracking problem by a direct method (default ``ocp.method``)."""
    return transcribe(problem, method=method).solve(warm)
