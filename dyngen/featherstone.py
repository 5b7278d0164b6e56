"""Recursive dynamics of a body tree in spatial (6D) vectors, written directly on CasADi SX.

Featherstone's algorithms (R. Featherstone, *Rigid Body Dynamics Algorithms*, Springer
2008, chapters 5-7) on a :class:`dyngen.bodytree.BodyTree` (a DH table is converted by
:func:`dyngen.bodytree.from_serial_arm`; revolute and prismatic joints, a chain or a tree,
gravity in the base frame), with the joint terms of the tree (armature on M_ii, viscous
damping and Coulomb friction in N):

.. code:: text

    rnea(q, qdot, qddot)      -> R = M qddot + N            O(n)    inverse dynamics
    crba(q)                   -> M                          O(n^2)  (M has n^2 entries)
    aba(q, qdot, R)           -> qddot = M^-1 (R - N)       O(n)    forward dynamics
    hybrid_aba(q, qdot, R, moving) -> (qddot, R_full, pivot) O(n)   held joints

No sympy and no symbolic matrix inverse: the expression graph, and so the generated C,
grows linearly with the number of bodies for every function but the mass matrix.

Spatial vectors
---------------
Every quantity is expressed in its body frame B_i (turned so that z is joint i's axis,
:meth:`BodyTree.aligned`) and split into 3-vectors: a motion vector is (w, v) (angular,
linear velocity of the point at the origin), a force vector (n, f) (moment about the
origin, force). A spatial inertia is stored as its three 3x3 blocks ``(A, B, C)`` of
[[A, B], [B^T, C]], A and C symmetric; a rigid body of mass m, first moment h = m c and
rotational inertia Ibar about the origin is (Ibar, h x, m 1). With E = (R_c Rz(theta))^T
the rotation from the parent's frame to B_i (R_c the fixed rotation of the joint) and p
the origin of B_i in the parent's frame:

.. code:: text

    motion to child:  (w, v) -> (E w, E (v + w x p))
    force to parent:  (n, f) -> (E^T n + p x E^T f, E^T f)
    inertia to parent: X^T I X

The base accelerates by -g (linear part), which adds gravity to every body.

Held joints and friction
------------------------
:func:`hybrid_aba` takes ``moving`` (sign_i = +-1 for a moving joint, 0 for a held one:
qddot_i = 0, force unknown), uses moving_i^2 as the mask and stays branch-free in it, so
one function serves every mask. A held joint lets the articulated inertia through
unchanged (the body is rigidly attached to its parent); its force is
S^T (I^A_i a_i + p^A_i) once the accelerations are known. Coulomb friction acts as
-friction_i * moving_i on a moving joint and, on a held joint, as static friction that
takes up to friction_i of the holding force (docs/DESIGN.md, "Joint friction").
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca

from .bodytree import BodyTree, from_serial_arm
from .errors import ModelError
from .functions import ModelFunctions

HELD_PIVOT = 1e300  # pivot reported for a held joint: finite, larger than any real pivot

SX = ca.SX
Vec = list  # a 3-vector of SX scalars (or floats)
Mat = list  # a 3x3 matrix of SX scalars, as a list of rows
_ZERO = SX(0)


@dataclass(frozen=True)
class _Joint:
    """Joint i of the tree: rotation E = Rz(theta)^T R_c^T, offset p, body data."""

    prismatic: bool
    parent: int
    rot_c: tuple  # R_c, 3x3 floats, exact where an entry is 0 or +-1
    cos: SX
    sin: SX
    offset: Vec  # origin of B_i from the origin of the parent's frame, in the parent's frame
    mass: float
    first_moment: Vec  # h = m c in B_i
    inertia: Mat  # Ibar = I_c - m [c]x [c]x, rotational inertia about the origin of B_i
    armature: float
    damping: float
    friction: float

    def to_child(self, v: Vec) -> Vec:
        """E v = Rz(theta)^T R_c^T v (a parent-frame vector in B_i)."""
        x, y, z = _matvec(self.rot_c, v, transpose=True)
        c, s = self.cos, self.sin
        return [c * x + s * y, c * y - s * x, z]

    def to_parent(self, v: Vec) -> Vec:
        """E^T v = R_c Rz(theta) v (a B_i vector in the parent's frame)."""
        x, y, z = v
        c, s = self.cos, self.sin
        return _matvec(self.rot_c, [c * x - s * y, s * x + c * y, z])

    def motion_to_child(self, w: Vec, v: Vec) -> tuple[Vec, Vec]:
        return self.to_child(w), self.to_child(_add(v, _cross(w, self.offset)))

    def force_to_parent(self, n: Vec, f: Vec) -> tuple[Vec, Vec]:
        f_p = self.to_parent(f)
        return _add(self.to_parent(n), _cross(self.offset, f_p)), f_p

    def inertia_to_parent(self, A: Mat, B: Mat, C: Mat) -> tuple[Mat, Mat, Mat]:
        """X^T [[A, B], [B^T, C]] X: rotate the blocks, then shift the origin by p.

        With R = E^T and P = [p]x: A' = R A R^T + K + K^T + P Y^T, B' = R B R^T + Y,
        C' = R C R^T, where K = P (R B R^T)^T and Y = P (R C R^T).
        """
        A_r = _symmetric(self._sandwich(A))
        B_r = self._sandwich(B)
        C_r = _symmetric(self._sandwich(C))
        p = self.offset
        K = _cross_columns(p, _transpose(B_r))
        Y = _cross_columns(p, C_r)
        PYt = _cross_columns(p, _transpose(Y))
        A_new = [[A_r[i][j] + K[i][j] + K[j][i] + PYt[i][j] if i <= j else None
                  for j in range(3)] for i in range(3)]
        B_new = [[B_r[i][j] + Y[i][j] for j in range(3)] for i in range(3)]
        return _symmetric(A_new), B_new, C_r

    def _sandwich(self, M: Mat) -> Mat:
        """R M R^T with R = E^T: R applied to the columns of M, then to the rows."""
        T_cols = [self.to_parent([M[0][k], M[1][k], M[2][k]]) for k in range(3)]  # R M, by columns
        rows = [self.to_parent([T_cols[0][i], T_cols[1][i], T_cols[2][i]]) for i in range(3)]
        return rows  # rows[i] = R (row i of R M) = row i of (R M) R^T


def as_tree(model) -> BodyTree:
    """A :class:`BodyTree`, or the tree of a :class:`dyngen.model.SerialArm` (validated)."""
    if isinstance(model, BodyTree):
        problems = model.problems()
        if problems:
            raise ModelError("body tree: " + "; ".join(problems))
        return model
    from .serial import link_bodies

    link_bodies(model)  # validates the DH table
    return from_serial_arm(model)


def _chain(tree: BodyTree, q: Sequence[SX]) -> list[_Joint]:
    """The joints of the z-aligned tree at ``q``."""
    joints = []
    for body, qi in zip(tree.aligned().bodies, q):
        rot_c = tuple(tuple(float(x) for x in row) for row in body.rotation)
        x = qi + body.offset if body.offset != 0 else qi
        if body.prismatic:
            cos, sin = SX(1), SX(0)
            offset = _add([SX(t) for t in body.translation], _matvec(rot_c, [_ZERO, _ZERO, x]))
        else:
            cos, sin = ca.cos(x), ca.sin(x)
            offset = [SX(t) for t in body.translation]
        m = float(body.mass)
        c = [float(v) for v in body.com]
        h = [m * v for v in c]
        Ic = [[float(v) for v in row] for row in body.inertia]
        # Ibar = Ic - m [c]x [c]x = Ic + m (|c|^2 1 - c c^T), in floats
        cc = sum(v * v for v in c)
        Ibar = [[SX(Ic[i][j] + m * ((cc if i == j else 0.0) - c[i] * c[j])) for j in range(3)]
                for i in range(3)]
        joints.append(_Joint(body.prismatic, body.parent, rot_c, cos, sin, offset, m,
                             [SX(v) for v in h], Ibar, float(body.armature),
                             float(body.damping), float(body.friction)))
    return joints


def _elements(x, n: int, name: str) -> list[SX]:
    """The n scalars of an SX column (or of a sequence of numbers / SX scalars)."""
    if not isinstance(x, SX):
        x = ca.vertcat(*[SX(v) for v in x]) if len(x) else SX(0, 1)
    if x.shape != (n, 1):
        raise ModelError(f"featherstone: `{name}` must have {n} entries (one per joint), "
                         f"got shape {x.shape}")
    return [x[i] for i in range(n)]


def _gravity(tree: BodyTree) -> Vec:
    return [SX(float(g)) for g in tree.gravity]


def _joint_forces(joints: Sequence[_Joint], qd: Sequence[SX], qdd: Sequence[SX] | None,
                  coulomb: Sequence[SX] | None) -> list[SX]:
    """armature qdd + damping qd + friction coulomb, per joint (terms with a zero factor
    left out, so a model without them gets exactly the rigid-body expressions)."""
    out = []
    for i, j in enumerate(joints):
        t = _ZERO
        if qdd is not None and j.armature != 0:
            t = t + j.armature * qdd[i]
        if j.damping != 0:
            t = t + j.damping * qd[i]
        if coulomb is not None and j.friction != 0:
            t = t + j.friction * coulomb[i]
        out.append(t)
    return out


# --- public algorithms -----------------------------------------------------------------

def rnea(model, q, qd, qdd, gravity: bool = True) -> SX:
    """Inverse dynamics R = M(q) qdd + N(q, qd) by the recursive Newton-Euler algorithm.

    Parameters
    ----------
    model : BodyTree or SerialArm
        The bodies, joint terms and gravity.
    q, qd, qdd : casadi.SX (n x 1) or sequence
        Joint positions, velocities and accelerations.
    gravity : bool
        Include gravity (True) or not.

    Returns
    -------
    casadi.SX, n x 1
        Joint forces, including ``armature * qdd``, ``damping * qd`` and
        ``friction * sign(qd)`` (0 at qd = 0).
    """
    tree = as_tree(model)
    n = tree.n
    q, qd, qdd = (_elements(x, n, k) for x, k in ((q, "q"), (qd, "qd"), (qdd, "qdd")))
    joints = _chain(tree, q)
    g = _gravity(tree) if gravity else [_ZERO] * 3
    tau = _rnea(joints, qd, qdd, g)
    extra = _joint_forces(joints, qd, qdd, [ca.sign(x) for x in qd])
    return ca.vertcat(*[t + e if j.armature or j.damping or j.friction else t
                        for t, e, j in zip(tau, extra, joints)])


def crba(model, q) -> SX:
    """The mass matrix M(q) (with armature) by the composite rigid body algorithm, n x n."""
    tree = as_tree(model)
    joints = _chain(tree, _elements(q, tree.n, "q"))
    M = _crba(joints)
    return ca.vertcat(*[ca.horzcat(*row) for row in M])


def aba(model, q, qd, tau) -> SX:
    """Forward dynamics qdd = M^-1 (tau - N) by the articulated body algorithm, n x 1.

    Coulomb friction enters as friction * sign(qd) (0 at qd = 0), as in :func:`rnea`.
    """
    tree = as_tree(model)
    n = tree.n
    q, qd, tau = (_elements(x, n, k) for x, k in ((q, "q"), (qd, "qd"), (tau, "tau")))
    joints = _chain(tree, q)
    extra = _joint_forces(joints, qd, None, [ca.sign(x) for x in qd])
    tau = [t - e if j.damping or j.friction else t for t, e, j in zip(tau, extra, joints)]
    qdd, _, _ = _aba(joints, qd, tau, _gravity(tree), moving=None)
    return ca.vertcat(*qdd)


def hybrid_aba(model, q, qd, tau, moving) -> tuple[SX, SX, SX]:
    """Held-joint dynamics by the articulated body algorithm, branch-free in the mask.

    Parameters
    ----------
    moving : casadi.SX (n x 1) or sequence
        sign_i (+1.0 or -1.0, the direction of motion) for a moving joint (its force
        ``tau_i`` is given; Coulomb friction acts as -friction_i * sign_i), 0.0 for a held
        one (qdd_i = 0, its force unknown).

    Returns
    -------
    qdd : casadi.SX, n x 1
        Accelerations; exactly 0 on held joints.
    tau_full : casadi.SX, n x 1
        ``tau`` on moving joints; on held joints the force the actuator must supply: the
        holding force h_i less the static friction, h_i - clip(h_i, -friction_i, friction_i).
    pivot : casadi.SX, 1 x 1
        The smallest articulated pivot D_i over moving joints (the pivots of an LDL^T
        factorization of the moving joints' mass matrix taken from the tip);
        :data:`HELD_PIVOT` when every joint is held. ``<= 0`` means singular.
    """
    tree = as_tree(model)
    n = tree.n
    q, qd, tau, moving = (_elements(x, n, k) for x, k in
                          ((q, "q"), (qd, "qd"), (tau, "tau"), (moving, "moving")))
    joints = _chain(tree, q)
    mask = [m * m for m in moving]
    extra = _joint_forces(joints, qd, None, moving)
    tau_eff = [t - e if j.damping or j.friction else t for t, e, j in zip(tau, extra, joints)]
    qdd, hold, pivot = _aba(joints, qd, tau_eff, _gravity(tree), moving=mask)
    tau_full = []
    for j, t, h, m, qdi in zip(joints, tau, hold, mask, qd):
        if j.damping != 0:
            h = h + j.damping * qdi
        if j.friction != 0:
            h = h - ca.fmin(ca.fmax(h, -j.friction), j.friction)
        tau_full.append(m * t + (1 - m) * h)
    return ca.vertcat(*qdd), ca.vertcat(*tau_full), pivot


def energy(model, q, qd) -> tuple[SX, SX]:
    """(T, V): T = 1/2 qd^T M qd (armature included), V = -sum_i m_i g . p_com_i."""
    tree = as_tree(model)
    q, qd = _elements(q, tree.n, "q"), _elements(qd, tree.n, "qd")
    joints = _chain(tree, q)
    return _kinetic(joints, qd), _potential(joints, _gravity(tree))


def tree_functions(name: str, model) -> ModelFunctions:
    """The model functions of :func:`dyngen.functions.build_functions` for a body tree.

    Same names (``<name>_mass_matrix``, ``_bias``, ``_forward_dynamics``,
    ``_inverse_dynamics``, ``_held_dynamics``, ``_energy``), inputs and outputs, built from
    the recursive algorithms of this module instead of a sympy M and N.
    """
    tree = as_tree(model)
    n = tree.n
    q, qdot = SX.sym("q", n), SX.sym("qdot", n)
    R, qddot, moving = SX.sym("R", n), SX.sym("qddot", n), SX.sym("moving", n)
    opts = {"cse": True}
    zeros = SX.zeros(n, 1)
    mass_matrix = ca.Function(f"{name}_mass_matrix", [q], [crba(tree, q)], ["q"], ["M"], opts)
    bias = ca.Function(f"{name}_bias", [q, qdot], [rnea(tree, q, qdot, zeros)],
                       ["q", "qdot"], ["N"], opts)
    forward = ca.Function(f"{name}_forward_dynamics", [q, qdot, R], [aba(tree, q, qdot, R)],
                          ["q", "qdot", "R"], ["qddot"], opts)
    inverse = ca.Function(f"{name}_inverse_dynamics", [q, qdot, qddot],
                          [rnea(tree, q, qdot, qddot)], ["q", "qdot", "qddot"], ["R"], opts)
    held = ca.Function(f"{name}_held_dynamics", [q, qdot, R, moving],
                       list(hybrid_aba(tree, q, qdot, R, moving)),
                       ["q", "qdot", "R", "moving"], ["qddot", "R_full", "pivot"], opts)
    kinetic, potential = energy(tree, q, qdot)
    energy_f = ca.Function(f"{name}_energy", [q, qdot], [kinetic, potential],
                           ["q", "qdot"], ["kinetic", "potential"], opts)
    return ModelFunctions(mass_matrix, bias, forward, inverse, held, energy_f, form="articulated-body")


def serial_arm_functions(name: str, arm) -> ModelFunctions:
    """:func:`tree_functions` of a DH table (kept for callers of the DH-only interface)."""
    return tree_functions(name, arm)


# --- the recursions --------------------------------------------------------------------

def _joint_motion(joint: _Joint, x) -> tuple[Vec, Vec]:
    """S x: (x z, 0) for a revolute joint, (0, x z) for a prismatic one."""
    zero = [_ZERO, _ZERO, _ZERO]
    axis = [_ZERO, _ZERO, x]
    return (zero, axis) if joint.prismatic else (axis, zero)


def _project(joint: _Joint, n: Vec, f: Vec) -> SX:
    """S^T (n, f): the z component of the force (prismatic) or of the moment (revolute)."""
    return f[2] if joint.prismatic else n[2]


def _rigid_times(joint: _Joint, w: Vec, v: Vec) -> tuple[Vec, Vec]:
    """I (w, v) of the body alone: (Ibar w + h x v, m v - h x w)."""
    h = joint.first_moment
    return (_add(_matvec(joint.inertia, w), _cross(h, v)),
            _sub(_scale(joint.mass, v), _cross(h, w)))


def _velocities(joints: Sequence[_Joint], qd: Sequence[SX]) -> list[tuple[Vec, Vec]]:
    """Body velocities (w_i, v_i) in body coordinates."""
    base = ([_ZERO] * 3, [_ZERO] * 3)
    out = []
    for joint, qdi in zip(joints, qd):
        w, v = joint.motion_to_child(*(out[joint.parent] if joint.parent >= 0 else base))
        sw, sv = _joint_motion(joint, qdi)
        out.append((_add(w, sw), _add(v, sv)))
    return out


def _velocity_product(joint: _Joint, w: Vec, v: Vec, qdi: SX) -> tuple[Vec, Vec]:
    """c_i = (w_i, v_i) x_m (S qd_i): (w x z, v x z) qd (revolute), (0, w x z) qd (prismatic)."""
    wz = [w[1] * qdi, -w[0] * qdi, _ZERO]  # (w x z) qd
    if joint.prismatic:
        return [_ZERO] * 3, wz
    return wz, [v[1] * qdi, -v[0] * qdi, _ZERO]


def _rnea(joints: Sequence[_Joint], qd: Sequence[SX], qdd: Sequence[SX], g: Vec) -> list[SX]:
    """R = M qdd + N of the rigid bodies (no armature, damping or friction)."""
    base = ([_ZERO] * 3, [-x for x in g])
    forces, accelerations = [], []
    for joint, (w, v), qdi, qddi in zip(joints, _velocities(joints, qd), qd, qdd):
        dw, dv = joint.motion_to_child(*(accelerations[joint.parent] if joint.parent >= 0 else base))
        cw, cv = _velocity_product(joint, w, v, qdi)
        sw, sv = _joint_motion(joint, qddi)
        dw, dv = _add(dw, cw, sw), _add(dv, cv, sv)
        accelerations.append((dw, dv))
        n_a, f_a = _rigid_times(joint, dw, dv)
        n_v, f_v = _rigid_times(joint, w, v)
        # f = I a + v x* (I v), with (w, v) x* (n, f) = (w x n + v x f, w x f)
        forces.append([_add(n_a, _cross(w, n_v), _cross(v, f_v)), _add(f_a, _cross(w, f_v))])
    tau = [_ZERO] * len(joints)
    for i in reversed(range(len(joints))):
        n_i, f_i = forces[i]
        tau[i] = _project(joints[i], n_i, f_i)
        p = joints[i].parent
        if p >= 0:
            n_p, f_p = joints[i].force_to_parent(n_i, f_i)
            forces[p] = [_add(forces[p][0], n_p), _add(forces[p][1], f_p)]
    return tau


def _crba(joints: Sequence[_Joint]) -> list[list[SX]]:
    """M (with armature) from composite rigid inertias (m, h, Ibar), n x n as rows."""
    n = len(joints)
    comp = [(j.mass, list(j.first_moment), [list(r) for r in j.inertia]) for j in joints]
    for i in reversed(range(n)):
        p = joints[i].parent
        if p < 0:
            continue
        m, h, I = comp[i]
        m_p, h_p, I_p = comp[p]
        h_new, I_new = _rigid_to_parent(joints[i], m, h, I)
        comp[p] = (m_p + m, _add(h_p, h_new),
                       [[I_p[r][c] + I_new[r][c] for c in range(3)] for r in range(3)])
    M = [[_ZERO] * n for _ in range(n)]
    for i in range(n):
        m, h, I = comp[i]
        sw, sv = _joint_motion(joints[i], SX(1))
        # F = I^c S: (Ibar w + h x v, m v - h x w)
        nF, fF = _add(_matvec(I, sw), _cross(h, sv)), _sub(_scale(m, sv), _cross(h, sw))
        M[i][i] = _project(joints[i], nF, fF) + joints[i].armature
        k = i
        while joints[k].parent >= 0:
            nF, fF = joints[k].force_to_parent(nF, fF)
            k = joints[k].parent
            M[i][k] = M[k][i] = _project(joints[k], nF, fF)
    return M


def _rigid_to_parent(joint: _Joint, m, h: Vec, I: Mat) -> tuple[Vec, Mat]:
    """(h, Ibar) of a rigid inertia moved into the parent frame (the mass is unchanged).

    h' = R h + m p,  Ibar' = R Ibar R^T - ([p]x [Rh]x + [Rh]x [p]x) - m [p]x [p]x.
    """
    p = joint.offset
    Rh = joint.to_parent(h)
    I_r = _symmetric(joint._sandwich(I))
    # -(P H + H P) with P = [p]x, H = [Rh]x: entry (i, j) = -(p_j Rh_i + Rh_j p_i) + 2 (p . Rh) d_ij
    # -m P P: entry (i, j) = m (|p|^2 d_ij - p_i p_j)
    pRh = _dot(p, Rh)
    pp = _dot(p, p)
    I_new = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            x = I_r[i][j] - (p[i] * Rh[j] + p[j] * Rh[i]) - m * (p[i] * p[j])
            if i == j:
                x = x + 2 * pRh + m * pp
            I_new[i][j] = I_new[j][i] = x
    return _add(Rh, _scale(m, p)), I_new


def _aba(joints: Sequence[_Joint], qd: Sequence[SX], tau: Sequence[SX], g: Vec,
         moving: Sequence[SX] | None):
    """Articulated body algorithm; with ``moving``, the held-joint (hybrid) variant.

    ``moving`` is the 0/1 mask here. Returns (qdd, hold, pivot): ``hold`` the force S^T
    (I^A a + p^A) of every joint with qdd_i = 0 for held joints (meaningful on held joints
    only); the last two are None without ``moving``.
    """
    n = len(joints)
    vel = _velocities(joints, qd)
    bias_acc, IA, pA = [], [], []
    for joint, (w, v), qdi in zip(joints, vel, qd):
        bias_acc.append(_velocity_product(joint, w, v, qdi))
        h = joint.first_moment
        IA.append((joint.inertia, _cross_matrix(h), _scalar_matrix(joint.mass)))
        n_v, f_v = _rigid_times(joint, w, v)
        pA.append((_add(_cross(w, n_v), _cross(v, f_v)), _cross(w, f_v)))
    U, D, u, k = [None] * n, [None] * n, [None] * n, [None] * n
    for i in reversed(range(n)):
        joint = joints[i]
        A, B, C = IA[i]
        if joint.prismatic:  # U = I^A S = column 5: (B[:, 2], C[:, 2])
            Uw, Uv = [B[r][2] for r in range(3)], [C[r][2] for r in range(3)]
        else:  # column 2: (A[:, 2], B[2, :])
            Uw, Uv = [A[r][2] for r in range(3)], [B[2][r] for r in range(3)]
        U[i] = (Uw, Uv)
        D[i] = _project(joint, Uw, Uv) + joint.armature
        u[i] = tau[i] - _project(joint, *pA[i])
        if moving is None:
            k[i] = 1 / D[i]
        else:
            k[i] = moving[i] / (D[i] + (1 - moving[i]))  # m_i / D_i, and 0 for a held joint
        p = joint.parent
        if p < 0:
            continue
        # I^a = I^A - k U U^T;  p^a = p^A + I^a c + k u U
        Kw, Kv = _scale(k[i], Uw), _scale(k[i], Uv)
        Aa = _symmetric([[A[r][c] - Kw[r] * Uw[c] if r <= c else None for c in range(3)]
                         for r in range(3)])
        Ba = [[B[r][c] - Kw[r] * Uv[c] for c in range(3)] for r in range(3)]
        Ca = _symmetric([[C[r][c] - Kv[r] * Uv[c] if r <= c else None for c in range(3)]
                         for r in range(3)])
        cw, cv = bias_acc[i]
        ku = k[i] * u[i]
        pw = _add(pA[i][0], _matvec(Aa, cw), _matvec(Ba, cv), _scale(ku, Uw))
        pv = _add(pA[i][1], _matvec(Ba, cw, transpose=True), _matvec(Ca, cv), _scale(ku, Uv))
        A_p, B_p, C_p = joint.inertia_to_parent(Aa, Ba, Ca)
        A0, B0, C0 = IA[p]
        IA[p] = (_madd(A0, A_p), _madd(B0, B_p), _madd(C0, C_p))
        n_p, f_p = joint.force_to_parent(pw, pv)
        pA[p] = (_add(pA[p][0], n_p), _add(pA[p][1], f_p))
    base = ([_ZERO] * 3, [-x for x in g])
    qdd, hold, accelerations = [], [], []
    for i, joint in enumerate(joints):
        aw, av = joint.motion_to_child(*(accelerations[joint.parent] if joint.parent >= 0 else base))
        aw, av = _add(aw, bias_acc[i][0]), _add(av, bias_acc[i][1])
        Uw, Uv = U[i]
        Ua = _dot(Uw, aw) + _dot(Uv, av)  # U^T a'
        qddi = k[i] * (u[i] - Ua)
        sw, sv = _joint_motion(joint, qddi)
        aw, av = _add(aw, sw), _add(av, sv)
        accelerations.append((aw, av))
        qdd.append(qddi)
        if moving is not None:
            # held: qdd_i = 0, so a_i = a' and S^T (I^A a_i + p^A) = U^T a' + S^T p^A
            hold.append(Ua + _project(joint, *pA[i]))
    if moving is None:
        return qdd, None, None
    pivot = None
    for m_i, D_i in zip(moving, D):
        candidate = m_i * D_i + (1 - m_i) * HELD_PIVOT
        pivot = candidate if pivot is None else ca.fmin(pivot, candidate)
    return qdd, hold, pivot


def _kinetic(joints: Sequence[_Joint], qd: Sequence[SX]) -> SX:
    """T = 1/2 sum_i (v_i . I_i v_i + armature_i qd_i^2)."""
    total = _ZERO
    for joint, (w, v), qdi in zip(joints, _velocities(joints, qd), qd):
        n_v, f_v = _rigid_times(joint, w, v)
        total = total + _dot(w, n_v) + _dot(v, f_v) + joint.armature * (qdi * qdi)
    return total / 2


def _potential(joints: Sequence[_Joint], g: Vec) -> SX:
    """V = -sum_i m_i g . p_com_i, g carried into each body frame (as dyngen.serial does).

    g . p_com_i = sum_{k <= i} g_{k-1} . offset_k + g_i . c_i; m_i c_i = h_i.
    """
    total = _ZERO
    frames = []  # (height of the origin g . p, g in the body frame) per body
    for joint in joints:
        height_p, g_p = frames[joint.parent] if joint.parent >= 0 else (_ZERO, g)
        height = height_p + _dot(g_p, joint.offset)
        g = joint.to_child(g_p)
        frames.append((height, g))
        if joint.mass != 0:
            total = total - (joint.mass * height + _dot(g, joint.first_moment))
    return total


# --- 3-vector and 3x3 arithmetic on SX scalars -----------------------------------------

def _add(*vs: Vec) -> Vec:
    out = list(vs[0])
    for v in vs[1:]:
        out = [a + b for a, b in zip(out, v)]
    return out


def _sub(a: Vec, b: Vec) -> Vec:
    return [x - y for x, y in zip(a, b)]


def _scale(s, v: Vec) -> Vec:
    return [s * x for x in v]


def _dot(a: Vec, b: Vec) -> SX:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vec, b: Vec) -> Vec:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _matvec(m, v: Vec, transpose: bool = False) -> Vec:
    """m v (or m^T v); float entries 0 and +-1 of m cost no CasADi operation (CasADi would
    simplify them to the same expression, after a call each)."""
    rows = [[m[k][i] for k in range(3)] for i in range(3)] if transpose else m
    return [_row_dot(row, v) for row in rows]


def _row_dot(row, v: Vec):
    total = None
    for c, x in zip(row, v):
        if isinstance(c, (int, float)):
            if c == 0:
                continue
            term = x if c == 1 else (-x if c == -1 else c * x)
        else:
            term = c * x
        total = term if total is None else total + term
    return _ZERO if total is None else total


def _transpose(m: Mat) -> Mat:
    return [[m[j][i] for j in range(3)] for i in range(3)]


def _cross_columns(p: Vec, m: Mat) -> Mat:
    """[p]x m: the cross product p x (column k of m) in column k."""
    cols = [_cross(p, [m[0][k], m[1][k], m[2][k]]) for k in range(3)]
    return [[cols[k][i] for k in range(3)] for i in range(3)]


def _symmetric(m: Mat) -> Mat:
    """Mirror the upper triangle of m (the lower one is ignored)."""
    return [[m[i][j] if i <= j else m[j][i] for j in range(3)] for i in range(3)]


def _madd(a: Mat, b: Mat) -> Mat:
    return [[a[i][j] + b[i][j] for j in range(3)] for i in range(3)]


def _cross_matrix(h: Vec) -> Mat:
    """[h]x, so that [h]x v = h x v."""
    return [[_ZERO, -h[2], h[1]], [h[2], _ZERO, -h[0]], [-h[1], h[0], _ZERO]]


def _scalar_matrix(m: float) -> Mat:
    return [[SX(m) if i == j else _ZERO for j in range(3)] for i in range(3)]
