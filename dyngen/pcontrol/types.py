"""The objects of a P-control motion (DESIGN.md section 2): control, modes, events, results.

These are the one vocabulary of both simulators: the C side's mode, event-kind and status
enums are generated from :class:`Mode`, :class:`EventKind` and :class:`SimulationStatus`
(:mod:`dyngen.pcontrol.abi`). Joint indices are 0-based.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


@dataclass(frozen=True)
class PControl:
    """A P-control: start order, start values p and switching values q^s.

    ``order``: 0-based indices of the moving joints in the order they start (joints with
    zero travel are not in it). ``start_values[i]`` is the value of q[order[i]] at which
    joint order[i+1] starts (units of that coordinate); a value equal to the target
    q^f of joint order[i] means "start at its stop". ``switch_values`` has one entry per
    joint (q^s); entries of zero-travel joints are ignored.
    """

    order: tuple[int, ...]
    start_values: tuple[float, ...]
    switch_values: tuple[float, ...]


class Mode(enum.IntEnum):
    """Mode of one joint during a motion (C: ``MODE_<NAME>``)."""

    WAITING = 0    #: not started yet: held at q^0
    REGIME_I = 1   #: accelerating: pushes with the bound in its direction of motion
    REGIME_II = 2  #: decelerating: pushes with the opposite bound
    STOPPED = 3    #: at rest after its stop (or a zero-travel joint): held

    @property
    def moving(self) -> bool:
        return self in (Mode.REGIME_I, Mode.REGIME_II)


class EventKind(enum.IntEnum):
    """Kind of an event (C: ``EV_<NAME>``). START, SWITCH and STOP are recorded in
    :attr:`SimulationResult.events`; STALL and LIMIT end the simulation with a status."""

    START = 0   #: a joint starts (regime I)
    SWITCH = 1  #: q_i reaches q_i^s: regime I -> II
    STOP = 2    #: qdot_i returns to 0 in regime II
    STALL = 3   #: qdot_i returns to 0 in regime I
    LIMIT = 4   #: q_i leaves its position limits

    @property
    def label(self) -> str:
        """The name used in :class:`Event` and JSON: ``start``, ``switch``, ..."""
        return self.name.lower()


class SimulationStatus(enum.Enum):
    """Outcome of one simulation; the value is the fix-it message.

    The C simulator returns the index of the member in this order (:data:`STATUS_CODES`);
    new members go at the end.
    """

    SUCCESS = "every joint reached rest"
    STALL = ("a joint's velocity returned to zero in regime I (stall); move its switching value "
             "toward its target or raise its bound")
    NO_STOP = "a joint did not stop before t_max; its switching value is too close to its target or t_max is too short"
    NON_FINITE = ("the state became non-finite (the motion diverged although the dynamics stayed "
                  "finite); check the bounds and the model's parameters")
    SINGULAR_MASS_MATRIX = ("the mass matrix is not positive definite (an LDL^T pivot is clearly "
                            "negative); check the model's masses and inertias")
    HOLDING_INFEASIBLE = "a held joint needs a force outside its bounds; the motion is infeasible"
    LIMIT_VIOLATED = "a coordinate left its position limits"
    MAX_STEPS = "the integrator reached max_steps; raise max_steps or loosen rtol/atol"
    NON_FINITE_DYNAMICS = ("the dynamics returned NaN or inf at a reached state (a division by zero "
                           "or a sqrt/log of a negative number in M, N or a force); check the model's "
                           "expressions and parameters near that configuration")
    STEP_UNDERFLOW = ("the step size fell below the floating-point resolution of t: the tolerances "
                      "cannot be met there; raise atol (an atol below ~1e-15 times the state's size "
                      "cannot be reached) or rtol")
    ILL_CONDITIONED_MASS_MATRIX = ("the mass matrix is positive definite but ill-conditioned (its "
                                   "smallest LDL^T pivot is below PIVOT_RATIO_MIN = 1e-12 times its "
                                   "largest diagonal entry at q^0), so the accelerations are not "
                                   "accurate; the arm is near a singular configuration, or the model "
                                   "mixes inertias of very different sizes (rescale its units)")


#: Status codes of the C simulator: the index of a status in this tuple.
STATUS_CODES: tuple[SimulationStatus, ...] = tuple(SimulationStatus)
#: Statuses whose F and T are those of a complete motion.
COMPLETE: frozenset[SimulationStatus] = frozenset({SimulationStatus.SUCCESS,
                                                   SimulationStatus.HOLDING_INFEASIBLE})
#: Smallest accepted ratio of the smallest LDL^T pivot of the moving joints' mass matrix to
#: the largest diagonal entry of M(q^0). Below it, a solve loses about -log10(ratio) of its
#: 16 digits, so ILL_CONDITIONED_MASS_MATRIX ends the simulation; a pivot below -PIVOT_RATIO_MIN
#: times that entry is SINGULAR_MASS_MATRIX (roundoff cannot make it that negative).
PIVOT_RATIO_MIN = 1e-12


@dataclass(frozen=True)
class Event:
    """A located event: joint (0-based), kind (an :attr:`EventKind.label`), time (s), state."""

    joint: int
    kind: str
    t: float
    q: np.ndarray
    qdot: np.ndarray


@dataclass(frozen=True)
class Trajectory:
    """The motion sampled on a time grid: t (m,), q, qdot, R (m, n)."""

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    R: np.ndarray


class FinalState(NamedTuple):
    """What shooting needs of one simulation (the hot path, :meth:`Simulator.final`).

    A named tuple rather than a dataclass: it is built once per simulation (tens of
    thousands per synthesis), and a tuple costs a third of a frozen dataclass.

    Attributes
    ----------
    status : SimulationStatus
    F : ndarray, shape (n,)
        q at each joint's stop (at the end of the simulation for joints that did not stop).
        May be a view of a buffer that the next call overwrites.
    T : float
        max_i t_i^f over the moving joints (s), eq. (5).
    t_stop : ndarray, shape (n,)
        t_i^f of each joint (s); 0 for zero-travel joints. Same buffer rule as ``F``.
    """

    status: SimulationStatus
    F: np.ndarray
    T: float
    t_stop: np.ndarray

    @property
    def complete(self) -> bool:
        """F and T are those of a complete motion (SUCCESS or HOLDING_INFEASIBLE)."""
        return self.status in COMPLETE


@dataclass(frozen=True)
class SimulationResult:
    """Result of one P-control simulation.

    ``final`` is F (q at each joint's stop), ``T`` = max_i t_i^f (eq. 5), ``holding_max``
    the largest |R_h| of each joint while held, ``holding_within_bounds`` whether every
    holding force stayed inside [lower, upper]. After a failure (status other than SUCCESS
    or HOLDING_INFEASIBLE) joints that had not stopped report their state and the time at
    which the simulation ended.
    """

    status: SimulationStatus
    message: str
    T: float
    final: np.ndarray
    events: tuple[Event, ...]
    holding_max: np.ndarray
    holding_within_bounds: bool
    steps: int
    rejected: int
    nfev: int
    trajectory: Trajectory | None = None

    @property
    def success(self) -> bool:
        return self.status is SimulationStatus.SUCCESS
