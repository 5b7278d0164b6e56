"""Shooting in C (``dyngen_shoot``, dyngen.cshoot) against the Python shooting loop of
dyngen.shoot on the same compiled simulator: the same statuses, iteration and simulation
counts, and switching values, F and T to 1e-10, for Newton and the paper's bisection, on
converging and failing solves; the shooting struct laid out by the compiler equals its
ctypes mirror."""
from __future__ import annotations

import ctypes
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest

from dyngen.codegen import runtime_sources
from dyngen.errors import ShootingError
from dyngen.pcontrol.abi import SHOOT_FIELDS, SHOOT_METHODS, ShootIO
from dyngen.shoot import METHODS, SHOOTING_CODES, ShootConfig, ShootingStatus, shoot
from dyngen.simulate import SimulateConfig, Simulator

AGREE = 1e-10


def _both(compiled, order, p, sim=None, full_result=False, **config):
    sim = sim or Simulator(compiled)
    return tuple(shoot(compiled, order, p, simulator=sim, full_result=full_result,
                       config=ShootConfig(engine=engine, **config)) for engine in ("native", "python"))


def _assert_agree(c, py):
    assert (c.status, c.iterations, c.simulations, c.simulation_status) == \
        (py.status, py.iterations, py.simulations, py.simulation_status)
    np.testing.assert_allclose(c.switch_values, py.switch_values, rtol=0, atol=AGREE)
    np.testing.assert_allclose(c.final, py.final, rtol=0, atol=AGREE)
    np.testing.assert_allclose(c.residual, py.residual, rtol=0, atol=AGREE)
    assert abs(c.T - py.T) <= AGREE
    np.testing.assert_allclose(c.t_stop, py.t_stop, rtol=0, atol=AGREE)
    assert abs(np.max(c.t_stop) - c.T) <= AGREE


# Table 1 rows (polar, start values of the paper), cylindrical and planar2r, both methods.
CASES = [
    ("polar", (0, 1), (0.0,)), ("polar", (1, 0), (1.0,)), ("polar", (0, 1), (2.0,)),
    ("polar", (0, 1), (0.655,)), ("polar", (0, 1), (1.114,)), ("polar", (0, 1), (0.912,)),
    ("polar", (0, 1), (1.011,)),
    ("cylindrical", (0, 1, 2), (1.0, 0.5)), ("cylindrical", (2, 0, 1), (0.25, 1.5)),
    ("cylindrical", (1, 2, 0), (0.0, 0.5)),
    ("planar2r", (0, 1), (-0.7853981633974483,)), ("planar2r", (1, 0), (1.1780972450961724,)),
]


@pytest.mark.parametrize("method, tol", [("newton", 1e-10), ("bisection", None)])
@pytest.mark.parametrize("name, order, p", CASES)
def test_c_shooting_agrees_with_python(name, order, p, method, tol, compiled_models):
    c, py = _both(compiled_models(name), order, p, method=method, tol=tol)
    assert c.status is ShootingStatus.CONVERGED
    _assert_agree(c, py)


def test_bisection_with_the_task_tolerance(compiled_models):
    """A task eps of 1e-6 (eq. 9): more halvings, the same iterates in C and in Python."""
    base = compiled_models("polar")
    model = replace(base.model, task=replace(base.model.task, tolerance=(1e-6, 2e-6)))
    compiled = replace(base, model=model)
    c, py = _both(compiled, (0, 1), (1.011,), method="bisection", tol=None)
    assert c.status is ShootingStatus.CONVERGED and np.all(np.abs(c.residual) < [1e-6, 2e-6])
    _assert_agree(c, py)
    coarse = shoot(base, (0, 1), (1.011,), config=ShootConfig(method="bisection", tol=None))
    assert c.simulations > coarse.simulations


def test_bisection_with_a_tolerance_from_the_config(compiled_models):
    """Whatever tolerance shoot() gives the bisection, C and Python run the same halvings."""
    c, py = _both(compiled_models("cylindrical"), (0, 1, 2), (1.0, 0.5), method="bisection", tol=1e-6)
    assert c.status is ShootingStatus.CONVERGED
    _assert_agree(c, py)


@pytest.mark.parametrize("method, tol", [("newton", 1e-10), ("bisection", None)])
def test_held_joints_and_three_moving_joints(method, tol, compiled_models):
    """puma560: three of six joints move, three are held against gravity."""
    c, py = _both(compiled_models("puma560"), (0, 2, 1), (0.5, 0.25), method=method, tol=tol)
    assert c.status is py.status
    _assert_agree(c, py)


@pytest.mark.parametrize("name, order, p, method, tol, status", [
    # Newton's residual stops decreasing (no P-control with these start values)
    ("planar2r", (1, 0), (0.39269908169872414,), "newton", 1e-10, ShootingStatus.STALLED),
    # every start fails (joint 2 starts with joint 1 and stalls): retreats and all restarts
    ("planar2r", (0, 1), (-1.5707963267948966,), "newton", 1e-10, ShootingStatus.SIMULATION_FAILED),
    ("planar2r", (1, 0), (0.39269908169872414,), "bisection", None, ShootingStatus.SIMULATION_FAILED),
    # a long stall among near-singular Jacobians (hundreds of simulations): the steps are
    # bit-identical, else two roundings of the linear solve would end at different points
    ("planar3", (2, 0, 1), (0.2, -1.2374629934615633), "newton", 1e-10, ShootingStatus.STALLED),
    ("planar3", (0, 1, 2), (-1.2374629934615633, 0.3), "newton", 1e-10, ShootingStatus.STALLED),
])
def test_failures_agree(name, order, p, method, tol, status, compiled_models):
    c, py = _both(compiled_models(name), order, p, method=method, tol=tol)
    assert c.status is status
    _assert_agree(c, py)


@pytest.mark.parametrize("method, tol", [("newton", 1e-10), ("bisection", None)])
def test_no_convergence_within_max_iterations(method, tol, compiled_models):
    c, py = _both(compiled_models("polar"), (0, 1), (1.011,), method=method, tol=tol, max_iterations=1)
    assert c.status is ShootingStatus.NO_CONVERGENCE and c.iterations == 1
    _assert_agree(c, py)


def test_warm_start_and_full_result(compiled_models):
    """The synthesis' call (initial, full_result=False) and the full result with events."""
    compiled = compiled_models("polar")
    sim = Simulator(compiled)
    first = shoot(compiled, (0, 1), (1.0,), simulator=sim)
    results = [shoot(compiled, (0, 1), (1.011,), simulator=sim, initial=first.switch_values,
                     config=ShootConfig(engine=e)) for e in ("native", "python")]
    c, py = results
    _assert_agree(c, py)
    assert c.simulations < shoot(compiled, (0, 1), (1.011,), simulator=sim).simulations
    assert [(e.joint, e.kind) for e in c.simulation.events] == [(e.joint, e.kind) for e in py.simulation.events]
    for a, b in zip(c.simulation.events, py.simulation.events):
        assert abs(a.t - b.t) <= AGREE
    assert c.simulation.holding_within_bounds == py.simulation.holding_within_bounds
    np.testing.assert_allclose(c.simulation.holding_max, py.simulation.holding_max, rtol=1e-9)
    # the finish times of a full result are its stop events, as those of final()
    lean = shoot(compiled, (0, 1), (1.011,), simulator=sim, initial=first.switch_values, full_result=False,
                 config=ShootConfig(engine="python"))
    for res in results:
        np.testing.assert_allclose(res.t_stop, lean.t_stop, rtol=0, atol=AGREE)
        assert sorted(res.t_stop) == sorted(e.t for e in res.simulation.events if e.kind == "stop")
    # the simulator's own switching-value buffer is untouched by the C solve
    again = sim.final((0, 1), (1.011,), tuple(c.switch_values))
    assert abs(again.T - c.T) <= AGREE


def test_engines_select_the_loop(compiled_models):
    compiled = compiled_models("polar")
    assert Simulator(compiled).shooter() is not None
    reference = Simulator(compiled, SimulateConfig(backend="reference"))
    assert reference.shooter() is None
    with pytest.raises(ShootingError, match="`engine` 'native'"):
        shoot(compiled, (0, 1), (1.011,), simulator=reference, config=ShootConfig(engine="native"))
    with pytest.raises(ShootingError, match="`engine` 'gpu' is unknown"):
        ShootConfig(engine="gpu")


def test_python_linear_solve_against_numpy(rng):
    """dyngen.shoot._solve (the C solve's operations) against LAPACK, and its singular case."""
    from dyngen.shoot import _solve

    for m in range(1, 7):
        J, r = rng.normal(size=(m, m)), rng.normal(size=m)
        np.testing.assert_allclose(_solve(J, r), np.linalg.solve(J, r), rtol=1e-9, atol=1e-12)
    assert _solve(np.array([[1.0, 2.0], [2.0, 4.0]]), np.ones(2)) is None
    assert _solve(np.zeros((1, 1)), np.ones(1)) is None


@pytest.mark.parametrize("m", [1, 3, 17])
def test_restart_points_are_the_seeded_draws(m):
    """Newton's restarts after failed starts: trial t (3..20) starts from
    default_rng(t).uniform(0.05, 0.95, m), whatever the number of moving joints."""
    from dyngen.shoot import N_RESTARTS, N_RETREATS, _restarts

    table = _restarts(m)
    assert table.shape == (N_RESTARTS, m) and table.flags.c_contiguous
    for k in range(N_RESTARTS):
        trial = N_RETREATS + 1 + k
        np.testing.assert_array_equal(table[k], np.random.default_rng(trial).uniform(0.05, 0.95, m))


def test_methods_and_statuses_tables():
    assert tuple(METHODS) == SHOOT_METHODS
    assert SHOOTING_CODES == tuple(ShootingStatus)


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")
def test_shoot_struct_layout_and_enums_match(tmp_path):
    src = runtime_sources()
    (tmp_path / "dyngen_abi.h").write_text(src["dyngen_abi.h"])
    lines = ['#include <stdio.h>', '#include <stddef.h>', '#include "dyngen_abi.h"', "int main(void) {",
             '    printf("size %zu\\n", sizeof(dyngen_shoot_io));']
    lines += [f'    printf("{name} %zu\\n", offsetof(dyngen_shoot_io, {name}));' for _, name, _ in SHOOT_FIELDS]
    lines += [f'    printf("SH_{s.name} %d\\n", SH_{s.name});' for s in SHOOTING_CODES]
    lines += [f'    printf("SHOOT_{m.upper()} %d\\n", SHOOT_{m.upper()});' for m in SHOOT_METHODS]
    lines += ["    return 0;", "}"]
    (tmp_path / "probe.c").write_text("\n".join(lines) + "\n")
    subprocess.run(["cc", "-o", str(tmp_path / "probe"), str(tmp_path / "probe.c")], check=True, cwd=tmp_path)
    out = dict(line.split() for line in subprocess.run([str(tmp_path / "probe")], capture_output=True,
                                                       text=True, check=True).stdout.splitlines())
    assert int(out["size"]) == ctypes.sizeof(ShootIO)
    for _, name, _ in SHOOT_FIELDS:
        assert int(out[name]) == getattr(ShootIO, name).offset, name
    for code, s in enumerate(SHOOTING_CODES):
        assert int(out[f"SH_{s.name}"]) == code
    for code, m in enumerate(SHOOT_METHODS):
        assert int(out[f"SHOOT_{m.upper()}"]) == code
