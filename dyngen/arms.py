"""Built-in serial arms: the PUMA 560, a planar N-link chain and a planar two-link arm.

Each function returns a :class:`~dyngen.model.SerialArm` (standard DH, SI units) whose
equations of motion come from :func:`dyngen.serial.serial_arm_equations`.
"""
from __future__ import annotations

import math
from typing import Sequence

from .errors import ModelError
from .model import SerialArm, SerialLink

GRAVITY = 9.81  # m/s^2

# PUMA 560, standard DH, from P. Corke's Robotics Toolbox `mdl_puma560` (parameters of 8/95),
# which collects B. Armstrong, O. Khatib & J. Burdick, "The explicit dynamic model and
# inertial parameters of the PUMA 560 arm", Proc. IEEE ICRA 1986, pp. 510-518, via
# P. Corke & B. Armstrong-Helouvry, "A search for consensus among model parameters reported
# for the PUMA 560 robot", Proc. IEEE ICRA 1994, pp. 1608-1613.
_PUMA_A = (0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0)
_PUMA_D = (0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0)
_PUMA_ALPHA = (math.pi / 2, 0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, 0.0)
_PUMA_MASS = (0.0, 17.4, 4.8, 0.82, 0.34, 0.09)
_PUMA_COM = ((0.0, 0.0, 0.0), (-0.3638, 0.006, 0.2275), (-0.0203, -0.0141, 0.070),
             (0.0, 0.019, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.032))
_PUMA_INERTIA_DIAG = ((0.0, 0.35, 0.0), (0.13, 0.524, 0.539), (0.066, 0.086, 0.0125),
                      (1.8e-3, 1.3e-3, 1.8e-3), (0.3e-3, 0.4e-3, 0.3e-3),
                      (0.15e-3, 0.15e-3, 0.04e-3))  # Ixx, Iyy, Izz about the com; products 0
_PUMA_JM = (200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6)  # motor rotor inertia (kg m^2)
_PUMA_G = (-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686)  # gear ratios
# Maximum joint torques (N m), Armstrong, Khatib & Burdick 1986 (as commonly quoted with
# the model above).
_PUMA_TORQUE_LIMITS = (97.6, 186.4, 89.4, 24.2, 20.1, 21.3)

# Planar chain defaults: uniform rods of 0.5 m and 5 kg.
PLANAR_LENGTH = 0.5  # m
PLANAR_MASS = 5.0  # kg


def puma560() -> SerialArm:
    """The Unimation PUMA 560 in standard DH with reflected motor inertias.

    Kinematics, masses, centres of mass and inertias (about the centre of mass, in link
    frame i) are those of P. Corke's Robotics Toolbox ``mdl_puma560`` ("params of 8/95"),
    which collects Armstrong, Khatib & Burdick (1986), "The explicit dynamic model and
    inertial parameters of the PUMA 560 arm", and Corke & Armstrong-Helouvry (1994), "A
    search for consensus among model parameters reported for the PUMA 560 robot":

    .. code:: text

        a     = [0, 0.4318, 0.0203, 0, 0, 0]              m
        d     = [0, 0, 0.15005, 0.4318, 0, 0]             m
        alpha = [pi/2, 0, -pi/2, pi/2, -pi/2, 0]          rad
        m     = [0, 17.4, 4.8, 0.82, 0.34, 0.09]          kg
        Jm    = [200, 200, 200, 33, 33, 33] 1e-6          kg m^2 (motor side)
        G     = [-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686]

    The reflected rotor inertia G_i^2 Jm_i is added to M_ii (``motor_inertia``). Friction
    is not modelled. Gravity is (0, 0, -9.81) m/s^2 in the base frame; q = 0 is Corke's
    ``qz`` (the L-shaped pose).
    """
    links = tuple(
        SerialLink(joint="revolute", a=a, alpha=alpha, d=d, theta=0.0, mass=m, com=com,
                   inertia=_diagonal(diag), motor_inertia=g * g * jm)
        for a, alpha, d, m, com, diag, jm, g in zip(_PUMA_A, _PUMA_ALPHA, _PUMA_D, _PUMA_MASS,
                                                    _PUMA_COM, _PUMA_INERTIA_DIAG, _PUMA_JM, _PUMA_G))
    return SerialArm(links=links, gravity=(0.0, 0.0, -GRAVITY), convention="standard")


def puma560_torque_limits() -> tuple[float, ...]:
    """Peak joint torques of the PUMA 560 (N m), symmetric bounds +-R_i.

    ``(97.6, 186.4, 89.4, 24.2, 20.1, 21.3)``: the maximum torques of Armstrong, Khatib
    & Burdick (1986), as commonly quoted alongside the model of :func:`puma560`.
    """
    return _PUMA_TORQUE_LIMITS


def planar_chain(n_links: int, length: float | Sequence[float] = PLANAR_LENGTH,
                 mass: float | Sequence[float] = PLANAR_MASS,
                 motor_inertia: float | Sequence[float] = 0.0,
                 gravity: float = GRAVITY) -> SerialArm:
    """A planar chain of ``n_links`` revolute joints moving in a vertical plane.

    Each link is a uniform thin rod: centre of mass at mid-link, inertia m l^2 / 12 about
    the axes perpendicular to the rod (zero about the rod). The arm moves in the base x-y
    plane with y pointing up, so gravity is (0, -``gravity``, 0); q = 0 is the arm
    stretched horizontally along x, and q_i is the angle of link i relative to link i-1.

    Parameters
    ----------
    n_links : int
        Number of links (>= 1).
    length, mass, motor_inertia : float or sequence of float
        Per link, or one value for all links. Defaults: 0.5 m, 5 kg, no motor inertia.
    gravity : float
        Magnitude of gravity (m/s^2), 9.81 by default.

    Raises
    ------
    ModelError
        If ``n_links`` < 1, a per-link sequence has the wrong length, a length or mass is
        not positive or the motor inertia is negative.
    """
    if not isinstance(n_links, int) or n_links < 1:
        raise ModelError(f"planar chain: `n_links` must be an integer >= 1, got {n_links!r}")
    lengths = _per_link("length", length, n_links)
    masses = _per_link("mass", mass, n_links)
    motors = _per_link("motor_inertia", motor_inertia, n_links)
    problems = [f"`length`[{i}] must be > 0" for i, v in enumerate(lengths) if not v > 0]
    problems += [f"`mass`[{i}] must be > 0" for i, v in enumerate(masses) if not v > 0]
    problems += [f"`motor_inertia`[{i}] must be >= 0" for i, v in enumerate(motors) if not v >= 0]
    if problems:
        raise ModelError("planar chain: " + "; ".join(problems))
    links = tuple(
        SerialLink(joint="revolute", a=l, alpha=0.0, d=0.0, theta=0.0, mass=m,
                   com=(-l / 2, 0.0, 0.0), inertia=_diagonal((0.0, m * l * l / 12, m * l * l / 12)),
                   motor_inertia=jm)
        for l, m, jm in zip(lengths, masses, motors))
    return SerialArm(links=links, gravity=(0.0, -float(gravity), 0.0), convention="standard")


def planar2r() -> SerialArm:
    """A two-link planar arm in a vertical plane, sized like a small industrial arm.

    Uniform rods (see :func:`planar_chain`): l1 = 0.8 m, m1 = 20 kg; l2 = 0.6 m,
    m2 = 10 kg; reflected motor inertias 0.5 and 0.2 kg m^2 on joints 1 and 2; gravity
    9.81 m/s^2 along -y.
    """
    return planar_chain(2, length=(0.8, 0.6), mass=(20.0, 10.0), motor_inertia=(0.5, 0.2))


def _diagonal(diag: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
    return tuple(tuple(float(diag[i]) if i == j else 0.0 for j in range(3)) for i in range(3))


def _per_link(name: str, value: float | Sequence[float], n: int) -> tuple[float, ...]:
    if isinstance(value, (int, float)):
        return (float(value),) * n
    values = tuple(float(v) for v in value)
    if len(values) != n:
        raise ModelError(f"planar chain: `{name}` has {len(values)} entries for {n} links")
    return values
