"""The command line: JSON documents carry DESIGN.md's keys; bad input is one line, exit 2."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest


def run(*args):
    return subprocess.run([sys.executable, "-m", "dyngen", *args], capture_output=True, text=True)


def run_json(*args, code=0):
    proc = run(*args, "--json")
    assert proc.returncode == code, proc.stderr
    return json.loads(proc.stdout)  # stdout holds exactly one JSON document


def test_derive_json_keys():
    doc = run_json("derive", "polar")
    assert {"coordinates", "mass_matrix", "bias", "parameters", "library", "timings"} <= set(doc)
    assert doc["coordinates"] == ["q1", "q2"]
    assert doc["mass_matrix"][1][1] in ("M + m2", "m2 + M")


def test_simulate_json_row7():
    doc = run_json("simulate", "polar", "--order", "1,2", "--start", "1.011", "--switch", "1.151,0.326")
    assert doc["status"] == "success"
    assert abs(doc["T"] - 2.121) < 1e-3  # the paper prints T = 2.121 s for row 7
    kinds = sorted((e["joint"], e["kind"]) for e in doc["events"])
    assert kinds == [(1, "start"), (1, "stop"), (1, "switch"), (2, "start"), (2, "stop"), (2, "switch")]
    assert set(doc["holding"]) == {"max_abs", "within_bounds"} and doc["holding"]["within_bounds"] is True


def test_shoot_json_keys_and_residual():
    doc = run_json("shoot", "polar", "--order", "1,2", "--start", "1.011")
    assert {"status", "T", "final", "events", "holding", "switch", "iterations", "simulations", "residual"} <= set(doc)
    assert doc["status"] == "converged"
    assert max(abs(r) for r in doc["residual"]) <= 1e-10


def test_optimize_json_orders(tmp_path):
    csv_path = tmp_path / "orders.csv"
    doc = run_json("optimize", "polar", "--orders", "1,2", "2,1", "--csv", str(csv_path))
    assert [o["order"] for o in doc["orders"]] == [[1, 2], [2, 1]]
    for o in doc["orders"]:
        assert {"order", "start", "switch", "final", "T", "status"} <= set(o)
    assert doc["best"]["T"] == min(o["T"] for o in doc["orders"])
    assert len(csv_path.read_text().strip().splitlines()) == 3


def test_optimize_plots(tmp_path):
    proc = run("optimize", "polar", "--plot", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == ["polar_p0_motion.png", "polar_start_scan.png"]
    assert all((tmp_path / p).stat().st_size > 10_000 for p in pngs)


@pytest.mark.slow
@pytest.mark.ipopt
def test_crosscheck_json_keys():
    doc = run_json("crosscheck", "polar")
    assert {"T_shooting", "T_nlp_fixed", "T_free"} <= set(doc)
    assert abs(doc["T_nlp_fixed"] - doc["T_shooting"]) < 1e-6 * doc["T_shooting"]
    assert doc["T_free"] <= doc["T_shooting"] + 1e-6


@pytest.mark.parametrize("args, fragment", [
    (["simulate", "polar", "--order", "1,2", "--start", "1.011", "--switch", "2.5,0.3"], "--switch: value 2.5 of joint 1"),
    (["simulate", "polar", "--order", "1,2", "--start", "1.011", "--switch", "1.1"], "expected 2 values"),
    (["simulate", "polar", "--order", "1,3", "--start", "1", "--switch", "1,0.5"], "permutation"),
    (["simulate", "polar", "--order", "1,2", "--start", "1", "--switch", "1,inf"], "finite"),
    (["simulate", "polar", "--order", "1,2", "--start", "1", "--switch", "1,0.5", "--rtol", "-1"], "--rtol"),
    (["optimize", "polar", "--orders", "1,2", "1,1"], "--orders 1,1"),
])
def test_bad_input_is_one_line(args, fragment):
    proc = run(*args)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], proc.stderr


def test_failed_motion_is_a_status_not_a_traceback(tmp_path):
    """A lift whose bound is below its weight: the simulation reports a stall, exit 1."""
    model = tmp_path / "lift.toml"
    model.write_text("""
[model]
name = "lift"
coordinates = ["z"]
[parameters]
m = 10.0
g = 9.81
[energy]
kinetic = "m*z_dot**2/2"
potential = "m*g*z"
[actuators]
upper = [50.0]
lower = [-50.0]
[task]
start = [0.0]
target = [0.5]
""")
    proc = run("simulate", str(model), "--switch", "0.25", "--json")
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert json.loads(proc.stdout)["status"] == "stall"
