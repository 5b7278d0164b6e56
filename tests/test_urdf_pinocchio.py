"""URDF models against Pinocchio loaded from the same file: M, N with gravity, forward and
inverse dynamics on 500 seeded random states per robot, to 1e-10 relative (norm-wise per
state).

The UR5, the Panda (fingers locked) and the Kinova arm are compiled and compared through
the shared library; every other robot of example-robot-data that dyngen loads as a
fixed-base serial chain is compared through its recursive CasADi functions (the
expressions of the compiled code, without the compile), so a new robot in the package is tested without a code
change. Pinocchio reads the URDF's ``<dynamics damping friction>`` itself; its rnea/aba
know nothing of them, so the reference adds damping * v + friction * sign(v) to N.
"""
from __future__ import annotations

import importlib.metadata
import math
import zlib
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from dyngen.derive import derive  # noqa: E402
from dyngen.errors import ModelError  # noqa: E402
from dyngen.featherstone import tree_functions  # noqa: E402
from dyngen.model import make_model  # noqa: E402
from dyngen.urdf import home_posture, read_urdf  # noqa: E402

STATES = 500
RTOL = 1e-10


def _robots_dir() -> Path | None:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    path = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    return path if path.is_dir() else None


ROBOTS = _robots_dir()
NAMED = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", []),
    "panda": ("panda_description/urdf/panda.urdf", ["panda_finger_joint1", "panda_finger_joint2"]),
    "kinova": ("kinova_description/robots/kinova.urdf", []),
}
ALL_URDFS = sorted(str(p.relative_to(ROBOTS)) for p in ROBOTS.rglob("*.urdf")) if ROBOTS else []
needs_robots = pytest.mark.skipif(ROBOTS is None, reason="example-robot-data is not installed")


def pinocchio_model(path: Path, lock: list[str]):
    """Pinocchio's model of the URDF, with ``lock`` joints fixed at 0 (buildReducedModel)."""
    full = pin.buildModelFromUrdf(str(path))
    if not lock:
        return full
    ids = [full.getJointId(name) for name in lock]
    return pin.buildReducedModel(full, ids, pin.neutral(full))


def pinocchio_q(model, q: np.ndarray) -> np.ndarray:
    """Pinocchio's configuration of joint angles q (continuous joints are (cos, sin))."""
    out = []
    for joint, x in zip(list(model.joints)[1:], q):
        out.extend([math.cos(x), math.sin(x)] if joint.nq == 2 else [x])
    return np.array(out)


def reference(model, q, v, a, tau):
    """(M, N, forward, inverse) from Pinocchio, with the URDF damping and friction."""
    data = model.createData()
    qp = pinocchio_q(model, q)
    joint_terms = model.damping * v + model.friction * np.sign(v)
    M = pin.crba(model, data, qp)
    M = np.triu(M) + np.triu(M, 1).T
    N = pin.rnea(model, data, qp, v, np.zeros_like(v)) + joint_terms
    fd = pin.aba(model, data, qp, v, tau - joint_terms)
    inv = pin.rnea(model, data, qp, v, a) + joint_terms
    return M, N, fd, inv


def states(robot, count: int, seed: int):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.lower), robot.lower, -math.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, math.pi)
    effort = np.where(np.asarray(robot.effort) > 0, robot.effort, 10.0)
    n = len(lo)
    return (rng.uniform(lo, hi, (count, n)), rng.uniform(-2, 2, (count, n)),
            rng.uniform(-3, 3, (count, n)), rng.uniform(-effort, effort, (count, n)))


def model_of(robot, name: str):
    n = len(robot.coordinates)
    home = home_posture(robot)
    return make_model(name, list(robot.coordinates), body_tree=robot.tree, upper=[1.0] * n,
                      lower=[-1.0] * n, start=home, target=home, joint_types=list(robot.kinds),
                      limits=(robot.lower, robot.upper), source=name)


def evaluate(functions, q, v, a, tau):
    """dyngen's (M, N, forward, inverse) on all states, one batched call per function."""
    K, n = q.shape
    M = np.array(functions["mass_matrix"].map(K)(q.T)).T.reshape(K, n, n).transpose(0, 2, 1)
    N = np.array(functions["bias"].map(K)(q.T, v.T)).T
    fd = np.array(functions["forward_dynamics"].map(K)(q.T, v.T, tau.T)).T
    inv = np.array(functions["inverse_dynamics"].map(K)(q.T, v.T, a.T)).T
    return M, N, fd, inv


def worst_errors(path: Path, lock: list[str], robot, functions) -> dict[str, float]:
    """Largest relative error over the states, per quantity."""
    model = pinocchio_model(path, lock)
    assert list(model.names)[1:] == list(robot.joints), "coordinate order differs from Pinocchio's"
    q, v, a, tau = states(robot, STATES, seed=zlib.crc32(path.name.encode()))
    ours = evaluate(functions, q, v, a, tau)
    worst = dict.fromkeys(("M", "N", "forward", "inverse"), 0.0)
    for k in range(STATES):
        ref = reference(model, q[k], v[k], a[k], tau[k])
        for key, mine, theirs in zip(worst, (x[k] for x in ours), ref):
            err = np.linalg.norm(mine - theirs) / max(np.linalg.norm(theirs), 1e-300)
            worst[key] = max(worst[key], float(err))
    return worst


@needs_robots
@pytest.mark.parametrize("name", sorted(NAMED))
def test_named_robot_matches_pinocchio(name, isolated_cache):
    """The compiled library of the UR5, Panda (fingers locked) and Kinova arm."""
    from dyngen.build import build_model

    rel, lock = NAMED[name]
    path = ROBOTS / rel
    robot = read_urdf(path, lock=lock)
    compiled = build_model(model_of(robot, name))
    functions = {f: compiled.external(f) for f in ("mass_matrix", "bias", "forward_dynamics", "inverse_dynamics")}
    worst = worst_errors(path, lock, robot, functions)
    assert max(worst.values()) < RTOL, worst


@needs_robots
@pytest.mark.parametrize("rel", ALL_URDFS)
def test_every_serial_chain_matches_pinocchio(rel):
    """Every robot of example-robot-data that is a fixed-base serial chain (as it loads)."""
    path = ROBOTS / rel
    if rel in {r for r, _ in NAMED.values()}:
        pytest.skip("compared through its compiled library in test_named_robot_matches_pinocchio")
    try:
        robot = read_urdf(path)
    except ModelError as exc:
        pytest.skip(f"dyngen does not load it: {str(exc).split(': ', 1)[-1]}")
    if not robot.tree.is_chain:
        pytest.skip(f"a tree of {robot.tree.n} joints, not a serial chain")
    try:
        pinocchio_model(path, [])
    except Exception as exc:  # noqa: BLE001 - Pinocchio's own parse failures
        pytest.skip(f"Pinocchio does not load it: {exc}")
    dyn = tree_functions("robot", robot.tree)  # the recursive form (derive's closed form: test_urdf.py)
    functions = {f: getattr(dyn, f) for f in ("mass_matrix", "bias", "forward_dynamics", "inverse_dynamics")}
    worst = worst_errors(path, [], robot, functions)
    assert max(worst.values()) < RTOL, worst


@needs_robots
def test_branched_tree_matches_pinocchio():
    """The recursive algorithms also handle trees: Solo-12 (four legs on a fixed trunk)."""
    path = ROBOTS / "solo_description/robots/solo12.urdf"
    robot = read_urdf(path)
    assert not robot.tree.is_chain
    dyn = derive(model_of(robot, "solo12"))
    functions = {f: getattr(dyn.functions, f) for f in ("mass_matrix", "bias", "forward_dynamics", "inverse_dynamics")}
    worst = worst_errors(path, [], robot, functions)
    assert max(worst.values()) < RTOL, worst
