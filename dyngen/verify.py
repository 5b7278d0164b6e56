"""Independent verification of an order's search result by the fixed-structure NLP.

The search (:mod:`dyngen.synthesize`) minimises T over the start values by shooting. The
fixed-structure NLP of :mod:`dyngen.crosscheck` takes the event sequence of the found
P-control (start / switch / stop of every joint, in time order) and optimises the phase
durations and boundary states with the start and switching values free: its optimum is
the best P-control of the order with that event sequence, found by IPOPT without any
shooting. If the search found the order's minimum, both agree to the NLP's
discretization error (RK4, Richardson-extrapolated here); if the NLP is faster, the search
stopped short. A slower NLP (a local IPOPT solution or a coarse discretization) is
reported as inconclusive, never as agreement.

Joints are 0-based here.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from .crosscheck import CrosscheckConfig, NlpResult, solve_fixed_structure, structure_from_events
from .errors import CrosscheckError

VERIFY_TOL = 1e-6  # agreement required between the search's T and the NLP's T (s)


class VerificationStatus(enum.Enum):
    """Outcome of :func:`verify_best`; the value is the fix-it message."""

    AGREES = "the fixed-structure NLP with free start values reaches the same T"
    SEARCH_NOT_OPTIMAL = ("the NLP found a faster P-control with the same event sequence: the search "
                          "stopped short (raise SynthesisConfig.scan_points, restarts or max_iterations)")
    NLP_SLOWER = ("the NLP stopped at a slower point (a local IPOPT solution or too coarse a "
                  "discretization; raise CrosscheckConfig.substeps): inconclusive")
    NLP_FAILED = "IPOPT did not solve the fixed-structure NLP: inconclusive"
    NO_STRUCTURE = "the order result has no simulated P-control to verify"


@dataclass(frozen=True)
class VerificationResult:
    """The search's T against the fixed-structure NLP's (both in s).

    ``T_nlp`` is the Richardson extrapolation T_2K + (T_2K - T_K)/15 of the RK4 solutions
    with K and 2K substeps per phase (None if IPOPT failed); ``difference`` = T_nlp -
    T_search; ``tolerance`` the agreement required; ``nlp`` the NLP result.
    """

    status: VerificationStatus
    message: str
    T_search: float
    T_nlp: float | None
    difference: float | None
    tolerance: float
    nlp: NlpResult | None

    @property
    def agrees(self) -> bool:
        return self.status is VerificationStatus.AGREES

    def to_dict(self) -> dict:
        return {"status": self.status.name.lower(), "message": self.message, "T_search": self.T_search,
                "T_nlp": self.T_nlp, "difference": self.difference, "tolerance": self.tolerance}


def verify_best(compiled, order_result, *, config: CrosscheckConfig = CrosscheckConfig(),
                tol: float = VERIFY_TOL) -> VerificationResult:
    """Verify an order's result (normally the best order's) by the fixed-structure NLP with
    free start and switching values; agreement is |T_nlp - T_search| <= ``tol`` (s).

    Parameters
    ----------
    compiled : CompiledModel
    order_result : OrderResult
        Needs ``shooting.simulation`` (the events of the found P-control).
    config : CrosscheckConfig
        NLP settings (``substeps`` K; ``refine`` is forced on for the error estimate).
    """
    T = float(order_result.T)
    sim = None if order_result.shooting is None else order_result.shooting.simulation
    if sim is None or not sim.success or not math.isfinite(T):
        return VerificationResult(VerificationStatus.NO_STRUCTURE, VerificationStatus.NO_STRUCTURE.value,
                                  T, None, None, tol, None)
    model = compiled.model
    try:
        structure = structure_from_events(model, sim.events, order_result.order, config.event_time_tol)
    except CrosscheckError as exc:
        return VerificationResult(VerificationStatus.NO_STRUCTURE, f"no switching structure: {exc}",
                                  T, None, None, tol, None)
    from dataclasses import replace

    nlp = solve_fixed_structure(model, compiled.functions, structure,
                                config=replace(config, refine=True), name="verify")
    if not nlp.success or nlp.T is None:
        return VerificationResult(VerificationStatus.NLP_FAILED, f"{VerificationStatus.NLP_FAILED.value}: "
                                  f"{nlp.message}", T, None, None, tol, nlp)
    T_nlp = nlp.T if nlp.T_coarse is None else nlp.T + (nlp.T - nlp.T_coarse) / 15.0
    diff = T_nlp - T
    if abs(diff) <= tol:
        status = VerificationStatus.AGREES
    elif diff < 0:
        status = VerificationStatus.SEARCH_NOT_OPTIMAL
    else:
        status = VerificationStatus.NLP_SLOWER
    message = f"{status.value} (T_nlp - T_search = {diff:+.2e} s, tolerance {tol:g} s)"
    return VerificationResult(status, message, T, T_nlp, diff, tol, nlp)
