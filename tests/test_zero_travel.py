"""Tasks with zero travel through every command: no joint moves (T = 0, nothing moves), or
one joint moves while the other is held throughout (closed form of DESIGN.md section 2).

The model files are the polar manipulator of eq. (10), written here into tmp_path.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from helpers import POLAR_T1

POLAR = """
[model]
name = "{name}"
coordinates = ["q1", "q2"]
[parameters]
J = 193.0
m2 = 97.0
M = 100.0
a = 1.0
[equations]
mass_matrix = [["J + m2*q2**2 + M*(q2 + a)**2", "0"], ["0", "m2 + M"]]
bias = ["2*(m2*q2 + M*(q2 + a))*q2_dot*q1_dot", "-(m2*q2 + M*(q2 + a))*q1_dot**2"]
[actuators]
upper = [600.0, 500.0]
lower = [-600.0, -500.0]
[task]
start = {start}
target = {target}
tolerance = [0.01, 0.01]
"""


@pytest.fixture(scope="module")
def still(tmp_path_factory):
    """start == target: nothing moves."""
    path = tmp_path_factory.mktemp("zero") / "still.toml"
    path.write_text(POLAR.format(name="still", start="[0.5, 0.25]", target="[0.5, 0.25]"))
    return str(path)


@pytest.fixture(scope="module")
def joint1(tmp_path_factory):
    """Joint 1 from 0 to 2 rad, joint 2 held at q2 = 0 (I1 = 293 kg m^2 constant)."""
    path = tmp_path_factory.mktemp("zero") / "joint1.toml"
    path.write_text(POLAR.format(name="joint1", start="[0.0, 0.0]", target="[2.0, 0.0]"))
    return str(path)


def run(*args):
    return subprocess.run([sys.executable, "-m", "dyngen", *args], capture_output=True, text=True,
                          timeout=300)


def run_json(*args, code=0):
    proc = run(*args, "--json")
    assert proc.returncode == code, proc.stderr
    assert "Traceback" not in proc.stderr
    return json.loads(proc.stdout)


def one_line_error(proc, *words):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for w in words:
        assert w in lines[0]


# ------------------------------------------------------------------------- nothing moves

def test_derive_still(still):
    doc = run_json("derive", still)
    assert doc["coordinates"] == ["q1", "q2"]


def test_simulate_still_is_zero_time(still):
    doc = run_json("simulate", still, "--switch=0.5,0.25")
    assert doc["status"] == "success"
    assert doc["T"] == 0.0 and doc["events"] == []
    assert doc["final"] == [0.5, 0.25]
    assert doc["holding"]["within_bounds"] is True


def test_simulate_still_rejects_an_order(still):
    one_line_error(run("simulate", still, "--order", "1", "--switch=0.5,0.25"), "--order")


def test_shoot_still_is_zero_time(still):
    doc = run_json("shoot", still)
    assert doc["status"] == "converged" and doc["T"] == 0.0
    assert doc["residual"] == [0.0, 0.0] and doc["order"] == []


def test_optimize_still_is_zero_time(still, tmp_path):
    proc = run("optimize", still, "--json", "--plot", str(tmp_path))
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr  # no warning either
    doc = json.loads(proc.stdout)
    assert doc["best"]["T"] == 0.0 and doc["best"]["order"] == []
    assert doc["best"]["final"] == [0.5, 0.25]
    assert len(doc["figures"]) == 2 and all((tmp_path / f).stat().st_size > 0 for f in doc["figures"])


@pytest.mark.ipopt
def test_crosscheck_still_is_zero_time(still):
    doc = run_json("crosscheck", still)
    assert doc["T_shooting"] == 0.0 and doc["T_nlp_fixed"] == 0.0 and doc["T_free"] == 0.0
    assert doc["rel_diff_fixed"] == 0.0 and doc["gap_free_percent"] == 0.0
    for key in ("fixed", "free"):
        assert doc[key]["status"] == "No_Motion" and doc[key]["success"] is True
        assert doc[key]["iterations"] == 0
    proc = run("crosscheck", still)  # the text report too
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert "no joint moves" in proc.stdout


# ------------------------------------------------------- joint 1 moves, joint 2 is held

def test_derive_joint1(joint1):
    assert run_json("derive", joint1)["coordinates"] == ["q1", "q2"]


def test_simulate_joint1_closed_form(joint1):
    """Switch at mid-travel with constant inertia: T = 2 sqrt(2 I1 / 600), q2 stays 0."""
    doc = run_json("simulate", joint1, "--switch=1.0,0.0")
    assert doc["status"] == "success"
    assert abs(doc["T"] - POLAR_T1) < 1e-8
    assert abs(doc["final"][0] - 2.0) < 1e-8 and doc["final"][1] == 0.0
    assert {e["joint"] for e in doc["events"]} == {1}
    assert doc["holding"]["within_bounds"] is True
    assert 0.0 < doc["holding"]["max_abs"][1] <= 500.0  # centrifugal load on the held joint


def test_simulate_joint1_rejects_the_held_joint_in_the_order(joint1):
    one_line_error(run("simulate", joint1, "--order", "1,2", "--start", "1.0", "--switch=1.0,0.0"),
                   "--order", "1")


def test_shoot_joint1_closed_form(joint1):
    doc = run_json("shoot", joint1)
    assert doc["status"] == "converged" and doc["order"] == [1]
    assert abs(doc["switch"][0] - 1.0) < 1e-8
    assert abs(doc["T"] - POLAR_T1) < 1e-8


def test_optimize_joint1_closed_form(joint1):
    doc = run_json("optimize", joint1)
    assert [o["order"] for o in doc["orders"]] == [[1]]
    assert abs(doc["best"]["T"] - POLAR_T1) < 1e-8


@pytest.mark.ipopt
def test_crosscheck_joint1(joint1):
    doc = run_json("crosscheck", joint1)
    assert abs(doc["T_shooting"] - POLAR_T1) < 1e-8
    assert abs(doc["T_nlp_fixed"] - POLAR_T1) < 1e-6 * POLAR_T1
    assert doc["fixed"]["status"] == "Solve_Succeeded"
    # the free problem may move joint 2 as well: a lower bound of the P-control time
    assert doc["free"]["status"] == "Solve_Succeeded"
    assert doc["T_free"] <= doc["T_shooting"] + doc["free"]["discretization_error"]
    assert doc["gap_free_percent"] == pytest.approx(
        100 * (doc["T_shooting"] - doc["T_free"]) / doc["T_shooting"], rel=1e-12)
