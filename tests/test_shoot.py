"""Shooting (eq. 8): closed forms, the paper's bisection, Newton, bad input, infeasible tasks."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from dyngen.build import build_model
from dyngen.errors import ShootingError
from dyngen.model import make_model
from dyngen.shoot import ShootConfig, ShootingStatus, shoot

from helpers import POLAR_T1, POLAR_T2


def _single_joint(inertia, upper, lower, target):
    return build_model(make_model("slider", ["x"], parameters={"I": inertia}, kinetic="I*x_dot**2/2",
                                  upper=[upper], lower=[lower], start=[0.0], target=[target],
                                  tolerance=[1e-3]))


@pytest.mark.parametrize("method", ["newton", "bisection"])
def test_single_joint_asymmetric_bounds_closed_form(method):
    """I x'' = R, R^a = 3, R^d = -1: switch at 1/4 of the travel; T = sqrt(2 d1/a) + sqrt(2 d2/d)."""
    inertia, up, lo, L = 2.0, 3.0, -1.0, 1.5
    compiled = _single_joint(inertia, up, lo, L)
    a, d = up / inertia, -lo / inertia
    d1 = L * d / (a + d)
    T_exact = np.sqrt(2 * d1 / a) + np.sqrt(2 * (L - d1) / d)
    res = shoot(compiled, (0,), (), config=ShootConfig(method=method))
    assert res.success
    tol = 1e-10 if method == "newton" else 1e-3  # bisection stops at the task's eps (eq. 9)
    assert abs(res.final[0] - L) <= tol
    if method == "newton":
        assert abs(res.switch_values[0] - d1) < 1e-9
        assert abs(res.T - T_exact) < 1e-9


def test_sequential_polar_closed_form(compiled_models):
    """Order (1,2) with p = q1^f: joint 2 starts at joint 1's stop; q^s at the midpoints, T = T1 + T2."""
    res = shoot(compiled_models("polar"), (0, 1), (2.0,))
    assert res.success and res.max_residual <= 1e-10
    np.testing.assert_allclose(res.switch_values, [1.0, 0.5], atol=1e-9)
    assert abs(res.T - (POLAR_T1 + POLAR_T2)) < 1e-9


@pytest.mark.parametrize("p", [0.0, 0.3, 0.655, 0.912, 1.011, 1.114, 1.5, 1.9])
def test_newton_meets_tight_tolerance(p, compiled_models):
    res = shoot(compiled_models("polar"), (0, 1), (p,))
    assert res.status is ShootingStatus.CONVERGED, res.message
    assert res.max_residual <= 1e-10
    assert res.simulation.success


@pytest.mark.parametrize("p", [0.0, 0.655, 1.011])
def test_bisection_meets_eq9_and_agrees_with_newton(p, compiled_models):
    compiled = compiled_models("polar")
    eps = np.asarray(compiled.model.task.tolerance)
    bis = shoot(compiled, (0, 1), (p,), config=ShootConfig(method="bisection", tol=None))
    newton = shoot(compiled, (0, 1), (p,))
    assert bis.success
    assert np.all(np.abs(bis.residual) < eps)  # condition (9)
    # F is Lipschitz in q^s with a constant of order 1 here; a factor 5 covers the coupling
    assert np.all(np.abs(bis.switch_values - newton.switch_values) < 5 * eps)


def test_bad_order_and_start_values(compiled_models):
    compiled = compiled_models("polar")
    with pytest.raises(ShootingError, match="permutation"):
        shoot(compiled, (0, 0), (1.0,))
    with pytest.raises(ShootingError, match=r"start\[1\]` = 2.5"):
        shoot(compiled, (0, 1), (2.5,))
    with pytest.raises(ShootingError, match="expected 1"):
        shoot(compiled, (0, 1), ())


def test_unreachable_task_is_a_status():
    """A vertical slider whose bound is below its weight cannot lift off: a status, no number."""
    compiled = build_model(make_model("lift", ["z"], parameters={"m": 10.0, "g": 9.81},
                                      kinetic="m*z_dot**2/2", potential="m*g*z",
                                      upper=[50.0], lower=[-50.0], start=[0.0], target=[0.5]))
    res = shoot(compiled, (0,), ())
    assert not res.success
    assert res.status is ShootingStatus.SIMULATION_FAILED
    assert "STALL" in res.message or "HOLDING" in res.message


@pytest.mark.parametrize("args, fragment", [
    (["--order", "1,1", "--start", "1"], "--order"),
    (["--order", "1,2", "--start", "3.0"], "start"),
    (["--order", "1,2", "--start", "abc"], "--start"),
    (["--order", "1,2", "--start", "nan"], "--start"),
])
def test_cli_bad_input_is_one_line(args, fragment):
    proc = subprocess.run([sys.executable, "-m", "dyngen", "shoot", "polar", *args], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and fragment in proc.stderr
