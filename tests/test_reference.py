"""Tests of the pure-Python reference simulator (dyngen.reference) against closed forms."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from dyngen.functions import build_functions
from dyngen.model import ActuatorBounds, ManipulatorModel, Task
from dyngen.reference import casadi_held_dynamics, lambdify_held_dynamics, reference_simulate
from dyngen.simulate import PControl, SimulationStatus

T1 = 2 * math.sqrt(2 * 293 / 600)
T2 = 2 * math.sqrt(197 / 500)


def polar(target=(2.0, 1.0)):
    q1, q2, u1, u2 = sp.symbols("q1 q2 q1_dot q2_dot", real=True)
    s = 97 * q2 + 100 * (q2 + 1)
    M = sp.Matrix([[193 + 97 * q2**2 + 100 * (q2 + 1)**2, 0], [0, 197]])
    N = sp.Matrix([2 * s * u2 * u1, -s * u1**2])
    model = ManipulatorModel(name="polar", coordinates=("q1", "q2"), parameters={},
                             bounds=ActuatorBounds(upper=(600.0, 500.0), lower=(-600.0, -500.0)),
                             task=Task(start=(0.0, 0.0), target=target, tolerance=(0.01, 0.01)))
    return model, lambdify_held_dynamics(M, N, (q1, q2), (u1, u2)), (M, N, (q1, q2), (u1, u2))


@pytest.mark.parametrize("target, control, T", [
    ((2.0, 0.0), PControl((0,), (), (1.0, 0.0)), T1),
    ((0.0, 1.0), PControl((1,), (), (0.0, 0.5)), T2),
    ((2.0, 1.0), PControl((0, 1), (2.0,), (1.0, 0.5)), T1 + T2),
])
def test_closed_forms(target, control, T):
    model, dyn, _ = polar(target)
    r = reference_simulate(dyn, model, control)
    assert r.status is SimulationStatus.SUCCESS
    assert abs(r.T - T) < 1e-9
    np.testing.assert_allclose(r.final, target, atol=1e-9)


def test_table1_row7():
    model, dyn, _ = polar()
    r = reference_simulate(dyn, model, PControl((0, 1), (1.011,), (1.151, 0.326)))
    assert r.success and abs(r.T - 2.121) < 1e-3          # the paper prints 2.121 s
    np.testing.assert_allclose(r.final, [2.002, 0.998], atol=0.011)  # paper: 2.002, 0.998
    kinds = [(e.joint, e.kind) for e in r.events]
    assert kinds[:2] == [(0, "start"), (1, "start")] and len(kinds) == 6


def test_lambdify_matches_casadi():
    model, dyn, (M, N, qs, us) = polar()
    q, qd = ca.SX.sym("q", 2), ca.SX.sym("qd", 2)
    Mc = ca.SX(2, 2)
    Mc[0, 0] = 193 + 97 * q[1]**2 + 100 * (q[1] + 1)**2
    Mc[1, 1] = 197
    s = 97 * q[1] + 100 * (q[1] + 1)
    Nc = ca.vertcat(2 * s * qd[1] * qd[0], -s * qd[0]**2)
    cas = casadi_held_dynamics(build_functions("p", q, qd, Mc, Nc).held_dynamics)
    rng = np.random.default_rng(42)
    for _ in range(20):
        x = rng.normal(size=6)
        moving = rng.integers(0, 2, size=2).astype(float)
        a, b = dyn(x[:2], x[2:4], x[4:] * 100, moving), cas(x[:2], x[2:4], x[4:] * 100, moving)
        np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a[1], b[1], rtol=1e-12, atol=1e-9)
        assert (a[2] > 0) == (b[2] > 0)


def test_stall_and_holding_infeasible():
    model, dyn, _ = polar()
    weak = ManipulatorModel(name="w", coordinates=model.coordinates, parameters={},
                            bounds=ActuatorBounds(upper=(600.0, 100.0), lower=(-600.0, -100.0)),
                            task=model.task)
    r = reference_simulate(dyn, weak, PControl((0, 1), (1.011,), (1.151, 0.326)))
    assert r.status is SimulationStatus.HOLDING_INFEASIBLE
    assert not r.holding_within_bounds and r.holding_max[1] > 100.0
