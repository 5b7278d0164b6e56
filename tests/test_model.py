"""Model files: the DESIGN.md format loads; every kind of bad input is one clear line."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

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
