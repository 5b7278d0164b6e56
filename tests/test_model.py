"""Model files: the DESIGN.md format loads; every kind of bad input is one clear line."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dyngen.errors import ModelError
from dyngen.model import load_model

POLAR_TOML = """\
[model]
name = "polar"
coordinates = ["q1", "q2"]
[parameters]
J = 193.0
m2 = 97.0
M = 100.0
a = 1.0
[energy]
kinetic = "(J + m2*q2**2 + M*(q2 + a)**2)*q1_dot**2/2 + (m2 + M)*q2_dot**2/2"
potential = "0"
[actuators]
upper = [600.0, 500.0]
lower = [-600.0, -500.0]
[task]
start = [0.0, 0.0]
target = [2.0, 1.0]
tolerance = [0.01, 0.01]
"""

# (replacement of one line or section, expected fragments of the message)
BAD_INPUTS = {
    "syntax": (('kinetic = "(J', 'kinetic = "((J'), ["[energy].kinetic", "syntax error"]),
    "unknown name": (("potential = \"0\"", "potential = \"g*q1\""), ["[energy].potential", "unknown name 'g'"]),
    "import": (("potential = \"0\"", "potential = \"__import__('os').system('true')\""),
               ["[energy].potential", "not allowed"]),
    "attribute": (("potential = \"0\"", "potential = \"q1.real\""), ["[energy].potential", "Attribute"]),
    "lambda": (("potential = \"0\"", "potential = \"(lambda: 1)()\""), ["[energy].potential", "not allowed"]),
    "missing section": (("[task]\nstart = [0.0, 0.0]\ntarget = [2.0, 1.0]\ntolerance = [0.01, 0.01]\n", ""),
                        ["missing section [task]"]),
    "bounds order": (("lower = [-600.0, -500.0]", "lower = [-600.0, 500.0]"), ["[actuators]", "joint 2", "lower < upper"]),
    "lengths": (("upper = [600.0, 500.0]", "upper = [600.0]"), ["[actuators].upper", "expected 2 values"]),
    "not positive definite": (("(m2 + M)*q2_dot**2/2", "(m2 - M - 10)*q2_dot**2/2"),
                              ["[energy].kinetic", "not positive definite"]),
    "toml syntax": (("[model]", "[model"), ["not valid TOML"]),
    "joint kind": (('coordinates = ["q1", "q2"]', 'coordinates = ["q1", "q2"]\njoints = ["revolute", "ball"]'),
                   ["[model].joints", "'ball'"]),
}


def _write(tmp_path: Path, replace: tuple[str, str]) -> Path:
    old, new = replace
    assert old in POLAR_TOML
    path = tmp_path / "arm.toml"
    path.write_text(POLAR_TOML.replace(old, new))
    return path


def test_design_example_loads(tmp_path):
    path = tmp_path / "polar.toml"
    path.write_text(POLAR_TOML)
    model = load_model(path)
    assert model.coordinates == ("q1", "q2")
    assert model.bounds.upper == (600.0, 500.0)
    assert list(model.task.signs) == [1.0, 1.0]


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_message_names_file_and_field(case, tmp_path):
    from dyngen.derive import derive

    replace, fragments = BAD_INPUTS[case]
    path = _write(tmp_path, replace)
    with pytest.raises(ModelError) as info:
        derive(load_model(path))
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.parametrize("case", ["syntax", "import", "bounds order", "not positive definite"])
def test_cli_bad_input_exit_code_and_no_cache_write(case, tmp_path):
    replace, fragments = BAD_INPUTS[case]
    path = _write(tmp_path, replace)
    cache = tmp_path / "cache"
    env = dict(os.environ, DYNGEN_CACHE_DIR=str(cache))
    proc = subprocess.run([sys.executable, "-m", "dyngen", "derive", str(path), "--json"],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragments[0] in lines[0], proc.stderr
    assert not cache.exists() or not any(cache.iterdir())


def test_unknown_builtin_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "dyngen", "derive", "no_such_arm"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "unknown model 'no_such_arm'" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


SERIAL_TOML = """\
[model]
name = "two_link"
coordinates = ["q1", "q2"]
[serial_arm]
gravity = [0.0, -9.81, 0.0]
[[serial_arm.links]]
joint = "revolute"
a = 0.8
mass = 20.0
com = [-0.4, 0.0, 0.0]
inertia = [0.0, 1.0666666666666667, 1.0666666666666667, 0.0, 0.0, 0.0]
motor_inertia = 0.5
[[serial_arm.links]]
joint = "revolute"
a = 0.6
mass = 10.0
com = [-0.3, 0.0, 0.0]
inertia = [[0.0, 0.0, 0.0], [0.0, 0.3, 0.0], [0.0, 0.0, 0.3]]
motor_inertia = 0.2
[actuators]
upper = [250.0, 150.0]
lower = [-250.0, -150.0]
[task]
start = [-1.5707963267948966, 0.0]
target = [0.0, 1.5707963267948966]
[limits]
lower = [-3.2, -3.2]
upper = [3.2, 3.2]
"""


def test_serial_arm_toml_matches_builtin(tmp_path, rng):
    """A DH table in TOML derives the same equations as the built-in planar2r."""
    import sympy as sp

    from dyngen.derive import derive
    from dyngen.models import get_model

    path = tmp_path / "two_link.toml"
    path.write_text(SERIAL_TOML)
    model = load_model(path)
    assert model.serial_arm is not None and model.limits.upper == (3.2, 3.2)
    ours, builtin = derive(model), derive(get_model("planar2r"))
    args = list(ours.q) + list(ours.u)
    for a, b in ((ours.mass_matrix, builtin.mass_matrix), (ours.bias, builtin.bias)):
        fa, fb = sp.lambdify(args, a), sp.lambdify(args, b)
        for _ in range(20):
            x = rng.uniform(-2, 2, 4)
            np.testing.assert_allclose(np.array(fa(*x), float), np.array(fb(*x), float), rtol=1e-12, atol=1e-12)


def test_serial_arm_bad_joint_type(tmp_path):
    path = tmp_path / "arm.toml"
    path.write_text(SERIAL_TOML.replace('joint = "revolute"\na = 0.6', 'joint = "spherical"\na = 0.6'))
    with pytest.raises(ModelError, match=r"\[serial_arm\].links\[1\].joint: expected 'revolute' or 'prismatic'"):
        load_model(path)
