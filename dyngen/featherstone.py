"""Recursive dynamics of a serial arm in spatial (6D) vectors, written directly on CasADi SX.

Featherstone's algorithms (R. Featherstone, *Rigid Body Dynamics Algorithms*, Springer
2008, chapters 5-7) on the body chain of :mod:`dyngen.serial`, with the same conventions
(standard or modified DH, revolute and prismatic joints, ``motor_inertia`` as armature on
the joint's diagonal, gravity in the base frame):

.. code:: text

    rnea(q, qdot, qddot)      -> R = M qddot + N            O(n)    inverse dynamics
    crba(q)                   -> M                          O(n^2)  (M has n^2 entries)
    aba(q, qdot, R)           -> qddot = M^-1 (R - N)       O(n)    forward dynamics
    hybrid_aba(q, qdot, R, moving) -> (qddot, R_full, pivot) O(n)   held joints

No sympy and no symbolic matrix inverse: the expression graph, and so the generated C,
grows linearly with the number of links for every function but the mass matrix.

Spatial vectors
---------------
Every quantity is expressed in its body frame B_i (origin on joint i's axis, z along the
axis) and split into 3-vectors: a motion vector is (w, v) (angular, linear velocity of the
point at the origin), a force vector (n, f) (moment about the origin, force). A spatial
inertia is stored as its three 3x3 blocks ``(A, B, C)`` of [[A, B], [B^T, C]], A and C
symmetric; a rigid body of mass m, first moment h = m c and rotational inertia Ibar about
the origin is (Ibar, h x, m 1). With E = (Rx(alpha) Rz(theta))^T the rotation from
B_{i-1} to B_i and p the origin of B_i in B_{i-1}:

.. code:: text

    motion to child:  (w, v) -> (E w, E (v + w x p))
    force to parent:  (n, f) -> (E^T n + p x E^T f, E^T f)
    inertia to parent: X^T I X

The base accelerates by -g (linear part), which adds gravity to every body.

Held joints
-----------
:func:`hybrid_aba` takes a mask ``moving`` (1 moving, 0 held: qddot_i = 0, torque
unknown) and stays branch-free in it, so one function serves every mask. A held joint
lets the articulated inertia through unchanged (the body is rigidly attached to its
parent); its torque is S^T (I^A_i a_i + p^A_i) once the accelerations are known.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import casadi as ca

from .errors import ModelError
from .functions import ModelFunctions
from .model import SerialArm
from .serial import link_bodies, snap_float

HELD_PIVOT = 1e300  # pivot reported for a held joint: finite, larger than any real pivot

SX = ca.SX
Vec = list  # a 3-vector of SX scalars (or floats)
Mat = list  # a 3x3 matrix of SX scalars, as a list of rows
_ZERO = SX(0)


@dataclass(frozen=True)
class _Joint:
    """Joint i of the chain: rotation E = Rz(theta)^T Rx(alpha)^T, offset p, body data."""

    prismatic: bool
    rot_c: tuple  # Rx(alpha), 3x3 floats, exact where alpha is a multiple of pi/2
    cos: SX
    sin: SX
    offset: Vec  # origin of B_i from the origin of B_{i-1}, in B_{i-1}
    mass: float
    first_moment: Vec  # h = m c in B_i
    inertia: Mat  # Ibar = I_c - m [c]x [c]x, rotational inertia about the origin of B_i
    armature: float

    def to_child(self, v: Vec) -> Vec:
        """E v = Rz(theta)^T Rx(alpha)^T v (a B_{i-1} vector in B_i)."""
        x, y, z = _matvec(self.rot_c, v, transpose=True)
        c, s = self.cos, self.sin
        return [c * x + s * y, c * y - s * x, z]

    def to_parent(self, v: Vec) -> Vec:
        """E^T v = Rx(alpha) Rz(theta) v (a B_i vector in B_{i-1})."""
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


def _chain(arm: SerialArm, q: Sequence[SX]) -> list[_Joint]:
    """The body chain of :mod:`dyngen.serial` (same validation and frames) at ``q``."""
    joints = []
    for body, qi in zip(link_bodies(arm), q):
        rot_c = tuple(tuple(float(x) for x in row) for row in body.rot_c)
        if body.prismatic:
            cos = SX(snap_float(math.cos(body.theta0)))
            sin = SX(snap_float(math.sin(body.theta0)))
            d = qi + body.d0 if body.d0 != 0 else qi
        else:
            theta = qi + body.theta0 if body.theta0 != 0 else qi
            cos, sin = ca.cos(theta), ca.sin(theta)
            d = SX(float(body.d0))
        offset = _add([SX(body.a), _ZERO, _ZERO], _matvec(rot_c, [_ZERO, _ZERO, d]))
        m = float(body.mass)
        c = [float(x) for x in body.com]
        h = [m * x for x in c]
        Ic = [[float(x) for x in row] for row in body.inertia]
        # Ibar = Ic - m [c]x [c]x = Ic + m (|c|^2 1 - c c^T), in floats
        cc = sum(x * x for x in c)
        Ibar = [[SX(Ic[i][j] + m * ((cc if i == j else 0.0) - c[i] * c[j])) for j in range(3)]
                for i in range(3)]
        joints.append(_Joint(body.prismatic, rot_c, cos, sin, offset, m, [SX(x) for x in h],
                             Ibar, float(body.motor_inertia)))
    return joints


def _elements(x, n: int, name: str) -> list[SX]:
    """The n scalars of an SX column (or of a sequence of numbers / SX scalars)."""
    if not isinstance(x, SX):
        x = ca.vertcat(*[SX(v) for v in x]) if len(x) else SX(0, 1)
    if x.shape != (n, 1):
        raise ModelError(f"featherstone: `{name}` must have {n} entries (one per link), "
                         f"got shape {x.shape}")
    return [x[i] for i in range(n)]


def _gravity(arm: SerialArm) -> Vec:
    return [SX(float(g)) for g in arm.gravity]


# --- public algorithms -----------------------------------------------------------------

def rnea(arm: SerialArm, q, qd, qdd, gravity: bool = True) -> SX:
    """Inverse dynamics R = M(q) qdd + N(q, qd) by the recursive Newton-Euler algorithm.

    Parameters
    ----------
    arm : SerialArm
        The DH table, inertial data and gravity.
    q, qd, qdd : casadi.SX (n x 1) or sequence
        Joint positions, velocities and accelerations.
    gravity : bool
        Include the arm's gravity (True) or not.

    Returns
    -------
    casadi.SX, n x 1
        Joint forces, including the armature term ``motor_inertia * qdd``.
    """
    n = len(arm.links)
    q, qd, qdd = (_elements(x, n, k) for x, k in ((q, "q"), (qd, "qd"), (qdd, "qdd")))
    joints = _chain(arm, q)
    g = _gravity(arm) if gravity else [_ZERO] * 3
    tau = _rnea(joints, qd, qdd, g)
    return ca.vertcat(*[t + j.armature * a for t, j, a in zip(tau, joints, qdd)])


def crba(arm: SerialArm, q) -> SX:
    """The mass matrix M(q) (with armature) by the composite rigid body algorithm, n x n."""
    n = len(arm.links)
    joints = _chain(arm, _elements(q, n, "q"))
    M = _crba(joints)
    return ca.vertcat(*[ca.horzcat(*row) for row in M])


def aba(arm: SerialArm, q, qd, tau) -> SX:
    """Forward dynamics qdd = M^-1 (tau - N) by the articulated body algorithm, n x 1."""
    n = len(arm.links)
    q, qd, tau = (_elements(x, n, k) for x, k in ((q, "q"), (qd, "qd"), (tau, "tau")))
    joints = _chain(arm, q)
    qdd, _, _ = _aba(joints, qd, tau, _gravity(arm), moving=None)
    return ca.vertcat(*qdd)


def hybrid_aba(arm: SerialArm, q, qd, tau, moving) -> tuple[SX, SX, SX]:
    """Held-joint dynamics by the articulated body algorithm, branch-free in the mask.

    Parameters
    ----------
    moving : casadi.SX (n x 1) or sequence
        sign_i (+1.0 or -1.0; 1.0 also works) for a moving joint (its force ``tau_i``
        is given), 0.0 for a held one (qdd_i = 0, its force unknown); the mask is moving**2.

    Returns
    -------
    qdd : casadi.SX, n x 1
        Accelerations; exactly 0 on held joints.
    tau_full : casadi.SX, n x 1
        ``tau`` on moving joints, the holding force on held joints.
    pivot : casadi.SX, 1 x 1
        The smallest articulated pivot D_i over moving joints (the pivots of an LDL^T
        factorization of the moving joints' mass matrix taken from the tip);
        :data:`HELD_PIVOT` when every joint is held. ``<= 0`` means singular.
    """
    n = len(arm.links)
    q, qd, tau, moving = (_elements(x, n, k) for x, k in
                          ((q, "q"), (qd, "qd"), (tau, "tau"), (moving, "moving")))
    moving = [m * m for m in moving]  # moving[i] is sign_i (or 0): the mask is its square
    joints = _chain(arm, q)
    qdd, tau_full, pivot = _aba(joints, qd, tau, _gravity(arm), moving=moving)
    return ca.vertcat(*qdd), ca.vertcat(*tau_full), pivot


def energy(arm: SerialArm, q, qd) -> tuple[SX, SX]:
    """(T, V): T = 1/2 qd^T M qd (armature included), V = -sum_i m_i g . p_com_i."""
    n = len(arm.links)
    q, qd = _elements(q, n, "q"), _elements(qd, n, "qd")
    joints = _chain(arm, q)
    return _kinetic(joints, qd), _potential(joints, _gravity(arm))


def serial_arm_functions(name: str, arm: SerialArm) -> ModelFunctions:
    """The model functions of :func:`dyngen.functions.build_functions` for a serial arm.

    Same names (``<name>_mass_matrix``, ``_bias``, ``_forward_dynamics``,
    ``_inverse_dynamics``, ``_held_dynamics``, ``_energy``), inputs and outputs, built from
    the recursive algorithms of this module instead of a sympy M and N.
    """
    n = len(arm.links)
    q, qdot = SX.sym("q", n), SX.sym("qdot", n)
    R, qddot, moving = SX.sym("R", n), SX.sym("qddot", n), SX.sym("moving", n)
    opts = {"cse": True}
    zeros = SX.zeros(n, 1)
    mass_matrix = ca.Function(f"{name}_mass_matrix", [q], [crba(arm, q)], ["q"], ["M"], opts)
    bias = ca.Function(f"{name}_bias", [q, qdot], [rnea(arm, q, qdot, zeros)],
                       ["q", "qdot"], ["N"], opts)
    forward = ca.Function(f"{name}_forward_dynamics", [q, qdot, R], [aba(arm, q, qdot, R)],
                          ["q", "qdot", "R"], ["qddot"], opts)
    inverse = ca.Function(f"{name}_inverse_dynamics", [q, qdot, qddot],
                          [rnea(arm, q, qdot, qddot)], ["q", "qdot", "qddot"], ["R"], opts)
    held = ca.Function(f"{name}_held_dynamics", [q, qdot, R, moving],
                       list(hybrid_aba(arm, q, qdot, R, moving)),
                       ["q", "qdot", "R", "moving"], ["qddot", "R_full", "pivot"], opts)
    kinetic, potential = energy(arm, q, qdot)
    energy_f = ca.Function(f"{name}_energy", [q, qdot], [kinetic, potential],
                           ["q", "qdot"], ["kinetic", "potential"], opts)
    return ModelFunctions(mass_matrix, bias, forward, inverse, held, energy_f, form="articulated-body")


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
    w, v = [_ZERO] * 3, [_ZERO] * 3
    out = []
    for joint, qdi in zip(joints, qd):
        w, v = joint.motion_to_child(w, v)
        sw, sv = _joint_motion(joint, qdi)
        w, v = _add(w, sw), _add(v, sv)
        out.append((w, v))
    return out


def _velocity_product(joint: _Joint, w: Vec, v: Vec, qdi: SX) -> tuple[Vec, Vec]:
    """c_i = (w_i, v_i) x_m (S qd_i): (w x z, v x z) qd (revolute), (0, w x z) qd (prismatic)."""
    wz = [w[1] * qdi, -w[0] * qdi, _ZERO]  # (w x z) qd
    if joint.prismatic:
        return [_ZERO] * 3, wz
    return wz, [v[1] * qdi, -v[0] * qdi, _ZERO]


def _rnea(joints: Sequence[_Joint], qd: Sequence[SX], qdd: Sequence[SX], g: Vec) -> list[SX]:
    """R = M qdd + N without the armature term."""
    dw, dv = [_ZERO] * 3, [-x for x in g]
    forces = []
    for joint, (w, v), qdi, qddi in zip(joints, _velocities(joints, qd), qd, qdd):
        dw, dv = joint.motion_to_child(dw, dv)
        cw, cv = _velocity_product(joint, w, v, qdi)
        sw, sv = _joint_motion(joint, qddi)
        dw, dv = _add(dw, cw, sw), _add(dv, cv, sv)
        n_a, f_a = _rigid_times(joint, dw, dv)
        n_v, f_v = _rigid_times(joint, w, v)
        # f = I a + v x* (I v), with (w, v) x* (n, f) = (w x n + v x f, w x f)
        forces.append([_add(n_a, _cross(w, n_v), _cross(v, f_v)), _add(f_a, _cross(w, f_v))])
    tau = [_ZERO] * len(joints)
    for i in reversed(range(len(joints))):
        n_i, f_i = forces[i]
        tau[i] = _project(joints[i], n_i, f_i)
        if i > 0:
            n_p, f_p = joints[i].force_to_parent(n_i, f_i)
            forces[i - 1] = [_add(forces[i - 1][0], n_p), _add(forces[i - 1][1], f_p)]
    return tau


def _crba(joints: Sequence[_Joint]) -> list[list[SX]]:
    """M (with armature) from composite rigid inertias (m, h, Ibar), n x n as rows."""
    n = len(joints)
    comp = [(j.mass, list(j.first_moment), [list(r) for r in j.inertia]) for j in joints]
    for i in reversed(range(1, n)):
        m, h, I = comp[i]
        m_p, h_p, I_p = comp[i - 1]
        h_new, I_new = _rigid_to_parent(joints[i], m, h, I)
        comp[i - 1] = (m_p + m, _add(h_p, h_new),
                       [[I_p[r][c] + I_new[r][c] for c in range(3)] for r in range(3)])
    M = [[_ZERO] * n for _ in range(n)]
    for i in range(n):
        m, h, I = comp[i]
        sw, sv = _joint_motion(joints[i], SX(1))
        # F = I^c S: (Ibar w + h x v, m v - h x w)
        nF, fF = _add(_matvec(I, sw), _cross(h, sv)), _sub(_scale(m, sv), _cross(h, sw))
        M[i][i] = _project(joints[i], nF, fF) + joints[i].armature
        for j in reversed(range(i)):
            nF, fF = joints[j + 1].force_to_parent(nF, fF)
            M[i][j] = M[j][i] = _project(joints[j], nF, fF)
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

    Returns (qdd, tau_full, pivot); the last two are None without ``moving``.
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
        if i == 0:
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
        A0, B0, C0 = IA[i - 1]
        IA[i - 1] = (_madd(A0, A_p), _madd(B0, B_p), _madd(C0, C_p))
        n_p, f_p = joint.force_to_parent(pw, pv)
        pA[i - 1] = (_add(pA[i - 1][0], n_p), _add(pA[i - 1][1], f_p))
    aw, av = [_ZERO] * 3, [-x for x in g]
    qdd, tau_full = [], []
    for i, joint in enumerate(joints):
        aw, av = joint.motion_to_child(aw, av)
        aw, av = _add(aw, bias_acc[i][0]), _add(av, bias_acc[i][1])
        Uw, Uv = U[i]
        Ua = _dot(Uw, aw) + _dot(Uv, av)  # U^T a'
        qddi = k[i] * (u[i] - Ua)
        sw, sv = _joint_motion(joint, qddi)
        aw, av = _add(aw, sw), _add(av, sv)
        qdd.append(qddi)
        if moving is not None:
            # held: qdd_i = 0, so a_i = a' and S^T (I^A a_i + p^A) = U^T a' + S^T p^A
            hold = Ua + _project(joint, *pA[i])
            tau_full.append(moving[i] * tau[i] + (1 - moving[i]) * hold)
    if moving is None:
        return qdd, None, None
    pivot = None
    for m_i, D_i in zip(moving, D):
        candidate = m_i * D_i + (1 - m_i) * HELD_PIVOT
        pivot = candidate if pivot is None else ca.fmin(pivot, candidate)
    return qdd, tau_full, pivot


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
    height, total = _ZERO, _ZERO
    for joint in joints:
        height = height + _dot(g, joint.offset)
        g = joint.to_child(g)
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
    if transpose:
        return [m[0][i] * v[0] + m[1][i] * v[1] + m[2][i] * v[2] for i in range(3)]
    return [m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2] for i in range(3)]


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
