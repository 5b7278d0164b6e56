"""IPOPT plumbing shared by the cross-check NLPs: options, one solve, status and result.

IPOPT runs with exact bounds (``bound_relax_factor`` 0, so durations are never slightly
negative), ``tol`` 1e-10 and no printing. A failed solve is reported as a status with
IPOPT's message, never as a number: :attr:`NlpResult.T` is None unless IPOPT succeeded.
"""
from __future__ import annotations

import enum
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..simulate import Trajectory
from .config import CrosscheckConfig

__all__ = ["NlpStatus", "NlpResult", "Constraints", "NlpSolve", "solve_nlp"]


class NlpStatus(enum.Enum):
    """Outcome of one NLP solve; the value is the fix-it message.

    :attr:`ipopt_name` is IPOPT's return status (``Solve_Succeeded``, ...), the string that
    JSON reports and ``str()`` gives.
    """

    SOLVE_SUCCEEDED = "IPOPT found an optimal point"
    SOLVED_TO_ACCEPTABLE_LEVEL = "IPOPT converged to the acceptable tolerance only; raise `max_iter` or loosen `tol`"
    FEASIBLE_POINT_FOUND = "IPOPT found a feasible point only"
    INFEASIBLE_PROBLEM_DETECTED = "IPOPT found the constraints locally infeasible; check the task, bounds and limits"
    SEARCH_DIRECTION_BECOMES_TOO_SMALL = "IPOPT's search direction became too small; loosen `tol`"
    DIVERGING_ITERATES = "IPOPT's iterates diverged; the problem may be unbounded"
    USER_REQUESTED_STOP = "IPOPT was stopped by a callback"
    MAXIMUM_ITERATIONS_EXCEEDED = "IPOPT reached max_iter before converging; raise `max_iter`"
    RESTORATION_FAILED = "IPOPT's feasibility restoration failed; the problem may be infeasible"
    ERROR_IN_STEP_COMPUTATION = "IPOPT could not compute a step (singular KKT system)"
    MAXIMUM_CPUTIME_EXCEEDED = "IPOPT reached its time limit"
    MAXIMUM_WALLTIME_EXCEEDED = "IPOPT reached its wall-time limit"
    NOT_ENOUGH_DEGREES_OF_FREEDOM = "the NLP has more equality constraints than variables"
    INVALID_PROBLEM_DEFINITION = "IPOPT rejected the problem definition"
    INVALID_OPTION = "IPOPT rejected an option; check `ipopt_options`"
    INVALID_NUMBER_DETECTED = "a function evaluation returned NaN or Inf"
    UNRECOVERABLE_EXCEPTION = "IPOPT raised an unrecoverable exception"
    NONIPOPT_EXCEPTION_THROWN = "a function evaluation raised an exception"
    INSUFFICIENT_MEMORY = "IPOPT ran out of memory"
    INTERNAL_ERROR = "IPOPT reported an internal error"
    EVALUATION_ERROR = "CasADi failed to evaluate the NLP (NaN or an error in the dynamics)"
    NO_MOTION = "no joint moves (start == target): T = 0, nothing to solve"
    UNKNOWN = "IPOPT returned an unknown status"

    @property
    def ipopt_name(self) -> str:
        """IPOPT's spelling of the status (``Solve_Succeeded``)."""
        return _IPOPT_NAMES.get(self, "_".join(w.capitalize() for w in self.name.split("_")))

    @classmethod
    def from_ipopt(cls, name: str) -> "NlpStatus":
        return _BY_IPOPT_NAME.get(name, cls.UNKNOWN)

    def __str__(self) -> str:
        return self.ipopt_name


_IPOPT_NAMES = {NlpStatus.MAXIMUM_CPUTIME_EXCEEDED: "Maximum_CpuTime_Exceeded",
                NlpStatus.MAXIMUM_WALLTIME_EXCEEDED: "Maximum_WallTime_Exceeded",
                NlpStatus.NONIPOPT_EXCEPTION_THROWN: "NonIpopt_Exception_Thrown"}
_BY_IPOPT_NAME = {s.ipopt_name: s for s in NlpStatus}


@dataclass(frozen=True)
class NlpResult:
    """Outcome of one NLP solve.

    ``T`` (s) is None unless IPOPT succeeded; ``status`` is IPOPT's return status,
    ``message`` a one-line explanation. ``trajectory`` is the optimal motion (t, q, qdot,
    R), ``discretization_error`` an estimate of the error of T (s) where computed.
    ``phase_durations`` (fixed structure) or ``controls`` (free NLP, shape (N, n)) give
    the optimal variables; ``last_iterate_T`` is the objective at the last iterate (a
    diagnostic, also of a failed solve).
    """

    name: str
    T: float | None
    status: NlpStatus
    success: bool
    iterations: int
    solve_time: float
    message: str
    trajectory: Trajectory | None = None
    discretization_error: float | None = None
    T_coarse: float | None = None
    phase_durations: np.ndarray | None = None
    event_values: tuple[tuple[int, str, float], ...] = ()
    controls: np.ndarray | None = None
    max_constraint_violation: float | None = None
    last_iterate_T: float | None = None
    discretization: str = ""
    variables: np.ndarray | None = None  # the optimal NLP variable vector (warm starts)
    sequence: tuple[tuple[int, str], ...] = ()  # event order of the fixed structure
    swaps: int = 0  # event-order exchanges tried (fixed structure)

    def stats(self) -> dict[str, Any]:
        """The solver stats of the JSON report (``status`` is IPOPT's string)."""
        d = {"status": self.status.ipopt_name, "success": self.success,
             "iterations": self.iterations, "solve_time": self.solve_time, "T": self.T,
             "message": self.message, "discretization": self.discretization}
        if self.discretization_error is not None:
            d["discretization_error"] = self.discretization_error
        return d

    @classmethod
    def no_motion(cls, name: str, discretization: str = "") -> "NlpResult":
        """The result of an NLP whose task has no moving joint: T = 0 exactly."""
        return cls(name, 0.0, NlpStatus.NO_MOTION, True, 0, 0.0, NlpStatus.NO_MOTION.value,
                   discretization=discretization)


class Constraints:
    """Constraint rows ``lb <= g <= ub`` collected in the order they are added."""

    def __init__(self) -> None:
        self._g: list[ca.MX] = []
        self._lb: list[float] = []
        self._ub: list[float] = []

    def add(self, expr: ca.MX, lb: float | np.ndarray, ub: float | np.ndarray) -> None:
        m = expr.numel()
        self._g.append(ca.reshape(expr, m, 1))
        self._lb.extend(np.broadcast_to(np.asarray(lb, float), (m,)).tolist())
        self._ub.extend(np.broadcast_to(np.asarray(ub, float), (m,)).tolist())

    @property
    def expr(self) -> ca.MX:
        return ca.vertcat(*self._g)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self._lb), np.array(self._ub)


@dataclass(frozen=True)
class NlpSolve:
    """What one IPOPT run returned: the optimal ``x`` and ``g`` (None when the evaluation
    failed), the status and IPOPT's counters."""

    x: np.ndarray | None
    g: np.ndarray | None
    status: NlpStatus
    success: bool
    iterations: int
    seconds: float
    detail: str = ""

    def message(self, name: str) -> str:
        """One line: the status message, prefixed by the NLP's name unless it succeeded."""
        if self.success and self.status is NlpStatus.SOLVE_SUCCEEDED:
            return self.status.value
        extra = f": {self.detail}" if self.detail else ""
        return f"{name}: {self.status.value} ({self.status.ipopt_name}){extra}"

    def violation(self, lbg: np.ndarray, ubg: np.ndarray) -> float:
        """The largest constraint violation at the returned point."""
        if self.g is None or self.g.size == 0:
            return 0.0
        return float(np.max(np.maximum(lbg - self.g, 0.0) + np.maximum(self.g - ubg, 0.0)))


def ipopt_options(config: CrosscheckConfig) -> dict[str, Any]:
    """The nlpsol options: exact bounds, the tolerance and iteration limit of ``config``,
    no printing; ``config.ipopt_options`` override (keys without a dot go to IPOPT)."""
    opts: dict[str, Any] = {
        "ipopt.print_level": int(config.print_level),
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.tol": float(config.tol),
        "ipopt.max_iter": int(config.max_iter),
        "ipopt.mu_strategy": "adaptive",
        "ipopt.honor_original_bounds": "yes",
        "ipopt.bound_relax_factor": 0.0,  # exact bounds: durations >= 0 are structural
    }
    for k, v in config.ipopt_options.items():
        opts[k if "." in k or k in ("print_time", "expand") else f"ipopt.{k}"] = v
    return opts


def solve_nlp(name: str, w: ca.MX, f: ca.MX, g: ca.MX, *, x0: np.ndarray, lbx: np.ndarray,
              ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray,
              config: CrosscheckConfig) -> NlpSolve:
    """Minimize f(w) subject to lbg <= g(w) <= ubg and lbx <= w <= ubx with IPOPT from x0.

    Evaluation errors inside CasADi (NaN in the dynamics etc.) become the status
    ``EVALUATION_ERROR`` with the error's last line as detail, never an exception.
    """
    solver = ca.nlpsol(f"crosscheck_{name}", "ipopt", {"x": w, "f": f, "g": g},
                       ipopt_options(config))
    t0 = time.perf_counter()
    try:
        sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    except RuntimeError as exc:
        elapsed = time.perf_counter() - t0
        try:
            iters = int(dict(solver.stats()).get("iter_count", 0))
        except RuntimeError:
            iters = 0
        detail = str(exc).strip().splitlines()[-1] if str(exc).strip() else ""
        return NlpSolve(None, None, NlpStatus.EVALUATION_ERROR, False, iters, elapsed, detail)
    elapsed = time.perf_counter() - t0
    stats = dict(solver.stats())
    status = NlpStatus.from_ipopt(str(stats.get("return_status", "unknown")))
    detail = "" if status is not NlpStatus.UNKNOWN else str(stats.get("return_status"))
    return NlpSolve(np.asarray(sol["x"]).ravel(), np.asarray(sol["g"]).ravel(), status,
                    bool(stats.get("success", False)), int(stats.get("iter_count", 0)),
                    elapsed, detail)
