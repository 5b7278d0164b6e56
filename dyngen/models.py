"""Built-in models: the paper's example and a few standard arms.

- ``polar``: the paper's eq. (10) manipulator (Fig. 3 without its vertical axis), with the
  paper's parameters, bounds and task.
- ``cylindrical``: the full 3-DOF machine of Fig. 3: rotation q1 about the vertical
  column, radial extension q2, and an independent vertical axis q3 (m) that lifts links 2
  and 3 and the gripper (m1 + m2 + M = 407 kg) against gravity.
- ``planar2r`` and ``planar<N>`` (N = 2..20): planar arms in a vertical plane under
  gravity (:func:`dyngen.arms.planar_chain`).
- ``puma560``: the PUMA 560 from its standard DH and inertial parameters
  (:func:`dyngen.arms.puma560`).
"""
from __future__ import annotations

import math
import re
from typing import Callable

from .errors import ModelError
from .model import ManipulatorModel, make_model

POLAR_PARAMETERS = {"J": 193.0, "m1": 210.0, "m2": 97.0, "M": 100.0, "a": 1.0}
"""J = J1 + J2 (kg m^2), m1 mass of link 2, m2 mass of link 3, M gripper + tip mass (kg),
a distance between the mass centre of M and S (m). m1 does not enter eq. (10)."""

POLAR_KINETIC = "(J + m2*q2**2 + M*(q2 + a)**2)*q1_dot**2/2 + (m2 + M)*q2_dot**2/2"


def polar() -> ManipulatorModel:
    """The paper's example: eq. (10), m2 = 97, M = 100 kg, a = 1 m, J1 + J2 = 193 kg m^2."""
    return make_model(
        "polar", ["q1", "q2"], parameters=POLAR_PARAMETERS, kinetic=POLAR_KINETIC, potential="0",
        upper=[600.0, 500.0], lower=[-600.0, -500.0], start=[0.0, 0.0], target=[2.0, 1.0],
        tolerance=[0.01, 0.01], joint_types=["revolute", "prismatic"], source="built-in polar",
        description="Polar manipulator of the paper, eq. (10): rotation q1 (rad), radial position q2 (m)")


def cylindrical() -> ManipulatorModel:
    """Fig. 3 with its vertical axis q3 (m): gravity g = 9.81 m/s^2 acts on m1 + m2 + M.

    The vertical axis is independent of (q1, q2), as the paper says; its holding force is
    (m1 + m2 + M) g = 3992.7 N, inside its bounds of +-6000 N.
    """
    params = dict(POLAR_PARAMETERS, g=9.81)
    return make_model(
        "cylindrical", ["q1", "q2", "q3"], parameters=params,
        kinetic=POLAR_KINETIC + " + (m1 + m2 + M)*q3_dot**2/2", potential="(m1 + m2 + M)*g*q3",
        upper=[600.0, 500.0, 6000.0], lower=[-600.0, -500.0, -6000.0],
        start=[0.0, 0.0, 0.0], target=[2.0, 1.0, 0.5], tolerance=[0.01, 0.01, 0.01],
        limits=([-math.pi, 0.0, 0.0], [math.pi, 1.2, 1.0]), joint_types=["revolute", "prismatic", "prismatic"],
        source="built-in cylindrical",
        description="Cylindrical manipulator of the paper's Fig. 3: q1 (rad), q2 (m), vertical q3 (m)")


def _serial(name: str, arm, upper, start, target, description: str) -> ManipulatorModel:
    n = len(arm.links)
    return make_model(name, [f"q{i + 1}" for i in range(n)], serial_arm=arm, upper=upper,
                      lower=[-u for u in upper], start=start, target=target,
                      tolerance=[0.01] * n, source=f"built-in {name}", description=description)


def planar_torque_bounds(arm, factor: float = 2.0, g: float = 9.81) -> list[float]:
    """``factor`` x the largest static torque of each joint of a planar chain (arm stretched
    horizontally), rounded up to 10 N m: every posture can be held, with margin to move."""
    bounds = []
    for i in range(len(arm.links)):
        torque, reach = 0.0, 0.0
        for link in arm.links[i:]:
            torque += link.mass * g * (reach + link.a / 2)
            reach += link.a
        bounds.append(10.0 * math.ceil(factor * torque / 10.0))
    return bounds


def planar2r() -> ManipulatorModel:
    """Two-link planar arm in a vertical plane under gravity (:func:`dyngen.arms.planar2r`):
    from hanging straight down to link 1 horizontal with link 2 pointing up. Bounds 250 and
    150 N m: 1.6 and 5 times the largest static torques (157, 29 N m); the elbow's margin is
    what holds link 2 against the coupling torque while the shoulder accelerates (with
    twice the static torques, 380/60 N m, no P-control exists for this task)."""
    from .arms import planar2r as arm

    return _serial("planar2r", arm(), [250.0, 150.0], [-math.pi / 2, 0.0], [0.0, math.pi / 2],
                   "Planar 2R arm under gravity, joint angles (rad)")


def planar(n_links: int) -> ManipulatorModel:
    """Planar N-link arm under gravity (:func:`dyngen.arms.planar_chain`), hanging start;
    bounds of twice the largest static torque of each joint."""
    from .arms import planar_chain

    arm = planar_chain(n_links)
    upper = planar_torque_bounds(arm)
    start = [-math.pi / 2] + [0.0] * (n_links - 1)
    target = [-math.pi / 2 + 0.5] + [0.3] * (n_links - 1)
    return _serial(f"planar{n_links}", arm, upper, start, target,
                   f"Planar {n_links}-link arm under gravity, joint angles (rad)")


def puma560() -> ManipulatorModel:
    """PUMA 560 (:func:`dyngen.arms.puma560`); the task moves the first three joints."""
    from .arms import puma560 as arm, puma560_torque_limits

    return _serial("puma560", arm(), list(puma560_torque_limits()), [0.0] * 6,
                   [1.0, -0.5, 0.5, 0.0, 0.0, 0.0], "PUMA 560, standard DH, joint angles (rad)")


BUILTIN: dict[str, Callable[[], ManipulatorModel]] = {
    "polar": polar,
    "cylindrical": cylindrical,
    "planar2r": planar2r,
    "puma560": puma560,
}
PLANAR_FAMILY = re.compile(r"planar(\d+)$")


def builtin_names() -> list[str]:
    """Names of the fixed built-in models (plus the family ``planar<N>``)."""
    return sorted(BUILTIN)


def get_model(name: str) -> ManipulatorModel:
    """A built-in model by name (``polar``, ``cylindrical``, ``planar2r``, ``planar<N>``, ``puma560``)."""
    if name in BUILTIN:
        return BUILTIN[name]()
    match = PLANAR_FAMILY.match(name)
    if match and 2 <= int(match.group(1)) <= 30:
        return planar(int(match.group(1)))
    raise ModelError(f"unknown model {name!r}: not a file and not a built-in "
                     f"({', '.join(builtin_names())}, planar<N> for N = 2..30)")


def resolve_model(spec: str) -> ManipulatorModel:
    """A model from a CLI argument: a built-in name or a path to a TOML or URDF file."""
    from pathlib import Path

    from .model import load_model

    if spec.endswith((".toml", ".urdf")) or "/" in spec or Path(spec).is_file():
        return load_model(spec)
    return get_model(spec)
