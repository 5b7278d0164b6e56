"""The validated input spec of a manipulator: coordinates, parameters, energies or equations,
actuator bounds, task and position limits.

Conventions: coordinates are named strings (``q1``); their velocities are the symbols
``<name>_dot``. Joints are 0-based in Python APIs, 1-based in the CLI and JSON. Units are SI
(rad or m for coordinates, N m or N for forces).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
import sympy as sp


@dataclass(frozen=True)
class ActuatorBounds:
    """Force/torque bounds per joint: ``lower`` = R^d < ``upper`` = R^a (N m or N)."""

    upper: tuple[float, ...]
    lower: tuple[float, ...]


@dataclass(frozen=True)
class Task:
    """Point-to-point task at rest: q^0 -> q^f (eqs. 2-3), tolerance eps of eq. (9)."""

    start: tuple[float, ...]
    target: tuple[float, ...]
    tolerance: tuple[float, ...]

    @property
    def signs(self) -> np.ndarray:
        """sign_i = sign(q^f_i - q^0_i) (eq. 4); 0 for a joint with zero travel."""
        return np.sign(np.asarray(self.target) - np.asarray(self.start))


@dataclass(frozen=True)
class PositionLimits:
    """Position bounds per coordinate (rad or m); ``inf`` where a side is unbounded."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]


@dataclass(frozen=True)
class SerialLink:
    """One link of a serial arm in standard Denavit-Hartenberg convention.

    The joint variable adds to ``theta`` (revolute) or ``d`` (prismatic). ``com`` is the
    centre of mass in the link frame (m), ``inertia`` the 3x3 inertia tensor about the
    centre of mass in the link frame (kg m^2), ``mass`` in kg.
    """

    joint: str  # "revolute" | "prismatic"
    a: float
    alpha: float
    d: float
    theta: float
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[tuple[float, float, float], ...]
    motor_inertia: float = 0.0  # reflected rotor inertia G^2 Jm added to M_ii (kg m^2)


@dataclass(frozen=True)
class SerialArm:
    """A serial arm from a DH table; gravity vector in the base frame (m/s^2)."""

    links: tuple[SerialLink, ...]
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    convention: str = "standard"  # "standard" | "modified" DH


@dataclass(frozen=True)
class ManipulatorModel:
    """A manipulator: exactly one of (``kinetic``), (``mass_matrix``, ``bias``) or
    (``serial_arm``) describes the dynamics.

    ``kinetic``/``potential`` are sympy expressions in the coordinate symbols, velocity
    symbols ``<q>_dot`` and parameter symbols; ``generalized_forces`` are non-conservative
    forces Q (e.g. viscous friction ``-b*q1_dot``) so that M qddot + N = R with
    N = (dM/dt) qdot - dT/dq + dV/dq - Q.
    """

    name: str
    coordinates: tuple[str, ...]
    parameters: Mapping[str, float]
    bounds: ActuatorBounds
    task: Task
    kinetic: sp.Expr | None = None
    potential: sp.Expr | None = None
    generalized_forces: tuple[sp.Expr, ...] | None = None
    mass_matrix: sp.Matrix | None = None
    bias: tuple[sp.Expr, ...] | None = None
    serial_arm: SerialArm | None = None
    limits: PositionLimits | None = None
    description: str = ""
    source: str = "<python>"

    @property
    def n(self) -> int:
        """Number of degrees of freedom."""
        return len(self.coordinates)

    @property
    def q(self) -> tuple[sp.Symbol, ...]:
        """Coordinate symbols."""
        return tuple(sp.Symbol(c, real=True) for c in self.coordinates)

    @property
    def u(self) -> tuple[sp.Symbol, ...]:
        """Velocity symbols ``<q>_dot``."""
        return tuple(sp.Symbol(f"{c}_dot", real=True) for c in self.coordinates)

    @property
    def parameter_symbols(self) -> dict[sp.Symbol, float]:
        """Parameter symbol -> value."""
        return {sp.Symbol(k, real=True): float(v) for k, v in self.parameters.items()}
