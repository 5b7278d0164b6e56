"""The internal body-tree description of a rigid multibody that every arm form parses into.

A DH table (standard or modified, :func:`from_serial_arm`) and a URDF
(:mod:`dyngen.urdf`) both become a :class:`BodyTree`; the recursive algorithms of
:mod:`dyngen.featherstone` and :mod:`dyngen.serial` take the tree, never the DH table.

Frames
------
Body i hangs from body ``parent`` (-1: the fixed base) by one joint. With ``rotation`` R and
``translation`` p (the joint frame at q = 0 in the parent body's frame) and the joint motion
J(x) (rotation by x about ``axis``, or translation by x along it), body i's frame is

.. code:: text

    B_i = B_parent Trans(p) Rot(R) J(q_i + offset_i)

so ``axis`` is the same vector in the joint frame and in the body frame. The centre of mass
``com`` (m) and the inertia about it (kg m^2) are in B_i. Bodies are ordered so that a
parent comes before its children (depth first for a URDF, as Pinocchio).

Joint terms
-----------
``armature`` (reflected rotor inertia, kg m^2 or kg) adds to M_ii; ``damping`` (N m s/rad
or N s/m) adds damping * qdot_i to N_i; ``friction`` (Coulomb, N m or N) adds
friction * sign(qdot_i) to N_i and is treated specially at rest (docs/DESIGN.md, "Joint
friction").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

SNAP_TOL = 1e-12  # rotation entries within this of 0 or +-1 become exact integers
JOINT_KINDS = ("revolute", "prismatic")
_Z = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Body:
    """One body and the joint that carries it (see module docstring for frames and units)."""

    name: str
    parent: int
    joint: str  # "revolute" | "prismatic"
    rotation: tuple  # 3x3, rows; entries exact ints where they are 0 or +-1
    translation: tuple  # 3 floats
    mass: float
    com: tuple
    inertia: tuple  # 3x3 about the centre of mass, in the body frame
    axis: tuple = _Z
    offset: float = 0.0
    armature: float = 0.0
    damping: float = 0.0
    friction: float = 0.0

    @property
    def prismatic(self) -> bool:
        return self.joint == "prismatic"


@dataclass(frozen=True)
class BodyTree:
    """Bodies in parent-before-child order and the gravity vector in the base frame (m/s^2)."""

    bodies: tuple[Body, ...]
    gravity: tuple = (0.0, 0.0, -9.81)

    @property
    def n(self) -> int:
        return len(self.bodies)

    @property
    def parents(self) -> tuple[int, ...]:
        return tuple(b.parent for b in self.bodies)

    @property
    def is_chain(self) -> bool:
        """Each body's parent is the body before it (a serial chain)."""
        return all(b.parent == i - 1 for i, b in enumerate(self.bodies))

    @property
    def has_friction(self) -> bool:
        return any(b.friction != 0 for b in self.bodies)

    def problems(self) -> list[str]:
        """Every structural problem of the tree (empty when it is well formed)."""
        out = []
        if not self.bodies:
            out.append("the tree has no bodies")
        if len(self.gravity) != 3 or not np.all(np.isfinite(np.asarray(self.gravity, float))):
            out.append(f"gravity must be a finite 3-vector, got {self.gravity!r}")
        for i, b in enumerate(self.bodies):
            where = f"body {b.name!r}"
            if not -1 <= b.parent < i:
                out.append(f"{where}: parent {b.parent} must come before it")
            if b.joint not in JOINT_KINDS:
                out.append(f"{where}: joint must be one of {JOINT_KINDS}, got {b.joint!r}")
            for key in ("mass", "armature", "damping", "friction"):
                value = getattr(b, key)
                if not math.isfinite(value) or value < 0:
                    out.append(f"{where}: {key} must be finite and >= 0, got {value}")
            axis = np.asarray(b.axis, float)
            if axis.shape != (3,) or not abs(np.linalg.norm(axis) - 1) < 1e-9:
                out.append(f"{where}: axis must be a unit 3-vector, got {b.axis!r}")
        return out

    def aligned(self) -> "BodyTree":
        """The same tree with every body frame turned so that its joint axis is z.

        B'_i = B_i A_i with A_i z = axis_i; inertial data and the children's placements are
        re-expressed in B'_i. Bodies whose axis is already z are unchanged (same floats).
        """
        turns = [_turn_to(b.axis) for b in self.bodies]
        out = []
        for b, A in zip(self.bodies, turns):
            rot, trans = b.rotation, b.translation
            if b.parent >= 0 and turns[b.parent] is not None:
                P = turns[b.parent].T
                rot, trans = _mat(P @ _f(rot)), _vec(P @ np.asarray(trans, float))
            if A is not None:
                rot = _mat(_f(rot) @ A)
                com = _vec(A.T @ np.asarray(b.com, float))
                inertia = tuple(tuple(float(x) for x in row) for row in A.T @ np.asarray(b.inertia, float) @ A)
                b = replace(b, com=com, inertia=inertia, axis=_Z)
            out.append(replace(b, rotation=rot, translation=trans))
        return BodyTree(tuple(out), self.gravity)


def from_serial_arm(arm) -> BodyTree:
    """The body tree (a chain, z axes) of a :class:`dyngen.model.SerialArm` DH table.

    B_i = B_{i-1} Rx(alpha) Tx(a) Rz(theta) Tz(d), with (a, alpha) link i-1's (standard DH,
    none for the first link) or link i's own (modified DH); the joint variable adds to theta
    (offset theta, rotation Rx(alpha), translation Tx(a) Rx(alpha) Tz(d)) or to d (offset d,
    rotation Rx(alpha) Rz(theta), translation Tx(a)). Standard-DH inertial data move from
    link frame i = B_i Tx(a_i) Rx(alpha_i) into B_i. The arm must be valid
    (:func:`dyngen.serial.link_bodies` checks it).
    """
    modified = arm.convention == "modified"
    bodies = []
    for i, link in enumerate(arm.links):
        placing = link if modified else (arm.links[i - 1] if i > 0 else None)
        a, alpha = (float(placing.a), float(placing.alpha)) if placing is not None else (0.0, 0.0)
        com, inertia = np.asarray(link.com, dtype=float), np.asarray(link.inertia, dtype=float)
        if not modified:
            rot = np.array(rot_x(link.alpha), dtype=object)  # exact entries, as the sympy path
            com = np.array([link.a, 0.0, 0.0]) + rot @ com
            inertia = rot @ inertia @ rot.T
        rx = rot_x(alpha)
        if link.joint == "prismatic":
            rotation = _mat(_f(rx) @ _f(rot_z(link.theta)))
            translation, offset = (a + 0.0, 0.0, 0.0), float(link.d)
        else:
            d = float(link.d)
            translation = tuple(float(x) + 0.0 for x in (a + rx[0][2] * d, rx[1][2] * d, rx[2][2] * d))
            rotation, offset = rx, float(link.theta)
        bodies.append(Body(
            name=f"link{i + 1}", parent=i - 1, joint=link.joint, rotation=rotation,
            translation=translation, mass=float(link.mass), com=_vec(com),
            inertia=tuple(tuple(float(x) for x in row) for row in inertia), offset=offset,
            armature=float(link.motor_inertia)))
    return BodyTree(tuple(bodies), tuple(float(g) for g in arm.gravity))


# --- small rotation helpers (floats, snapped) --------------------------------------------

def snap_float(x: float) -> float | int:
    """x, or exactly 0, 1 or -1 when within SNAP_TOL of one, so structural zeros stay zeros."""
    for exact in (0, 1, -1):
        if abs(x - exact) < SNAP_TOL:
            return exact
    return x


def rot_x(alpha: float) -> tuple:
    c, s = snap_float(math.cos(alpha)), snap_float(math.sin(alpha))
    return ((1, 0, 0), (0, c, -s), (0, s, c))


def rot_z(theta: float) -> tuple:
    c, s = snap_float(math.cos(theta)), snap_float(math.sin(theta))
    return ((c, -s, 0), (s, c, 0), (0, 0, 1))


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF roll-pitch-yaw: Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp_, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp_ * sr - sy * cr, cy * sp_ * cr + sy * sr],
                     [sy * cp, sy * sp_ * sr + cy * cr, sy * sp_ * cr - cy * sr],
                     [-sp_, cp * sr, cp * cr]])


def snapped(matrix) -> tuple:
    """A 3x3 as rows of floats, exact ints where within SNAP_TOL of 0 or +-1."""
    return _mat(np.asarray(matrix, float))


def _turn_to(axis) -> np.ndarray | None:
    """A rotation A with A z = axis (exact for signed unit axes); None for the z axis."""
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    if np.allclose(a, _Z, rtol=0, atol=SNAP_TOL):
        return None
    if np.allclose(a, (0, 0, -1), rtol=0, atol=SNAP_TOL):
        return np.diag([1.0, -1.0, -1.0])  # Rx(pi)
    v, c = np.cross(_Z, a), float(a[2])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    A = np.eye(3) + K + K @ K / (1 + c)
    return np.array([[float(snap_float(x)) for x in row] for row in A])


def _f(m) -> np.ndarray:
    return np.array([[float(x) for x in row] for row in m])


def _mat(m: np.ndarray) -> tuple:
    return tuple(tuple(snap_float(float(x)) for x in row) for row in m)


def _vec(v) -> tuple:
    return tuple(float(x) + 0.0 for x in v)
