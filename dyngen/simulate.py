"""Simulation of one P-control motion (DESIGN.md section 2) in the model's compiled C.

SKELETON: result objects are fixed here; the implementation is being written.
Joint indices are 0-based in this module.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np


class SimulationStatus(enum.Enum):
    """Outcome of one simulation; the value is the fix-it message."""

    SUCCESS = "every joint reached rest"
    STALL = "a joint's velocity returned to zero in regime I (stall); move its switching value toward its target or raise its bound"
    NO_STOP = "a joint did not stop before t_max; its switching value is too close to its target or t_max is too short"
    NON_FINITE = "the state became non-finite"
    SINGULAR_MASS_MATRIX = "the mass matrix became singular (not positive definite)"
    HOLDING_INFEASIBLE = "a held joint needs a force outside its bounds; the motion is infeasible"
    LIMIT_VIOLATED = "a coordinate left its position limits"
    MAX_STEPS = "the integrator reached max_steps"


@dataclass(frozen=True)
class PControl:
    """A P-control: start order, start values p and switching values q^s.

    ``order``: 0-based indices of the moving joints in the order they start (joints with
    zero travel are not in it). ``start_values[i]`` is the value of q[order[i]] at which
    joint order[i+1] starts (units of that coordinate). ``switch_values`` has one entry
    per joint (q^s); entries of zero-travel joints are ignored.
    """

    order: tuple[int, ...]
    start_values: tuple[float, ...]
    switch_values: tuple[float, ...]


@dataclass(frozen=True)
class SimulateConfig:
    """Integrator settings: DOP853 tolerances, time horizon (s), step budget."""

    rtol: float = 1e-10
    atol: float = 1e-10
    t_max: float = 100.0
    max_steps: int = 200_000
    event_tol: float = 1e-13


@dataclass(frozen=True)
class Event:
    """A located event: joint (0-based), kind ``start|switch|stop``, time (s), state."""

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


@dataclass(frozen=True)
class SimulationResult:
    """Result of one P-control simulation.

    ``final`` is F (q at each joint's stop), ``T`` = max_i t_i^f (eq. 5), ``holding_max``
    the largest |R_h| of each joint while held, ``holding_within_bounds`` whether every
    holding force stayed inside [lower, upper].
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
