"""Equations of motion of a serial arm given by a Denavit-Hartenberg table.

M(q) qddot + N(q, qdot) = R (eq. 1) is built by the recursive Newton-Euler algorithm
(Luh, Walker & Paul 1980) run on sympy expressions, without simplify or expand, so that
shared subexpressions stay shared and the work grows about linearly with the number of
links per pass:

.. code:: text

    N          = RNEA(q, qdot, qddot = 0)   with gravity
    M[:, j]    = RNEA(q, 0,    qddot = e_j) without gravity,  plus motor inertia on M[j, j]
    T          = 1/2 qdot^T M qdot
    V          = -sum_i m_i g . p_com_i(q)

A second derivation, :func:`serial_arm_equations_lagrange`, forms the same equations in
the classic closed form (link Jacobians, Lagrange's equations); it is meant for tests on
small arms and grows much faster with the number of links.

Kinematics
----------
Standard DH (``convention="standard"``): link frame i is placed from frame i-1 by

.. code:: text

    T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)

and joint i moves about/along z_{i-1}. Modified DH (``convention="modified"``, Craig):
the link's ``a``/``alpha`` are a_{i-1}/alpha_{i-1} and

.. code:: text

    T_i = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)

with joint i about/along z_i. The joint variable adds to ``theta`` (revolute) or ``d``
(prismatic). Centres of mass and inertia tensors (about the centre of mass) are given in
link frame i.

Internally both conventions become one chain of *body frames* B_i whose z axis is joint
i's axis: B_i = B_{i-1} Rx(alpha) Tx(a) Rz(theta_i) Tz(d_i), where (a, alpha) are link
i-1's for standard DH (none for the first link) and link i's own for modified DH. For
standard DH the inertial data are moved from link frame i = B_i Tx(a_i) Rx(alpha_i) into
B_i.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import sympy as sp

from .errors import ModelError
from .bodytree import SNAP_TOL, BodyTree, from_serial_arm, snap_float  # noqa: F401
from .model import SerialArm, SerialLink

JOINT_KINDS = ("revolute", "prismatic")
CONVENTIONS = ("standard", "modified")

Vec = list  # a 3-vector of sympy expressions
_ZERO = sp.Integer(0)
_Z_AXIS = [sp.Integer(0), sp.Integer(0), sp.Integer(1)]


@dataclass(frozen=True)
class SerialEquations:
    """M(q) qddot + N(q, qdot) = R of a serial arm, with its energies.

    Attributes
    ----------
    mass_matrix : sympy.Matrix, shape (n, n)
        M(q), symmetric, including the reflected motor inertias on the diagonal.
    bias : sympy.Matrix, shape (n, 1)
        N(q, qdot): Coriolis, centrifugal and gravity terms.
    kinetic : sympy.Expr
        T = 1/2 qdot^T M qdot.
    potential : sympy.Expr
        V = -sum_i m_i g . p_com_i (zero at the base origin).
    """

    mass_matrix: sp.Matrix
    bias: sp.Matrix
    kinetic: sp.Expr
    potential: sp.Expr


@dataclass(frozen=True)
class LinkBody:
    """One body of the tree in sympy numbers: B_i = B_parent Trans(p) Rot(R_c) J(q_i + offset)
    with the joint axis z (the frames of :meth:`dyngen.bodytree.BodyTree.aligned`)."""

    prismatic: bool
    parent: int
    rot_c: np.ndarray  # R_c, object array, exact ints where an entry is 0 or +-1
    translation: Vec
    offset: float
    mass: sp.Expr
    com: Vec  # centre of mass in B_i
    inertia: list  # 3x3 inertia about the com, in B_i
    motor_inertia: sp.Expr  # armature
    damping: sp.Expr
    friction: sp.Expr


@dataclass(frozen=True)
class _Joint:
    """Symbolic joint quantities shared by every Newton-Euler pass."""

    body: LinkBody
    cos: sp.Expr
    sin: sp.Expr
    offset: Vec  # origin of B_i from the origin of the parent's frame, in the parent's frame

    def to_child(self, v: Vec) -> Vec:
        """Express a parent-frame vector in B_i: Rz(theta)^T R_c^T v."""
        x, y, z = _matvec(self.body.rot_c.T, v)
        c, s = self.cos, self.sin
        return [_mul(c, x) + _mul(s, y), _mul(c, y) - _mul(s, x), z]

    def to_parent(self, v: Vec) -> Vec:
        """Express a B_i vector in the parent's frame: R_c Rz(theta) v."""
        x, y, z = v
        c, s = self.cos, self.sin
        return _matvec(self.body.rot_c, [_mul(c, x) - _mul(s, y), _mul(s, x) + _mul(c, y), z])


def serial_arm_equations(arm: SerialArm, q: Sequence[sp.Symbol],
                         u: Sequence[sp.Symbol]) -> SerialEquations:
    """Derive M(q), N(q, qdot), T and V of a DH table by recursive Newton-Euler.

    Parameters
    ----------
    arm : SerialArm
        The DH table, inertial data and gravity (all numeric).
    q : sequence of sympy.Symbol, length n
        Joint coordinates (rad for revolute, m for prismatic joints).
    u : sequence of sympy.Symbol, length n
        Joint velocities.

    Returns
    -------
    SerialEquations
        Expressions whose only symbols are ``q`` and ``u``.

    Raises
    ------
    ModelError
        If the arm is malformed (see :func:`link_bodies`) or ``q``/``u`` do not have one
        entry per link.
    """
    link_bodies(arm)
    return tree_equations(from_serial_arm(arm), q, u)


def tree_equations(tree: BodyTree, q: Sequence[sp.Symbol], u: Sequence[sp.Symbol]) -> SerialEquations:
    """M(q), N(q, qdot), T and V of a body tree by recursive Newton-Euler (module docstring).

    N includes the joint terms damping_i * qdot_i + friction_i * sign(qdot_i); M the
    armature on its diagonal.
    """
    bodies = tree_bodies(tree)
    _check_symbols(bodies, q, u)
    joints = _joints(bodies, q)
    n = len(joints)
    zeros = [_ZERO] * n
    gravity = [_num(x) for x in tree.gravity]
    bias = _rnea(joints, list(u), zeros, gravity)
    for i, (body, ui) in enumerate(zip(bodies, u)):
        if body.damping != 0:
            bias[i] = bias[i] + body.damping * ui
        if body.friction != 0:
            bias[i] = bias[i] + body.friction * sp.sign(ui)
    columns = [_rnea(joints, zeros, _unit(n, j), [_ZERO] * 3) for j in range(n)]
    M = sp.zeros(n, n)
    for j in range(n):
        M[j, j] = columns[j][j] + bodies[j].motor_inertia
        for i in range(j + 1, n):
            M[i, j] = M[j, i] = columns[j][i]
    return SerialEquations(M, sp.Matrix(bias), _kinetic(M, u), _potential(joints, gravity))


def serial_arm_equations_lagrange(arm: SerialArm, q: Sequence[sp.Symbol],
                                  u: Sequence[sp.Symbol]) -> SerialEquations:
    """Derive the same equations as :func:`serial_arm_equations` in closed form.

    Forward kinematics gives each centre of mass p_i(q) and rotation R_i(q) in the base
    frame; with J_i = dp_i/dq and the angular velocity w_i = sum_{revolute j <= i} z_j u_j,

    .. code:: text

        T = 1/2 sum_i (m_i |J_i u|^2 + w_i^T R_i I_i R_i^T w_i) + 1/2 sum_j Jm_j u_j^2
        M = d^2 T / du^2
        N_i = sum_jk (dM_ij/dq_k - 1/2 dM_jk/dq_i) u_j u_k + dV/dq_i

    The cost grows quickly with the number of links: use it to check small arms.
    """
    link_bodies(arm)
    bodies = tree_bodies(from_serial_arm(arm))
    _check_symbols(bodies, q, u)
    joints = _joints(bodies, q)
    g = [_num(x) for x in arm.gravity]
    u_vec = sp.Matrix(u)
    rot, origin = [[_num(float(i == j)) for j in range(3)] for i in range(3)], [_ZERO] * 3
    omega = sp.zeros(3, 1)
    kinetic, potential = _ZERO, _ZERO
    for i, joint in enumerate(joints):
        origin = [o + x for o, x in zip(origin, _matvec(rot, joint.offset))]
        rot = _matmul(_matmul(rot, joint.body.rot_c), _rz(joint.cos, joint.sin))
        if not joint.body.prismatic:  # joint axis = z of B_i
            omega = omega + sp.Matrix([rot[k][2] for k in range(3)]) * u_vec[i]
        com = sp.Matrix([o + x for o, x in zip(origin, _matvec(rot, joint.body.com))])
        v_com = com.jacobian(sp.Matrix(q)) * u_vec
        R = sp.Matrix(rot)
        inertia = R * sp.Matrix(joint.body.inertia) * R.T
        kinetic += (joint.body.mass * (v_com.T * v_com)[0, 0] + (omega.T * inertia * omega)[0, 0]) / 2
        potential -= joint.body.mass * _dot(g, list(com))
    kinetic += sum((b.motor_inertia * uj ** 2 / 2 for b, uj in zip(bodies, u)), _ZERO)
    M = sp.hessian(kinetic, u)
    n = len(q)
    bias = sp.zeros(n, 1)
    for i in range(n):
        total = sp.diff(potential, q[i])
        for j in range(n):
            for k in range(n):
                total += (sp.diff(M[i, j], q[k]) - sp.diff(M[j, k], q[i]) / 2) * u[j] * u[k]
        bias[i] = total
    return SerialEquations(M, bias, kinetic, potential)


# --- validation and set-up -------------------------------------------------------------

def link_bodies(arm: SerialArm) -> list[LinkBody]:
    """Validate ``arm`` and convert it to the internal body chain.

    Raises
    ------
    ModelError
        On an unknown convention or joint kind, a negative mass, a non-finite number, an
        inertia that is not a symmetric 3x3 or a com that is not a 3-vector (every
        problem is reported in one message).
    """
    problems = []
    if arm.convention not in CONVENTIONS:
        problems.append(f"`convention` must be one of {CONVENTIONS}, got {arm.convention!r}")
    if len(arm.links) == 0:
        problems.append("`links` is empty; give at least one link")
    if len(arm.gravity) != 3 or not np.all(np.isfinite(np.asarray(arm.gravity, dtype=float))):
        problems.append(f"`gravity` must be a finite 3-vector, got {arm.gravity!r}")
    for i, link in enumerate(arm.links):
        problems.extend(f"links[{i}]: {p}" for p in _link_problems(link))
    if problems:
        raise ModelError("serial arm: " + "; ".join(problems))
    return tree_bodies(from_serial_arm(arm))


def tree_bodies(tree: BodyTree) -> list[LinkBody]:
    """The z-aligned bodies of ``tree`` in sympy numbers (raises ModelError if malformed)."""
    problems = tree.problems()
    if problems:
        raise ModelError("body tree: " + "; ".join(problems))
    return [LinkBody(
        prismatic=b.prismatic, parent=b.parent, rot_c=np.array(b.rotation, dtype=object),
        translation=[_num(x) for x in b.translation], offset=float(b.offset), mass=_num(b.mass),
        com=[_num(c) for c in b.com], inertia=[[_num(x) for x in row] for row in b.inertia],
        motor_inertia=_num(b.armature), damping=_num(b.damping), friction=_num(b.friction))
        for b in tree.aligned().bodies]


def _link_problems(link: SerialLink) -> list[str]:
    problems = []
    if link.joint not in JOINT_KINDS:
        problems.append(f"`joint` must be one of {JOINT_KINDS}, got {link.joint!r}")
    scalars = {"a": link.a, "alpha": link.alpha, "d": link.d, "theta": link.theta,
               "mass": link.mass, "motor_inertia": link.motor_inertia}
    for name, value in scalars.items():
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            problems.append(f"`{name}` must be a finite number, got {value!r}")
    if isinstance(link.mass, (int, float)) and link.mass < 0:
        problems.append(f"`mass` must be >= 0, got {link.mass}")
    if isinstance(link.motor_inertia, (int, float)) and link.motor_inertia < 0:
        problems.append(f"`motor_inertia` must be >= 0, got {link.motor_inertia}")
    try:
        com = np.asarray(link.com, dtype=float)
        inertia = np.asarray(link.inertia, dtype=float)
    except (TypeError, ValueError):
        return problems + ["`com` and `inertia` must be numeric"]
    if com.shape != (3,) or not np.all(np.isfinite(com)):
        problems.append(f"`com` must be a finite 3-vector, got {link.com!r}")
    if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
        problems.append(f"`inertia` must be a finite 3x3 matrix, got {link.inertia!r}")
    elif not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(inertia).max())):
        problems.append("`inertia` must be symmetric")
    return problems


def _check_symbols(bodies: Sequence[LinkBody], q: Sequence[sp.Symbol], u: Sequence[sp.Symbol]) -> None:
    if len(q) != len(bodies) or len(u) != len(bodies):
        raise ModelError(f"serial arm: {len(bodies)} links need {len(bodies)} coordinates and "
                         f"velocities, got {len(q)} and {len(u)}")


def _joints(bodies: Sequence[LinkBody], q: Sequence[sp.Symbol]) -> list[_Joint]:
    joints = []
    for body, qi in zip(bodies, q):
        x = _add_offset(qi, body.offset)
        if body.prismatic:
            cos, sin = sp.Integer(1), _ZERO
            offset = _add(body.translation, _matvec(body.rot_c, [_ZERO, _ZERO, x]))
        else:
            cos, sin = sp.cos(x), sp.sin(x)
            offset = list(body.translation)
        joints.append(_Joint(body, cos, sin, offset))
    return joints


def _unit(n: int, j: int) -> list[sp.Expr]:
    return [sp.Integer(int(k == j)) for k in range(n)]


# --- recursive Newton-Euler ------------------------------------------------------------

def _rnea(joints: Sequence[_Joint], qd: Sequence[sp.Expr], qdd: Sequence[sp.Expr],
          gravity: Vec) -> list[sp.Expr]:
    """Joint forces R = M qdd + N(q, qd) of the rigid bodies for gravity ``gravity``.

    Outward pass: angular velocity w, angular acceleration wd and linear acceleration a of
    each body origin, all in body coordinates; the base accelerates by -g. Inward pass:
    force f and moment n (about the body origin) exerted on body i by its parent.
    """
    base = ([_ZERO] * 3, [_ZERO] * 3, [-g for g in gravity])
    states, forces, moments = [], [], []
    for joint, qdi, qddi in zip(joints, qd, qdd):
        w, wd, acc = states[joint.body.parent] if joint.body.parent >= 0 else base
        p = joint.offset
        acc = joint.to_child(_add(acc, _cross(wd, p), _cross(w, _cross(w, p))))
        w_in, wd_in = joint.to_child(w), joint.to_child(wd)
        if joint.body.prismatic:
            w, wd = w_in, wd_in
            acc = _add(acc, _scale(2 * qdi, _cross(w, _Z_AXIS)), _scale(qddi, _Z_AXIS))
        else:
            w = _add(w_in, _scale(qdi, _Z_AXIS))
            wd = _add(wd_in, _scale(qddi, _Z_AXIS), _scale(qdi, _cross(w_in, _Z_AXIS)))
        states.append((w, wd, acc))
        body = joint.body
        acc_com = _add(acc, _cross(wd, body.com), _cross(w, _cross(w, body.com)))
        forces.append(_scale(body.mass, acc_com))
        moments.append(_add(_matvec(body.inertia, wd), _cross(w, _matvec(body.inertia, w)),
                            _cross(body.com, forces[-1])))
    tau = [_ZERO] * len(joints)
    for i in reversed(range(len(joints))):
        f, n = forces[i], moments[i]
        tau[i] = f[2] if joints[i].body.prismatic else n[2]
        parent = joints[i].body.parent
        if parent >= 0:
            f_p = joints[i].to_parent(f)
            forces[parent] = _add(forces[parent], f_p)
            moments[parent] = _add(moments[parent], joints[i].to_parent(n), _cross(joints[i].offset, f_p))
    return tau


def _kinetic(M: sp.Matrix, u: Sequence[sp.Symbol]) -> sp.Expr:
    """T = 1/2 u^T M u from the lower triangle of M.

    Summed term by term: sympy's Matrix product asks assumption queries of every entry,
    which walk the unshared expression trees.
    """
    terms = []
    for i in range(len(u)):
        terms.append(_mul(M[i, i], u[i] ** 2 / 2))
        terms.extend(_mul(M[i, j], u[i] * u[j]) for j in range(i))
    return sp.Add(*terms)


def _potential(joints: Sequence[_Joint], gravity: Vec) -> sp.Expr:
    """V = -sum_i m_i g . p_com_i, with g carried into each body frame (no rotation matrices).

    g . p_com_i = g . p_parent + g_parent . offset_i + g_i . com_i, where g_k is g in B_k.
    """
    frames = []  # (g . origin of B_i, g in B_i)
    terms = []
    for joint in joints:
        height, g = frames[joint.body.parent] if joint.body.parent >= 0 else (_ZERO, list(gravity))
        height = height + _dot(g, joint.offset)
        g = joint.to_child(g)
        frames.append((height, g))
        if joint.body.mass != 0:
            terms.append(-joint.body.mass * (height + _dot(g, joint.body.com)))
    return sp.Add(*terms)


# --- arithmetic on 3-vectors of sympy expressions ---------------------------------------

def _add(*vs: Vec) -> Vec:
    return [sp.Add(*xs) for xs in zip(*vs)]


def _mul(a, b) -> sp.Expr:
    """a * b, returning 0 without evaluating when a factor is zero.

    sympy's ``0 * x`` asks whether x is finite, a query that walks the whole expression
    tree (not the shared DAG); on the nested expressions of a long chain that is
    exponential in the number of links.
    """
    a, b = _num_or_expr(a), _num_or_expr(b)
    if _is_zero(a) or _is_zero(b):
        return _ZERO
    return a * b


def _is_zero(x: sp.Expr) -> bool:
    return x is _ZERO or (x.is_Number and x == 0)


def _scale(s: sp.Expr, v: Vec) -> Vec:
    return [_mul(s, x) for x in v]


def _dot(a: Vec, b: Vec) -> sp.Expr:
    return sp.Add(*(_mul(x, y) for x, y in zip(a, b)))


def _cross(a: Vec, b: Vec) -> Vec:
    return [_mul(a[1], b[2]) - _mul(a[2], b[1]), _mul(a[2], b[0]) - _mul(a[0], b[2]),
            _mul(a[0], b[1]) - _mul(a[1], b[0])]


def _matvec(m, v: Vec) -> Vec:
    return [sp.Add(*(_mul(m[i][k], v[k]) for k in range(3))) for i in range(3)]


def _matmul(a, b) -> list:
    return [[sp.Add(*(_mul(a[i][k], b[k][j]) for k in range(3))) for j in range(3)]
            for i in range(3)]


def _rz(c: sp.Expr, s: sp.Expr) -> list:
    return [[c, -s, _ZERO], [s, c, _ZERO], [_ZERO, _ZERO, sp.Integer(1)]]


def _num(x) -> sp.Expr:
    """A sympy number: exact Integer for integral values (keeps structural zeros), else Float."""
    x = float(x)
    return sp.Integer(int(x)) if x.is_integer() else sp.Float(x)


def _num_or_expr(x) -> sp.Expr:
    return x if isinstance(x, sp.Basic) else _num(x)


def _add_offset(qi: sp.Symbol, offset: float) -> sp.Expr:
    return qi + _num(offset) if offset != 0 else qi
