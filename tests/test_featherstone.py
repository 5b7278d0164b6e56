"""Spatial-vector recursive dynamics (dyngen.featherstone) against the sympy Newton-Euler
path (dyngen.serial -> dyngen.codegen.closed_form_functions): every model function, at seeded
random states and random held-joint masks, and the linear growth of the forward and held
dynamics with the number of links."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from dyngen.arms import planar_chain
from dyngen.codegen import closed_form_functions
from dyngen.derive import derive
from dyngen.errors import ModelError
from dyngen.featherstone import HELD_PIVOT, aba, crba, hybrid_aba, rnea, serial_arm_functions
from dyngen.model import SerialArm, SerialLink, make_model
from dyngen.models import get_model

RTOL = 1e-12  # same float data, different order of operations
SAMPLES = 200
FUNCTIONS = ("mass_matrix", "bias", "forward_dynamics", "inverse_dynamics", "held_dynamics",
             "energy")
GROWTH_RATIO = 2.3  # count(2N)/count(N) bound: linear growth gives about 2, quadratic 4


def _random_arm(seed: int, joints: str, convention: str) -> SerialArm:
    """General geometry: skew and right-angle twists, offsets, full inertia tensors, armature."""
    rng = np.random.default_rng(seed)
    links = []
    for kind in joints:
        A = rng.normal(size=(3, 3))
        links.append(SerialLink(
            joint="revolute" if kind == "R" else "prismatic",
            a=float(rng.uniform(-0.5, 0.5)),
            alpha=float(rng.choice([math.pi / 2, -math.pi / 2, rng.uniform(-3, 3)])),
            d=float(rng.uniform(-0.3, 0.3)), theta=float(rng.uniform(-1, 1)),
            mass=float(rng.uniform(0.5, 5)), com=tuple(rng.uniform(-0.2, 0.2, 3)),
            inertia=tuple(map(tuple, A @ A.T * 0.05 + 0.01 * np.eye(3))),
            motor_inertia=float(rng.uniform(0, 0.5))))
    return SerialArm(links=tuple(links), gravity=tuple(rng.normal(size=3) * 5), convention=convention)


def _arm_model(name: str, arm: SerialArm):
    n = len(arm.links)
    return make_model(name, [f"q{i + 1}" for i in range(n)], serial_arm=arm, upper=[100.0] * n,
                      lower=[-100.0] * n, start=[0.0] * n, target=[0.5] * n)


_MODELS = {
    "planar2r": lambda: get_model("planar2r"),
    "planar3": lambda: get_model("planar3"),
    "planar7": lambda: get_model("planar7"),
    "puma560": lambda: get_model("puma560"),
    "rpr_modified": lambda: _arm_model("rpr_modified", _random_arm(7, "RPR", "modified")),
    "prp_standard": lambda: _arm_model("prp_standard", _random_arm(8, "PRP", "standard")),
}
_CACHE: dict = {}


def _pair(name: str):
    """(model, recursive functions, sympy-path functions), built once per session."""
    if name not in _CACHE:
        model = _MODELS[name]()
        _CACHE[name] = (model, serial_arm_functions(name, model.serial_arm),
                        closed_form_functions(derive(model)))
    return _CACHE[name]


def _states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(SAMPLES):
        q, qd, qdd = rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-3, 3, n)
        R = rng.uniform(-50, 50, n)
        moving = (rng.random(n) < 0.6) * rng.choice([-1.0, 1.0], n)  # sign_i or 0 (held)
        yield q, qd, qdd, R, moving


def _np(x) -> np.ndarray:
    """A CasADi result (DM) as a flat numpy array."""
    return np.array(ca.DM(x).full(), dtype=float).reshape(-1)


def _matrix(x) -> np.ndarray:
    return np.array(ca.DM(x).full(), dtype=float)


def _residual_ok(M, N, qdd, R) -> bool:
    """Backward error of M qdd + N = R within RTOL."""
    residual = np.linalg.norm(M @ qdd + N - R)
    scale = np.linalg.norm(M, 2) * np.linalg.norm(qdd) + np.linalg.norm(N) + np.linalg.norm(R)
    return residual <= RTOL * scale


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def _tip_pivots(M: np.ndarray) -> np.ndarray:
    """Pivots of M = U D U^T (unit upper U), eliminating from the last joint: the ABA's D_i."""
    rev = M[::-1, ::-1]
    return (np.diag(np.linalg.cholesky(rev)) ** 2)[::-1]


@pytest.mark.parametrize("name", list(_MODELS))
def test_functions_have_the_signatures_of_build_functions(name):
    _, new, ref = _pair(name)
    for field in FUNCTIONS:
        f, g = getattr(new, field), getattr(ref, field)
        assert f.name() == g.name()
        assert [f.name_in(i) for i in range(f.n_in())] == [g.name_in(i) for i in range(g.n_in())]
        assert [f.name_out(i) for i in range(f.n_out())] == [g.name_out(i) for i in range(g.n_out())]
        assert [f.size_in(i) for i in range(f.n_in())] == [g.size_in(i) for i in range(g.n_in())]
        assert [f.size_out(i) for i in range(f.n_out())] == [g.size_out(i) for i in range(g.n_out())]


@pytest.mark.parametrize("name", list(_MODELS))
def test_mass_matrix_bias_inverse_dynamics_energy_match_sympy_path(name):
    model, new, ref = _pair(name)
    for seed, (q, qd, qdd, _, _) in enumerate(_states(model.n, 1)):
        assert _rel(new.mass_matrix(q), ref.mass_matrix(q)) < RTOL
        assert _rel(new.bias(q, qd), ref.bias(q, qd)) < RTOL
        assert _rel(new.inverse_dynamics(q, qd, qdd), ref.inverse_dynamics(q, qd, qdd)) < RTOL
        (T1, V1), (T2, V2) = new.energy(q, qd), ref.energy(q, qd)
        assert abs(float(T1) - float(T2)) <= RTOL * abs(float(T2))
        assert abs(float(V1) - float(V2)) <= RTOL * max(abs(float(V2)), 1.0)  # V may cross 0


@pytest.mark.parametrize("name", list(_MODELS))
def test_forward_dynamics_matches_sympy_path(name):
    """Backward error <= 1e-12 against the sympy M and N; forward error <= 1e-12 cond(M)."""
    model, new, ref = _pair(name)
    for q, qd, _, R, _ in _states(model.n, 2):
        M, N = _matrix(ref.mass_matrix(q)), _np(ref.bias(q, qd))
        qdd, qdd_ref = _np(new.forward_dynamics(q, qd, R)), _np(ref.forward_dynamics(q, qd, R))
        assert _residual_ok(M, N, qdd, R)
        assert _rel(qdd, qdd_ref) < RTOL * np.linalg.cond(M)


@pytest.mark.parametrize("name", list(_MODELS))
def test_held_dynamics_matches_sympy_path(name):
    model, new, ref = _pair(name)
    n = model.n
    for q, qd, _, R, moving in _states(n, 3):
        qdd, R_full, pivot = (_np(x) for x in new.held_dynamics(q, qd, R, moving))
        qdd_ref, R_full_ref, pivot_ref = (_np(x) for x in ref.held_dynamics(q, qd, R, moving))
        pivot, pivot_ref = pivot[0], pivot_ref[0]
        m = moving != 0.0
        assert np.all(qdd[~m] == 0.0)
        assert np.all(R_full[m] == R[m])
        M, N = _matrix(ref.mass_matrix(q)), _np(ref.bias(q, qd))
        cond = np.linalg.cond(M[np.ix_(m, m)]) if m.any() else 1.0
        assert np.linalg.norm(qdd - qdd_ref) <= RTOL * cond * max(np.linalg.norm(qdd_ref), 1.0)
        assert _rel(R_full, R_full_ref) < RTOL * cond
        # (qdd, R_full) solve M qdd + N = R_full, and the free forward dynamics recovers qdd
        assert _residual_ok(M, N, qdd, R_full)
        back = _np(new.forward_dynamics(q, qd, R_full))
        assert np.linalg.norm(back - qdd) <= RTOL * np.linalg.cond(M) * max(np.linalg.norm(qdd), 1.0)
        # the pivot is the smallest ABA pivot over moving joints
        assert pivot > 0.0 and pivot_ref > 0.0
        if m.any():
            expected = np.min(_tip_pivots(M[np.ix_(m, m)]))
            assert abs(pivot - expected) <= RTOL * cond * np.linalg.norm(M, 2)
        else:
            assert pivot == HELD_PIVOT


def test_held_dynamics_with_every_joint_moving_is_forward_dynamics():
    model, new, _ = _pair("puma560")
    for q, qd, _, R, _ in _states(model.n, 4):
        qdd, R_full, _ = new.held_dynamics(q, qd, R, np.ones(model.n))
        assert _rel(qdd, new.forward_dynamics(q, qd, R)) < RTOL
        assert np.all(_np(R_full) == R)


def test_pivot_is_not_positive_for_a_singular_mass_matrix():
    """A massless, inertia-free distal link without armature: D = 0 for its joint."""
    arm = planar_chain(2)
    tip = SerialLink(joint="revolute", a=0.3, alpha=0.0, d=0.0, theta=0.0, mass=0.0,
                     com=(0.0, 0.0, 0.0), inertia=((0.0,) * 3,) * 3)
    arm = SerialArm(links=arm.links + (tip,), gravity=arm.gravity, convention=arm.convention)
    held = serial_arm_functions("singular", arm).held_dynamics
    _, _, pivot = held([0.1, 0.2, 0.3], [0.0] * 3, [1.0] * 3, [1.0, 1.0, 1.0])
    assert not float(pivot) > 0.0
    qdd, _, pivot = held([0.1, 0.2, 0.3], [0.0] * 3, [1.0] * 3, [1.0, 1.0, 0.0])
    assert float(pivot) > 0.0 and np.all(np.isfinite(_np(qdd)))


def test_public_algorithms_on_symbols_and_numbers():
    arm = _random_arm(11, "RPR", "modified")
    n = len(arm.links)
    q, qd, qdd = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n)
    rng = np.random.default_rng(5)
    x, v, a = rng.uniform(-1, 1, (3, n))
    M = ca.Function("M", [q], [crba(arm, q)])
    tau_no_gravity = ca.Function("t", [q, qdd], [rnea(arm, q, ca.SX.zeros(n), qdd, gravity=False)])
    assert _rel(_np(tau_no_gravity(x, a)), _matrix(M(x)) @ a) < RTOL
    tau = rnea(arm, x, v, a)  # numbers in, constant SX out
    assert _rel(_np(ca.evalf(aba(arm, x, v, tau))), a) < 1e-10
    qdd_h, tau_h, _ = hybrid_aba(arm, x, v, tau, [1.0, 0.0, 1.0])
    assert float(ca.evalf(qdd_h)[1]) == 0.0
    assert _rel(_np(ca.evalf(aba(arm, x, v, tau_h))), _np(ca.evalf(qdd_h))) < 1e-10
    with pytest.raises(ModelError, match="`q` must have 3 entries"):
        crba(arm, [0.0, 0.0])


def _counts(n_links: int) -> tuple[int, int]:
    f = serial_arm_functions(f"planar{n_links}", planar_chain(n_links))
    return f.forward_dynamics.n_instructions(), f.held_dynamics.n_instructions()


def test_forward_and_held_dynamics_grow_linearly_with_links():
    sizes = list(range(2, 21))
    counts = np.array([_counts(n) for n in sizes], dtype=float)
    for column in counts.T:
        by_n = dict(zip(sizes, column))
        assert by_n[20] / by_n[10] < GROWTH_RATIO
        assert by_n[10] / by_n[5] < GROWTH_RATIO + 0.2  # small N: the first links are cheaper
        # constant cost per added link from N = 4 on: a straight-line fit within 2 %
        tail = np.array(sizes[2:], float), column[2:]
        slope, intercept = np.polyfit(*tail, 1)
        assert np.max(np.abs(slope * tail[0] + intercept - tail[1]) / tail[1]) < 0.02


def _random_tree(seed: int):
    """A branched tree (two branches off body 1), general joint axes and placements, full
    inertias, armature, damping and Coulomb friction."""
    from dyngen.bodytree import Body, BodyTree, rpy_matrix, snapped

    rng = np.random.default_rng(seed)
    parents = [-1, 0, 1, 1, 3, 0]
    kinds = ["revolute", "revolute", "prismatic", "revolute", "revolute", "prismatic"]
    axes = [(0, 0, 1), (0, 1, 0), (1, 0, 0), (0, 0, -1), tuple(rng.normal(size=3)), (0, -1, 0)]
    bodies = []
    for i, (p, kind, axis) in enumerate(zip(parents, kinds, axes)):
        A = rng.normal(size=(3, 3))
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
        bodies.append(Body(
            name=f"b{i}", parent=p, joint=kind, rotation=snapped(rpy_matrix(rng.uniform(-3, 3, 3))),
            translation=tuple(rng.uniform(-0.4, 0.4, 3)), mass=float(rng.uniform(0.5, 4)),
            com=tuple(rng.uniform(-0.2, 0.2, 3)), inertia=tuple(map(tuple, A @ A.T * 0.05 + 0.01 * np.eye(3))),
            axis=tuple(axis), armature=float(rng.uniform(0, 0.3)), damping=float(rng.uniform(0, 0.5)),
            friction=float(rng.uniform(0, 2))))
    return BodyTree(tuple(bodies), tuple(rng.normal(size=3) * 5))


def test_tree_with_joint_terms_matches_sympy_newton_euler():
    """featherstone on a branched tree (ABA, hybrid ABA) against the independent sympy
    Newton-Euler pass of dyngen.serial (closed form, Cholesky solves)."""
    import sympy as sp

    from dyngen.dynamics import Dynamics, closed_form_functions
    from dyngen.featherstone import tree_functions
    from dyngen.serial import tree_equations

    tree = _random_tree(11)
    n = tree.n
    q = tuple(sp.Symbol(f"q{i}", real=True) for i in range(n))
    u = tuple(sp.Symbol(f"q{i}_dot", real=True) for i in range(n))
    eqs = tree_equations(tree, q, u)
    ref = closed_form_functions(Dynamics(None, q, u, eqs.mass_matrix, eqs.bias, eqs.kinetic, eqs.potential,
                                         {}, "recursive", name="ref", tree=tree,
                                         friction=tuple(b.friction for b in tree.bodies)))
    new = tree_functions("tree", tree)
    for q_, qd, qdd, R, moving in _states(n, 5):
        for f in ("mass_matrix", "bias", "energy"):
            args = (q_,) if f == "mass_matrix" else (q_, qd)
            for a, b in zip(_outputs(getattr(new, f), args), _outputs(getattr(ref, f), args)):
                assert _rel(a, b) < RTOL, f
        assert _rel(_np(new.inverse_dynamics(q_, qd, qdd)), _np(ref.inverse_dynamics(q_, qd, qdd))) < RTOL
        M = _matrix(ref.mass_matrix(q_))
        cond = np.linalg.cond(M)
        assert _rel(_np(new.forward_dynamics(q_, qd, R)), _np(ref.forward_dynamics(q_, qd, R))) < RTOL * cond
        qd_held = np.where(moving != 0, qd, 0.0)  # held joints are at rest
        held_new = new.held_dynamics(q_, qd_held, R, moving)
        held_ref = ref.held_dynamics(q_, qd_held, R, moving)
        for a, b in zip(held_new[:2], held_ref[:2]):  # qdd, R_full (the pivots differ by definition)
            assert _rel(_np(a), _np(b)) < RTOL * cond


def _outputs(f, args):
    out = f(*args)
    return [_np(x) for x in (out if isinstance(out, (list, tuple)) else [out])]
