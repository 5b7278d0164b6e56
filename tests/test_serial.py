"""Serial arms from a DH table: recursive Newton-Euler against the Lagrangian closed form,
the textbook planar 2R, Pinocchio (PUMA 560 and random arms in both DH conventions), and
the invariants (symmetric positive definite M, energy balance along trajectories)."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from dyngen.arms import planar2r, planar_chain, puma560, puma560_torque_limits
from dyngen.errors import ModelError
from dyngen.model import SerialArm, SerialLink
from dyngen.serial import serial_arm_equations, serial_arm_equations_lagrange

try:  # optional peer: only the Pinocchio comparisons need it (they skip without it)
    import pinocchio as pin
except ImportError:
    pin = None

RTOL = 1e-10  # recursive vs closed form, same float data
PIN_RTOL = 1e-9  # against Pinocchio
ENERGY_RTOL = 1e-9  # energy balance along an integration run at rtol = atol = 1e-12
DERIVE_SECONDS = 30.0  # loose bound for the 20-link chain (about 1 s); catches exponential growth


def _symbols(n: int):
    q = [sp.Symbol(f"q{i + 1}", real=True) for i in range(n)]
    u = [sp.Symbol(f"q{i + 1}_dot", real=True) for i in range(n)]
    return q, u


def _numeric(eqs, q, u):
    """(q, u) -> (M, N, T, V) as numpy values, via lambdify with cse."""
    f = sp.lambdify([q, u], [eqs.mass_matrix, eqs.bias, eqs.kinetic, eqs.potential],
                    modules="numpy", cse=True)

    def evaluate(x, v):
        M, N, T, V = f(x, v)
        return np.array(M, float), np.array(N, float).reshape(-1), float(T), float(V)

    return evaluate


def _rel(a, b) -> float:
    """Max-abs error of a against b, relative to max(1, max |b|)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))


def _random_arm(rng: np.random.Generator, joints: str, convention: str) -> SerialArm:
    """An arm with general geometry: skew and right-angle twists, offsets, full inertia tensors."""
    links = []
    for kind in joints:
        A = rng.normal(size=(3, 3))
        inertia = A @ A.T * 0.05 + 0.01 * np.eye(3)
        links.append(SerialLink(
            joint="revolute" if kind == "R" else "prismatic",
            a=float(rng.uniform(-0.5, 0.5)), alpha=float(rng.choice([math.pi / 2, -math.pi / 2, rng.uniform(-3, 3)])),
            d=float(rng.uniform(-0.3, 0.3)), theta=float(rng.uniform(-1, 1)), mass=float(rng.uniform(0.5, 5)),
            com=tuple(rng.uniform(-0.2, 0.2, 3)), inertia=tuple(map(tuple, inertia)),
            motor_inertia=float(rng.uniform(0, 0.5))))
    return SerialArm(links=tuple(links), gravity=tuple(rng.normal(size=3) * 5), convention=convention)


# --- Pinocchio model from the same DH table -------------------------------------------

def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], float)


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], float)


def _se3(R=None, p=(0.0, 0.0, 0.0)):
    return pin.SE3(np.eye(3) if R is None else R, np.asarray(p, float))


def _pinocchio(arm: SerialArm) -> pin.Model:
    """Joint i's frame is placed by the DH transform up to the joint motion (about/along z);
    the link's inertia is appended at the link frame."""
    model, parent, previous = pin.Model(), 0, None
    for i, link in enumerate(arm.links):
        joint_motion = _se3(_rot_z(link.theta), (0.0, 0.0, link.d))
        if arm.convention == "modified":  # Rx(alpha_{i-1}) Tx(a_{i-1}) | Rz(theta) Tz(d)
            placement = _se3(_rot_x(link.alpha)) * _se3(None, (link.a, 0, 0)) * joint_motion
            body = _se3()
        else:  # ... Tx(a_{i-1}) Rx(alpha_{i-1}) | Rz(theta) Tz(d) | Tx(a_i) Rx(alpha_i)
            placement = (_se3() if previous is None else
                         _se3(None, (previous.a, 0, 0)) * _se3(_rot_x(previous.alpha))) * joint_motion
            body = _se3(None, (link.a, 0, 0)) * _se3(_rot_x(link.alpha))
        joint = pin.JointModelRZ() if link.joint == "revolute" else pin.JointModelPZ()
        parent = model.addJoint(parent, joint, placement, f"joint{i + 1}")
        model.appendBodyToJoint(parent, pin.Inertia(link.mass, np.array(link.com), np.array(link.inertia)), body)
        previous = link
    model.armature = np.array([link.motor_inertia for link in arm.links])
    model.gravity = pin.Motion(np.array(arm.gravity, float), np.zeros(3))
    return model


def _compare_with_pinocchio(arm: SerialArm, rng: np.random.Generator, count: int, q_range: float):
    pytest.importorskip("pinocchio")
    n = len(arm.links)
    q, u = _symbols(n)
    evaluate = _numeric(serial_arm_equations(arm, q, u), q, u)
    model = _pinocchio(arm)
    data = model.createData()
    for k in range(count):
        x, v = rng.uniform(-q_range, q_range, n), rng.uniform(-2, 2, n)
        R = rng.uniform(-20, 20, n)
        M, N, T, V = evaluate(x, v)
        M_pin = pin.crba(model, data, x)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T  # crba fills the upper triangle
        N_pin = pin.rnea(model, data, x, v, np.zeros(n))
        qdd_pin = pin.aba(model, data, x, v, R)
        T_pin = pin.computeKineticEnergy(model, data, x, v)  # includes the armature
        V_pin = pin.computePotentialEnergy(model, data, x)
        assert _rel(M, M_pin) < PIN_RTOL, f"M at state {k}"
        assert _rel(N, N_pin) < PIN_RTOL, f"N at state {k}"
        assert _rel(np.linalg.solve(M, R - N), qdd_pin) < PIN_RTOL, f"forward dynamics at state {k}"
        assert _rel(T, T_pin) < PIN_RTOL, f"kinetic energy at state {k}"
        assert _rel(V, V_pin) < PIN_RTOL, f"potential energy at state {k}"


def test_puma560_matches_pinocchio():
    """M (crba), N (rnea with qddot = 0), forward dynamics (aba) and energies, 100 states."""
    _compare_with_pinocchio(puma560(), np.random.default_rng(560), 100, math.pi)


@pytest.mark.parametrize("convention", ["standard", "modified"])
@pytest.mark.parametrize("joints", ["RPR", "PRRP"])
def test_random_arm_matches_pinocchio(convention, joints):
    """General twists, theta/d offsets, prismatic joints, full inertia tensors, any gravity."""
    rng = np.random.default_rng(len(joints) + (convention == "modified"))
    _compare_with_pinocchio(_random_arm(rng, joints, convention), rng, 30, 1.0)


# --- recursive vs closed form -----------------------------------------------------------

def _compare_with_lagrange(arm: SerialArm, rng: np.random.Generator, count: int):
    n = len(arm.links)
    q, u = _symbols(n)
    recursive = _numeric(serial_arm_equations(arm, q, u), q, u)
    closed = _numeric(serial_arm_equations_lagrange(arm, q, u), q, u)
    for k in range(count):
        x, v = rng.uniform(-math.pi, math.pi, n), rng.uniform(-3, 3, n)
        for name, a, b in zip("MNTV", recursive(x, v), closed(x, v)):
            assert _rel(a, b) < RTOL, f"{name} at state {k}"


def test_planar2r_recursive_equals_lagrange():
    _compare_with_lagrange(planar2r(), np.random.default_rng(2), 50)


@pytest.mark.parametrize("arm", [planar_chain(3), _random_arm(np.random.default_rng(7), "RPR", "standard")],
                         ids=["planar3", "spatial_rpr"])
def test_three_link_recursive_equals_lagrange(arm):
    _compare_with_lagrange(arm, np.random.default_rng(3), 50)


def _float_zero(expr: sp.Expr, q, u, atol: float) -> bool:
    """expr is zero up to float rounding, as a trigonometric polynomial.

    The sines and cosines of sums are expanded, sin q_i -> s_i and cos q_i -> c_i, and the
    polynomial is reduced modulo s_i^2 + c_i^2 - 1 (a Groebner basis: the leading terms
    are coprime); every coefficient of the remainder must be below ``atol``.
    """
    s = [sp.Symbol(f"s{i}") for i in range(len(q))]
    c = [sp.Symbol(f"c{i}") for i in range(len(q))]
    trig = {sp.sin(qi): si for qi, si in zip(q, s)} | {sp.cos(qi): ci for qi, ci in zip(q, c)}
    poly = sp.expand(sp.expand(sp.expand_trig(expr)).xreplace(trig))
    if poly == 0:
        return True
    _, remainder = sp.reduced(poly, [si**2 + ci**2 - 1 for si, ci in zip(s, c)], *s, *c, *u)
    return all(abs(float(k)) < atol for k in sp.Poly(remainder, *s, *c, *u).coeffs())


def test_planar2r_recursive_equals_lagrange_symbolically():
    q, u = _symbols(2)
    a = serial_arm_equations(planar2r(), q, u)
    b = serial_arm_equations_lagrange(planar2r(), q, u)
    for x, y in zip(list(a.mass_matrix) + list(a.bias) + [a.kinetic, a.potential],
                    list(b.mass_matrix) + list(b.bias) + [b.kinetic, b.potential]):
        assert _float_zero(x - y, q, u, 1e-12)  # coefficients are O(1..100)


def test_planar2r_equals_textbook_closed_form():
    """Spong's two-link arm: uniform rods, y up, gravity along -y, plus motor inertias."""
    arm = planar2r()
    (l1, l2), (m1, m2) = (k.a for k in arm.links), (k.mass for k in arm.links)
    jm1, jm2 = (k.motor_inertia for k in arm.links)
    lc1, lc2, g = l1 / 2, l2 / 2, -arm.gravity[1]
    I1, I2 = m1 * l1**2 / 12, m2 * l2**2 / 12
    q, u = _symbols(2)
    c2, s2 = sp.cos(q[1]), sp.sin(q[1])
    M = sp.Matrix([
        [I1 + I2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + jm1, I2 + m2 * (lc2**2 + l1 * lc2 * c2)],
        [I2 + m2 * (lc2**2 + l1 * lc2 * c2), I2 + m2 * lc2**2 + jm2]])
    h = m2 * l1 * lc2 * s2
    gravity = [(m1 * lc1 + m2 * l1) * g * sp.cos(q[0]) + m2 * lc2 * g * sp.cos(q[0] + q[1]),
               m2 * lc2 * g * sp.cos(q[0] + q[1])]
    N = sp.Matrix([-h * (2 * u[0] * u[1] + u[1]**2) + gravity[0], h * u[0]**2 + gravity[1]])
    V = m1 * g * lc1 * sp.sin(q[0]) + m2 * g * (l1 * sp.sin(q[0]) + lc2 * sp.sin(q[0] + q[1]))
    eqs = serial_arm_equations(arm, q, u)
    for k in range(4):
        assert _float_zero(eqs.mass_matrix[k] - M[k], q, u, 1e-12), f"M[{k // 2}, {k % 2}]"
    for k in range(2):
        assert _float_zero(eqs.bias[k] - N[k], q, u, 1e-12), f"N[{k}]"
    assert _float_zero(eqs.potential - V, q, u, 1e-12)
    assert eqs.mass_matrix.free_symbols <= {q[1]}  # M depends on the elbow angle only


# --- structure and invariants -----------------------------------------------------------

def _evaluate_dag(exprs, values: dict) -> list[float]:
    """Evaluate sympy expressions numerically, each shared node once (lambdify and xreplace
    walk the unshared tree, which is exponential in the number of links)."""
    memo = {sym: float(val) for sym, val in values.items()}
    funcs = {sp.sin: math.sin, sp.cos: math.cos}

    def visit(root):
        stack = [(root, False)]
        while stack:
            node, ready = stack.pop()
            if node in memo:
                continue
            if not ready:
                stack.append((node, True))
                stack.extend((a, False) for a in node.args if a not in memo)
                continue
            args = [memo[a] for a in node.args]
            if node.is_Number:
                memo[node] = float(node)
            elif node.is_Add:
                memo[node] = math.fsum(args)
            elif node.is_Mul:
                memo[node] = math.prod(args)
            elif node.is_Pow:
                memo[node] = args[0] ** args[1]
            else:
                memo[node] = funcs[node.func](*args)
        return memo[root]

    return [visit(e) for e in exprs]


def test_planar20_derives_fast_and_is_positive_definite():
    n = 20
    q, u = _symbols(n)
    t0 = time.perf_counter()
    eqs = serial_arm_equations(planar_chain(n), q, u)
    seconds = time.perf_counter() - t0
    assert seconds < DERIVE_SECONDS
    rng = np.random.default_rng(20)
    values = dict(zip(q, rng.uniform(-math.pi, math.pi, n))) | dict(zip(u, rng.uniform(-1, 1, n)))
    M = np.array(_evaluate_dag(list(eqs.mass_matrix), values)).reshape(n, n)
    assert np.array_equal(M, M.T)  # M[i, j] and M[j, i] are the same expression
    assert np.linalg.eigvalsh(M).min() > 1e-6  # kg m^2; the tip rod alone has ~0.1


@pytest.mark.parametrize("arm", [puma560(), planar_chain(3), planar2r()], ids=["puma560", "planar3", "planar2r"])
def test_mass_matrix_symmetric_positive_definite(arm):
    n = len(arm.links)
    q, u = _symbols(n)
    eqs = serial_arm_equations(arm, q, u)
    assert eqs.mass_matrix == eqs.mass_matrix.T  # structurally symmetric
    assert eqs.mass_matrix.free_symbols <= set(q)
    assert (eqs.bias.free_symbols | eqs.kinetic.free_symbols) <= set(q) | set(u)
    assert eqs.potential.free_symbols <= set(q)
    evaluate = _numeric(eqs, q, u)
    rng = np.random.default_rng(11)
    for _ in range(50):
        M = evaluate(rng.uniform(-math.pi, math.pi, n), np.zeros(n))[0]
        eig = np.linalg.eigvalsh(M)
        assert eig.min() > 1e-8 * eig.max()  # well away from singular


def _energy_drift(arm: SerialArm, R: np.ndarray, t_end: float, seed: int) -> float:
    """max_t |E(t) - E(0)| / scale with E = T + V - R . q (constant R does work R . dq)."""
    n = len(arm.links)
    q, u = _symbols(n)
    evaluate = _numeric(serial_arm_equations(arm, q, u), q, u)

    def rhs(_, y):
        M, N, _, _ = evaluate(y[:n], y[n:])
        return np.concatenate([y[n:], np.linalg.solve(M, R - N)])

    rng = np.random.default_rng(seed)
    y0 = np.concatenate([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)])
    sol = solve_ivp(rhs, (0.0, t_end), y0, method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success, sol.message
    energies, scales = [], []
    for y in sol.y.T:
        _, _, T, V = evaluate(y[:n], y[n:])
        energies.append(T + V - R @ y[:n])
        scales.append(abs(T) + abs(V) + abs(R @ y[:n]))
    return float(np.max(np.abs(np.array(energies) - energies[0])) / max(scales))


@pytest.mark.parametrize("arm,t_end", [(puma560(), 1.0), (planar_chain(3), 2.0)], ids=["puma560", "planar3"])
def test_energy_is_conserved_without_torque(arm, t_end):
    """dT/dt + dV/dt = u^T R with R = 0: T + V is constant."""
    assert _energy_drift(arm, np.zeros(len(arm.links)), t_end, seed=5) < ENERGY_RTOL


@pytest.mark.parametrize("arm,t_end", [(puma560(), 0.5), (planar_chain(3), 1.0)], ids=["puma560", "planar3"])
def test_energy_balance_with_constant_torque(arm, t_end):
    """dT/dt + dV/dt = u^T R with constant R: T + V - R . q is constant."""
    R = np.random.default_rng(6).uniform(-5, 5, len(arm.links))
    assert _energy_drift(arm, R, t_end, seed=7) < ENERGY_RTOL


# --- built-in data and validation ---------------------------------------------------------

def test_puma560_data():
    arm = puma560()
    assert [link.a for link in arm.links] == [0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0]
    assert [link.d for link in arm.links] == [0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0]
    assert [link.mass for link in arm.links] == [0.0, 17.4, 4.8, 0.82, 0.34, 0.09]
    assert arm.links[1].motor_inertia == pytest.approx(107.815**2 * 200e-6, rel=1e-12)
    assert arm.gravity == (0.0, 0.0, -9.81)
    assert puma560_torque_limits() == (97.6, 186.4, 89.4, 24.2, 20.1, 21.3)


def test_puma560_gravity_load_at_zero_pose():
    """At q = 0 (Corke's qz) links 2-6 stretch along x: joint 2 holds the whole arm."""
    q, u = _symbols(6)
    eqs = serial_arm_equations(puma560(), q, u)
    N = _numeric(eqs, q, u)(np.zeros(6), np.zeros(6))[1]
    assert N[0] == pytest.approx(0.0, abs=1e-12)  # vertical axis: no gravity torque
    assert N[1] > 30.0  # N m; 17.4 kg at 0.068 m plus 6 kg beyond 0.43 m
    assert np.all(np.abs(N) < np.array(puma560_torque_limits()))  # the arm can hold itself


def test_planar_chain_links_are_uniform_rods():
    arm = planar_chain(4, length=0.4, mass=2.0)
    for link in arm.links:
        assert link.com == (-0.2, 0.0, 0.0)
        assert link.inertia[2][2] == pytest.approx(2.0 * 0.4**2 / 12, rel=1e-15)
    assert arm.gravity == (0.0, -9.81, 0.0)


@pytest.mark.parametrize("kwargs,match", [
    ({"n_links": 0}, "n_links"),
    ({"n_links": 2, "length": (1.0,)}, "length"),
    ({"n_links": 2, "mass": -1.0}, "mass"),
])
def test_planar_chain_rejects_bad_input(kwargs, match):
    with pytest.raises(ModelError, match=match):
        planar_chain(**kwargs)


def _link(**changes) -> SerialLink:
    base = dict(joint="revolute", a=1.0, alpha=0.0, d=0.0, theta=0.0, mass=1.0, com=(0.0, 0.0, 0.0),
                inertia=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
    return SerialLink(**(base | changes))


@pytest.mark.parametrize("arm,match", [
    (SerialArm(links=(_link(),), convention="craig"), "convention"),
    (SerialArm(links=(_link(joint="spherical"),)), "joint"),
    (SerialArm(links=(_link(mass=-2.0),)), "mass"),
    (SerialArm(links=(_link(inertia=((1.0, 0.5, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))),)), "symmetric"),
    (SerialArm(links=(_link(com=(0.0, 0.0)),)), "com"),
    (SerialArm(links=()), "empty"),
])
def test_bad_arm_is_rejected(arm, match):
    with pytest.raises(ModelError, match=match):
        serial_arm_equations(arm, *_symbols(max(1, len(arm.links))))


def test_symbol_count_must_match_links():
    with pytest.raises(ModelError, match="2 links need 2 coordinates"):
        serial_arm_equations(planar_chain(2), *_symbols(3))
