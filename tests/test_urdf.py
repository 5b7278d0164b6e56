"""URDF models: a single joint with armature, damping and Coulomb friction against its closed
form (both compiled forms, free, held and moving), the ``[urdf]`` section of a TOML model,
and one-line errors for bad URDFs (through the command line)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dyngen.cli import main
from dyngen.derive import derive
from dyngen.dynamics import closed_form_functions
from dyngen.errors import ModelError
from dyngen.featherstone import tree_functions
from dyngen.model import load_model

MASS, LENGTH, IYY, G = 2.0, 0.4, 0.03, 9.81
ARMATURE, DAMPING, FRICTION = 0.5, 0.7, 3.0


def pendulum_urdf(joint: str = "hinge", extra_joint: str = "", inertial: bool = True,
                  dynamics: str = f'<dynamics damping="{DAMPING}" friction="{FRICTION}"/>',
                  inertia: str = f'ixx="0.01" iyy="{IYY}" izz="0.02" ixy="0" ixz="0" iyz="0"') -> str:
    """One revolute joint about y carrying a body with its centre of mass at x = LENGTH."""
    body = (f'<inertial><origin xyz="{LENGTH} 0 0"/><mass value="{MASS}"/><inertia {inertia}/></inertial>'
            if inertial else "")
    return f"""<?xml version="1.0"?>
<robot name="pendulum">
  <link name="base"/>
  <link name="arm">{body}<visual><geometry><mesh filename="package://nowhere/arm.stl"/></geometry></visual></link>
  <joint name="{joint}" type="revolute">
    <parent link="base"/><child link="arm"/><origin xyz="0 0 1" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit effort="40" lower="-2" upper="2" velocity="3"/>{dynamics}
  </joint>
  {extra_joint}
</robot>
"""


def closed_form(q, qd, armature):
    """M and the smooth part of N (gravity and damping) of the pendulum.

    The centre of mass is at (L cos q, 0, 1 - L sin q) (rotation about y), so
    V = -m g L sin q, N_gravity = -m g L cos q.
    """
    M = IYY + MASS * LENGTH**2 + armature
    return M, -MASS * G * LENGTH * math.cos(q) + DAMPING * qd


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "pendulum.urdf"
    path.write_text(pendulum_urdf())
    toml = path.with_name("pendulum.toml")
    toml.write_text(f"""
[urdf]
file = "pendulum.urdf"
armature = {{ hinge = {ARMATURE} }}
[task]
start = [0.0]
target = [1.0]
""")
    return path, toml


def _forms(model):
    dyn = derive(model)
    return {"closed-form": closed_form_functions(dyn), "articulated-body": tree_functions("p", dyn.tree)}


@pytest.mark.parametrize("form", ["closed-form", "articulated-body"])
def test_single_joint_friction_armature_damping_closed_form(pendulum, form, rng):
    f = _forms(load_model(pendulum[1]))[form]
    for q, qd, R in zip(rng.uniform(-2, 2, 50), rng.uniform(-3, 3, 50), rng.uniform(-40, 40, 50)):
        M, N_smooth = closed_form(q, qd, ARMATURE)
        N = N_smooth + FRICTION * np.sign(qd)
        assert float(f.mass_matrix(q)) == pytest.approx(M, rel=1e-12)
        assert float(f.bias(q, qd)) == pytest.approx(N, rel=1e-12, abs=1e-12)
        assert float(f.forward_dynamics(q, qd, R)) == pytest.approx((R - N) / M, rel=1e-12, abs=1e-12)
        assert float(f.inverse_dynamics(q, qd, 1.5)) == pytest.approx(M * 1.5 + N, rel=1e-12)
        for sign in (1.0, -1.0):  # moving: friction opposes the task's direction, even at qd = 0
            qdd, R_full, _ = f.held_dynamics(q, 0.0, R, sign)
            assert float(qdd) == pytest.approx((R - closed_form(q, 0.0, ARMATURE)[1] - FRICTION * sign) / M,
                                               rel=1e-12, abs=1e-12)
            assert float(R_full) == pytest.approx(R, rel=1e-15)
        qdd, R_full, _ = f.held_dynamics(q, 0.0, R, 0.0)  # held: static friction takes up to FRICTION
        hold = closed_form(q, 0.0, ARMATURE)[1]
        actuator = math.copysign(max(abs(hold) - FRICTION, 0.0), hold)
        assert float(qdd) == 0.0
        assert float(R_full) == pytest.approx(actuator, rel=1e-12, abs=1e-12)
    assert float(f.bias(0.3, 0.0)) == pytest.approx(closed_form(0.3, 0.0, 0)[1], rel=1e-12)  # sign(0) = 0


def test_held_within_static_friction_needs_no_actuator(pendulum):
    """Near q = pi/2 gravity's torque -m g L cos q is below the friction: R_full = 0."""
    f = derive(load_model(pendulum[1])).functions
    q = math.acos(0.5 * FRICTION / (MASS * G * LENGTH))  # |hold| = FRICTION / 2
    assert float(f.held_dynamics(q, 0.0, 7.0, 0.0)[1]) == 0.0


def test_bare_urdf_defaults(pendulum):
    model = load_model(pendulum[0])
    assert model.coordinates == ("hinge",) and model.joint_kinds == ("revolute",)
    assert model.bounds.upper == (40.0,) and model.bounds.lower == (-40.0,)
    assert model.limits.lower == (-2.0,) and model.limits.upper == (2.0,)
    assert model.task.start == model.task.target == (0.0,)  # no [task]: nothing moves
    tree = model.body_tree
    assert (tree.bodies[0].damping, tree.bodies[0].friction, tree.bodies[0].armature) == (DAMPING, FRICTION, 0.0)
    assert derive(model).u[0].name == "hinge_dot"


def test_toml_urdf_section(tmp_path):
    """lock, gravity, per-joint tables, [limits] with inf, [actuators] and [task]."""
    second = """<link name="tip"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="wrist" type="continuous"><parent link="arm"/><child link="tip"/><origin xyz="0.5 0 0"/><axis xyz="0 1 0"/></joint>"""
    (tmp_path / "two.urdf").write_text(pendulum_urdf(extra_joint=second))
    toml = tmp_path / "two.toml"
    toml.write_text("""
[urdf]
file = "two.urdf"
gravity = [0.0, 0.0, -1.62]
friction = { hinge = 0.0 }
damping = { wrist = 0.25 }
[actuators]
upper = [30.0, 5.0]
lower = [-30.0, -5.0]
[limits]
lower = [-1.0, -inf]
upper = [1.0, "inf"]
[task]
start = [0.0, 0.0]
target = [0.5, -0.5]
""")
    model = load_model(toml)
    assert model.coordinates == ("hinge", "wrist")
    assert model.limits.lower == (-1.0, -math.inf) and model.limits.upper == (1.0, math.inf)
    b = model.body_tree.bodies
    assert (b[0].friction, b[0].damping, b[1].damping) == (0.0, DAMPING, 0.25)
    assert model.body_tree.gravity == (0.0, 0.0, -1.62)
    locked = tmp_path / "locked.toml"
    locked.write_text('[urdf]\nfile = "two.urdf"\nlock = ["wrist"]\nlock_values = [1.0]\n')
    one = load_model(locked)
    # locked at 1 rad: the tip's mass sits at the end of the arm, turned by 1 rad about y
    assert one.coordinates == ("hinge",)
    assert one.body_tree.bodies[0].mass == pytest.approx(MASS + 1.0)
    com = np.array(one.body_tree.bodies[0].com)
    assert com == pytest.approx([(MASS * LENGTH + 0.5) / (MASS + 1.0), 0.0, 0.0])


BAD = {
    "not xml": ("<robot name='x'><link name='a'>", "not valid XML"),
    "not urdf": ("<sdf/>", "not a URDF"),
    "mesh only": (pendulum_urdf(inertial=False), "mesh-only model"),
    "negative inertia": (pendulum_urdf(inertia='ixx="-0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"'),
                         "inertia is not positive semi-definite"),
    "floating": (pendulum_urdf(extra_joint='<link name="f"/><joint name="free" type="floating">'
                               '<parent link="arm"/><child link="f"/></joint>'), "floating bases are not supported"),
    "mimic": (pendulum_urdf(extra_joint='<link name="m"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
                            '<joint name="follow" type="revolute"><parent link="arm"/><child link="m"/>'
                            '<axis xyz="0 0 1"/><limit effort="1" lower="-1" upper="1" velocity="1"/>'
                            '<mimic joint="hinge"/></joint>'), "mimic joints are not supported"),
    "massless": (pendulum_urdf(extra_joint='<link name="e"/><joint name="spin" type="continuous">'
                               '<parent link="arm"/><child link="e"/><axis xyz="1 0 0"/><limit effort="1"/></joint>'),
                 "has no <inertial> and the mass matrix at q = 0 is singular"),
    "bad name": (pendulum_urdf(joint="1st joint", extra_joint='<link name="z"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
                               '<joint name="1st.joint" type="revolute"><parent link="arm"/><child link="z"/>'
                               '<axis xyz="0 0 1"/><limit effort="1" lower="-1" upper="1" velocity="1"/></joint>'),
                 "all become the coordinate name(s) ['j_1st_joint']"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_urdf_is_one_line_error(case, tmp_path, capsys):
    text, message = BAD[case]
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    assert main(["derive", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and str(path) in err, err


def test_unknown_lock_is_one_line_error(pendulum, tmp_path, capsys):
    toml = tmp_path / "lock.toml"
    toml.write_text(f'[urdf]\nfile = "{pendulum[0]}"\nlock = ["elbow"]\n')
    assert main(["derive", str(toml)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "lock: ['elbow'] are not moving joints of the URDF (moving joints: ['hinge'])" in err


def test_sanitized_joint_name(tmp_path):
    path = tmp_path / "n.urdf"
    path.write_text(pendulum_urdf(joint="shoulder-pan"))
    assert load_model(path).coordinates == ("shoulder_pan",)


def test_missing_file(tmp_path):
    with pytest.raises(ModelError, match="no such URDF file"):
        load_model(tmp_path / "none.urdf")


def test_limits_accept_inf_in_any_model(tmp_path):
    """[limits] takes inf/-inf (TOML literals or strings) for an unbounded side in every form."""
    path = tmp_path / "slider.toml"
    path.write_text("""
[model]
name = "slider"
coordinates = ["x"]
[energy]
kinetic = "x_dot**2"
[actuators]
upper = [1.0]
lower = [-1.0]
[task]
start = [0.0]
target = [1.0]
[limits]
lower = [-inf]
upper = ["inf"]
""")
    model = load_model(path)
    assert model.limits.lower == (-math.inf,) and model.limits.upper == (math.inf,)
    path.write_text(path.read_text().replace('upper = ["inf"]', 'upper = ["nan"]'))
    with pytest.raises(ModelError, match=r"\[limits\].upper: expected a list of numbers or inf/-inf"):
        load_model(path)


def test_static_check_counts_static_friction(tmp_path):
    """Held at q = 0 the pendulum needs m g L = 7.85 N m against gravity; its Coulomb friction
    (3 N m) holds part of it, so a 6 N m actuator holds the pose (7.85 - 3 = 4.85 N m needed)
    and is refused once the friction is set to 0 (docs/DESIGN.md, "Joint friction")."""
    from dyngen.build import build_model
    from dyngen.feasibility import static_check

    (tmp_path / "pendulum.urdf").write_text(pendulum_urdf())
    mgl = MASS * G * LENGTH
    for friction, feasible in ((FRICTION, True), (0.0, False)):
        toml = tmp_path / f"weak{int(friction)}.toml"
        toml.write_text(f"""
[urdf]
file = "pendulum.urdf"
friction = {{ hinge = {friction} }}
[actuators]
upper = [6.0]
lower = [-6.0]
[task]
start = [0.0]
target = [0.3]
""")
        model = load_model(toml)
        assert model.static_friction == (friction,)
        check = static_check(build_model(model))
        assert check.feasible is feasible
        if not feasible:
            v = check.violation
            assert v.pose == "start" and abs(abs(v.needed) - mgl) <= 1e-12 * mgl
