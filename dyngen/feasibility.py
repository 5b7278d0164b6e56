"""Feasibility before search: the static holding forces of the task's poses.

The task asks for rest at q^0 and at q^f (eqs. 2-3). Holding a pose at rest takes the static
force G(q) = inverse_dynamics(q, qdot = 0, qddot = 0) (gravity; with static friction of
magnitude f_s any force in [G - f_s, G + f_s] holds). If that interval misses a joint's
bounds [lower, upper] at the start or the target pose, no motion of the task exists: the
search is refused with status ``infeasible_static``. On the straight segment between the
two poses the same force is sampled (``points`` poses); the motion does not follow that
segment and a moving joint can pass a pose it cannot hold, so a violation there is a warning,
not a refusal.

No order is rejected from one simulation at default start and switching values: such a
simulation is not a solved motion, and on the built-in models it flags feasible orders
(planar2r's optimal order (1,2) among them). Joint indices are 0-based here.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

STATIC_POINTS = 64  # poses sampled on the segment q^0 -> q^f, ends included


@dataclass(frozen=True)
class StaticViolation:
    """A pose that joint ``joint`` cannot hold at rest.

    ``needed`` is the static force closest to the bounds (N m or N, signed), ``bound`` the
    bound it passes (``upper`` or ``lower``), ``fraction`` the pose's place s on
    q = q^0 + s (q^f - q^0) (0: start, 1: target).
    """

    joint: int
    needed: float
    bound: float
    fraction: float
    q: tuple[float, ...]

    @property
    def pose(self) -> str:
        return "start" if self.fraction == 0.0 else "target" if self.fraction == 1.0 else "path"

    def message(self, model) -> str:
        from .report import _unit

        unit = _unit(model, self.joint)[1]
        where = {"start": "start pose", "target": "target pose"}.get(
            self.pose, f"pose at s = {self.fraction:.3f} of the straight segment start -> target")
        side = "upper" if self.needed > self.bound else "lower"
        return (f"joint {self.joint + 1} cannot hold the {where} at rest: it needs {self.needed:.6g} {unit}, "
                f"its {side} bound is {self.bound:.6g} {unit}")

    def as_json(self) -> dict:
        """JSON keys (joint numbered from 1)."""
        return {"joint": self.joint + 1, "needed": self.needed, "bound": self.bound,
                "pose": self.pose, "fraction": self.fraction, "q": list(self.q)}


@dataclass(frozen=True)
class StaticCheck:
    """Outcome of :func:`static_check`: ``violation`` at the start or target (None: both
    poses can be held), ``path_warnings`` (the worst pose per joint on the segment's
    interior), the sampled static forces (points, n) and the time taken (s)."""

    violation: StaticViolation | None
    path_warnings: tuple[StaticViolation, ...]
    forces: np.ndarray = field(repr=False)
    seconds: float

    @property
    def feasible(self) -> bool:
        return self.violation is None


def static_friction(model) -> np.ndarray:
    """Static (breakaway) friction magnitude per joint (N m or N); zero when the model has none.

    From :attr:`ManipulatorModel.static_friction` (a URDF's ``<dynamics friction>``).
    """
    return np.abs(np.asarray(model.static_friction, dtype=float).reshape(model.n))


def _inverse_dynamics(compiled):
    if compiled.library is not None:
        return compiled.native("inverse_dynamics")
    f = compiled.functions.inverse_dynamics
    return lambda q, qd, qdd: np.asarray(f(q, qd, qdd), dtype=float).ravel()


def static_check(compiled, points: int = STATIC_POINTS) -> StaticCheck:
    """Static holding forces at ``points`` poses on q^0 -> q^f against the actuator bounds.

    Parameters
    ----------
    compiled : CompiledModel
        The model; its compiled ``inverse_dynamics`` is evaluated with qdot = qddot = 0.
    points : int
        Poses sampled on the segment, both ends included (>= 2).

    Returns
    -------
    StaticCheck
    """
    t0 = time.perf_counter()
    model = compiled.model
    n = model.n
    q0, qf = np.asarray(model.task.start, float), np.asarray(model.task.target, float)
    upper, lower = np.asarray(model.bounds.upper, float), np.asarray(model.bounds.lower, float)
    fs = static_friction(model)
    inverse = _inverse_dynamics(compiled)
    fractions = np.linspace(0.0, 1.0, max(int(points), 2))
    zeros = np.zeros(n)
    forces = np.array([np.asarray(inverse(q0 + s * (qf - q0), zeros, zeros), dtype=float).ravel()
                       for s in fractions])
    low_end, high_end = forces - fs, forces + fs  # forces that hold each pose
    over, under = low_end - upper, lower - high_end  # > 0: the bound cannot hold the pose
    excess = np.maximum(over, under)
    end_violation, warnings = None, []
    for k in (0, len(fractions) - 1):  # start, then target
        bad = np.flatnonzero(excess[k] > 0.0)
        if bad.size and end_violation is None:
            j = int(bad[np.argmax(excess[k, bad])])
            end_violation = _violation(j, k, fractions, over, low_end, high_end, upper, lower, q0, qf)
    for j in range(n):
        interior = excess[1:-1, j]
        if interior.size and interior.max() > 0.0:
            k = 1 + int(np.argmax(interior))
            warnings.append(_violation(j, k, fractions, over, low_end, high_end, upper, lower, q0, qf))
    return StaticCheck(violation=end_violation, path_warnings=tuple(warnings), forces=forces,
                       seconds=time.perf_counter() - t0)


def _violation(j, k, fractions, over, low_end, high_end, upper, lower, q0, qf) -> StaticViolation:
    s = float(fractions[k])
    if over[k, j] > 0.0:
        needed, bound = float(low_end[k, j]), float(upper[j])
    else:
        needed, bound = float(high_end[k, j]), float(lower[j])
    q = tuple(float(v) for v in q0 + s * (qf - q0))
    return StaticViolation(joint=j, needed=needed, bound=bound, fraction=s, q=q)
