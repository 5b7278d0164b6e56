"""Tests of the compiled P-control simulator (templates/c/dyngen_pcontrol.c, dyngen.simulate).

The test models are given by sympy M, N (equations form) and compiled through dyngen's
pipeline; the built-in models are added to MODEL_BUILDERS for the parametrized comparison
with the reference simulator, whose dynamics are lambdified from sympy independently.
"""
from __future__ import annotations

import math
import shutil
import subprocess
import types
import warnings
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from dyngen._templating import render_template
from dyngen.errors import SimulationError
from dyngen.functions import build_functions
from dyngen.model import ActuatorBounds, ManipulatorModel, PositionLimits, Task
from dyngen.reference import lambdify_held_dynamics, reference_simulate
from dyngen.simulate import (PControl, SimulateConfig, SimulationStatus, Simulator, simulate)

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")

J, M2, MT, A = 193.0, 97.0, 100.0, 1.0   # polar model, paper eq. (10)
M3, G = 50.0, 9.81                        # vertical joint of the 3-DOF model
T1 = 2 * math.sqrt(2 * 293 / 600)         # joint 1 alone, I = J + M a^2 = 293 kg m^2
T2 = 2 * math.sqrt(197 / 500)             # joint 2 alone, m2 + M = 197 kg


def _model(name, coords, upper, lower, start, target, limits=None):
    return ManipulatorModel(name=name, coordinates=coords, parameters={},
                            bounds=ActuatorBounds(upper=upper, lower=lower),
                            task=Task(start=start, target=target, tolerance=(0.01,) * len(coords)),
                            limits=limits)


def polar():
    """Paper eq. (10): (model, M, N, q, u)."""
    q1, q2, u1, u2 = sp.symbols("q1 q2 q1_dot q2_dot", real=True)
    s = M2 * q2 + MT * (q2 + A)
    M = sp.Matrix([[J + M2 * q2**2 + MT * (q2 + A)**2, 0], [0, M2 + MT]])
    N = sp.Matrix([2 * s * u2 * u1, -s * u1**2])
    model = _model("polar", ("q1", "q2"), (600.0, 500.0), (-600.0, -500.0), (0.0, 0.0), (2.0, 1.0))
    return model, M, N, (q1, q2), (u1, u2)


def polar3():
    """Polar model plus an independent vertical joint with gravity."""
    _, M, N, q, u = polar()
    q3, u3 = sp.symbols("q3 q3_dot", real=True)
    M = sp.diag(M, sp.Matrix([[M3]]))
    N = sp.Matrix([*N, M3 * G])
    model = _model("polar3", ("q1", "q2", "q3"), (600.0, 500.0, 1500.0), (-600.0, -500.0, -1500.0),
                   (0.0, 0.0, 0.0), (2.0, 1.0, 0.5))
    return model, M, N, (*q, q3), (*u, u3)


def coupled():
    """Two-link arm in a vertical plane: coupled inertia, gravity on the held joint."""
    q1, q2, u1, u2 = sp.symbols("q1 q2 q1_dot q2_dot", real=True)
    a1, a2, a3, g1, g2 = 3.0, 0.5, 0.6, 10.0, 3.0
    c, s = sp.cos(q2), sp.sin(q2)
    M = sp.Matrix([[a1 + 2 * a2 * c, a3 + a2 * c], [a3 + a2 * c, a3]])
    N = sp.Matrix([-a2 * s * (2 * u1 * u2 + u2**2) + g1 * sp.cos(q1) + g2 * sp.cos(q1 + q2),
                   a2 * s * u1**2 + g2 * sp.cos(q1 + q2)])
    model = _model("coupled", ("q1", "q2"), (40.0, 15.0), (-40.0, -15.0), (0.0, 0.0), (1.0, 0.8))
    return model, M, N, (q1, q2), (u1, u2)


MODEL_BUILDERS = {"polar": polar, "polar3": polar3, "coupled": coupled}


def builtin(name):
    """A built-in model as (model, M, N, q, u), M and N with the parameter values."""
    from dyngen.derive import derive
    from dyngen.models import get_model

    eom = derive(get_model(name))
    M, N = eom.numeric()
    return eom.model, M, N, eom.q, eom.u


for _name in ("polar", "cylindrical", "planar2r", "planar3", "puma560"):
    MODEL_BUILDERS[f"builtin_{_name}"] = (lambda n: lambda: builtin(n))(_name)


def build_library(builder, directory):
    """Compile a model through dyngen's pipeline (equations form for the test models);
    returns (CompiledModel, independent lambdified held dynamics)."""
    from dyngen.build import CompileConfig, build_model
    from dyngen.model import make_model

    model, M_sym, N_sym, qs, us = builder()
    if model.kinetic is None and model.serial_arm is None and model.mass_matrix is None:
        b, t = model.bounds, model.task
        limits = None if model.limits is None else (model.limits.lower, model.limits.upper)
        model = make_model(model.name, model.coordinates, mass_matrix=M_sym.tolist(), bias=list(N_sym),
                           upper=b.upper, lower=b.lower, start=t.start, target=t.target,
                           tolerance=t.tolerance, limits=limits)
    compiled = build_model(model, CompileConfig(cache_dir=directory))
    source = compiled.sources.files["dyngen_model.h"]
    assert "Do NOT edit" in source or "do not edit" in source.lower()
    return compiled, lambdify_held_dynamics(M_sym, N_sym, qs, us)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = build_library(MODEL_BUILDERS[name], tmp_path_factory.mktemp(name))
        return cache[name]

    return get


def with_task(compiled, **task):
    """The compiled model with another task (the C reads the task at run time)."""
    model = compiled.model
    new = replace(model, task=replace(model.task, **task))
    return types.SimpleNamespace(model=new, library=compiled.library, functions=compiled.functions)


def event_map(result):
    return {(e.joint, e.kind): e for e in result.events}


# -- closed forms (constant inertia) ----------------------------------------------------------

def test_joint1_alone_closed_form(built):
    compiled = with_task(built("polar")[0], target=(2.0, 0.0))
    r = simulate(compiled, PControl((0,), (), (1.0, 0.0)))
    assert r.status is SimulationStatus.SUCCESS
    assert abs(r.T - T1) < 1e-9
    assert abs(r.final[0] - 2.0) < 1e-9 and r.final[1] == 0.0
    ev = event_map(r)
    assert abs(ev[(0, "switch")].t - T1 / 2) < 1e-9
    # q2 held at 0: holding force -(M a) q1dot^2, largest at the switch
    qdot_max = 600 / 293 * T1 / 2
    assert abs(r.holding_max[1] - MT * A * qdot_max**2) < 1e-6 and r.holding_max[0] == 0.0


def test_joint2_alone_closed_form(built):
    compiled = with_task(built("polar")[0], target=(0.0, 1.0))
    r = simulate(compiled, PControl((1,), (), (0.0, 0.5)))
    assert r.success
    assert abs(r.T - T2) < 1e-9
    assert abs(r.final[1] - 1.0) < 1e-9
    assert r.holding_max[0] < 1e-12  # N1 = 2 (...) q2dot q1dot = 0 while q1dot = 0


def test_sequential_table1_row3(built):
    compiled, _ = built("polar")
    r = simulate(compiled, PControl((0, 1), (2.0,), (1.0, 0.5)))
    assert r.success
    assert abs(r.T - (T1 + T2)) < 1e-9
    np.testing.assert_allclose(r.final, [2.0, 1.0], atol=1e-9)
    ev = event_map(r)
    assert ev[(1, "start")].t == ev[(0, "stop")].t  # start at the previous joint's stop


def test_start_at_stop_before_start_value(built):
    """Joint 1 stops at F1 = 1 < p = 1.5: joint 2 starts at that stop."""
    compiled, _ = built("polar")
    r = simulate(compiled, PControl((0, 1), (1.5,), (0.5, 0.5)))
    ev = event_map(r)
    t_stop = 2 * math.sqrt(2 * 0.5 * 293 / 600)
    assert abs(ev[(0, "stop")].t - t_stop) < 1e-9
    assert ev[(1, "start")].t == ev[(0, "stop")].t
    assert abs(r.T - (t_stop + T2)) < 1e-9


def test_simultaneous_start_and_events_in_one_step(built):
    """Joints 1 and 3 of polar3 (q2 held, constant inertia) start together at t = 0. Their
    motions are exact quadratics, so DOP853 takes steps of ~1 s and joint 1's switch
    (0.988 s) and joint 3's stop (0.995 s) fall into one step: both located, in time order."""
    compiled = with_task(built("polar3")[0], target=(2.0, 0.0, 8.0))
    r = simulate(compiled, PControl((0, 2), (0.0,), (1.0, 0.0, 4.4)))
    assert r.success
    starts = [e for e in r.events if e.kind == "start"]
    assert [(e.joint, e.t) for e in starts] == [(0, 0.0), (2, 0.0)]
    up, down = (1500 - M3 * G) / M3, (1500 + M3 * G) / M3
    ts3 = math.sqrt(2 * 4.4 / up)
    v3 = up * ts3
    ev = event_map(r)
    assert abs(ev[(0, "switch")].t - T1 / 2) < 1e-9
    assert abs(ev[(2, "switch")].t - ts3) < 1e-9
    assert abs(ev[(2, "stop")].t - (ts3 + v3 / down)) < 1e-9
    assert 0 < ev[(2, "stop")].t - ev[(0, "switch")].t < 0.01
    assert abs(r.final[2] - (4.4 + v3**2 / (2 * down))) < 1e-9
    assert abs(r.T - T1) < 1e-9
    assert [e.t for e in r.events] == sorted(e.t for e in r.events)
    assert r.steps <= 8


# -- holding forces ---------------------------------------------------------------------------

def test_polar_holding_force_along_trajectory(built):
    compiled, _ = built("polar")
    control = PControl((0, 1), (1.011,), (1.151, 0.326))
    t_start = event_map(simulate(compiled, control))[(1, "start")].t
    ts = np.linspace(0.0, t_start, 41)
    r = simulate(compiled, control, sample_times=ts)
    tr = r.trajectory
    q2, q1dot = tr.q[:, 1], tr.qdot[:, 0]
    expected = -(M2 * q2 + MT * (q2 + A)) * q1dot**2
    np.testing.assert_allclose(tr.R[:, 1], expected, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(tr.R[:, 0], 600.0, rtol=0, atol=0)  # regime I
    assert r.holding_max[1] >= np.max(np.abs(expected)) - 1e-9


def test_trajectory_matches_events_and_rest(built):
    compiled, _ = built("polar")
    control = PControl((0, 1), (1.011,), (1.151, 0.326))
    r0 = simulate(compiled, control)
    ts = np.array([e.t for e in r0.events] + [r0.T + 1.0])
    r = simulate(compiled, control, sample_times=ts)
    for k, e in enumerate(r0.events[:-1]):
        np.testing.assert_allclose(r.trajectory.q[k], e.q, atol=1e-12)
    np.testing.assert_allclose(r.trajectory.q[-1], r.final, atol=0)
    np.testing.assert_allclose(r.trajectory.qdot[-1], 0.0, atol=0)


def test_holding_infeasible_still_reports(built):
    compiled, _ = built("coupled")
    weak = replace(compiled.model, bounds=ActuatorBounds(upper=(40.0, 5.0), lower=(-40.0, -5.0)))
    weak_c = types.SimpleNamespace(model=weak, library=compiled.library, functions=compiled.functions)
    r = simulate(weak_c, PControl((0, 1), (0.6,), (0.5, 0.45)))
    assert r.status is SimulationStatus.HOLDING_INFEASIBLE
    assert not r.holding_within_bounds and r.holding_max[1] > 5.0
    assert np.all(np.isfinite(r.final)) and r.T > 0


def test_stall_at_start(built):
    """Vertical joint whose bound is below its weight: acceleration at start is downward."""
    compiled, _ = built("polar3")
    weak = replace(compiled.model, bounds=ActuatorBounds(upper=(600.0, 500.0, 400.0),
                                                          lower=(-600.0, -500.0, -400.0)))
    c = types.SimpleNamespace(model=weak, library=compiled.library, functions=compiled.functions)
    r = simulate(c, PControl((0, 1, 2), (0.5, 0.5), (1.0, 0.5, 0.25)))
    assert r.status is SimulationStatus.STALL and not r.success


def test_no_stop_and_limits(built):
    compiled, _ = built("polar")
    r = simulate(compiled, PControl((0, 1), (1.011,), (1.151, 0.326)), config=SimulateConfig(t_max=1.0))
    assert r.status is SimulationStatus.NO_STOP
    limited = replace(compiled.model, limits=PositionLimits(lower=(-1.0, -1.0), upper=(1.9, 2.0)))
    c = types.SimpleNamespace(model=limited, library=compiled.library, functions=compiled.functions)
    r = simulate(c, PControl((0, 1), (1.011,), (1.151, 0.326)))
    assert r.status is SimulationStatus.LIMIT_VIOLATED
    assert abs(r.final[0] - 1.9) < 1e-9


def test_switch_at_start_is_immediate_stop(built):
    compiled, _ = built("polar")
    r = simulate(compiled, PControl((0, 1), (0.0,), (0.0, 0.5)))
    ev = event_map(r)
    assert ev[(0, "stop")].t == 0.0 and r.final[0] == 0.0
    assert abs(r.T - T2) < 1e-9


# -- input validation -------------------------------------------------------------------------

@pytest.mark.parametrize("control, match", [
    (PControl((0, 0), (1.0,), (1.0, 0.5)), "order"),
    (PControl((0, 1), (), (1.0, 0.5)), "start_values"),
    (PControl((0, 1), (1.0,), (1.0,)), "switch_values"),
    (PControl((0, 1), (float("nan"),), (1.0, 0.5)), r"start_values\[0\]"),
    (PControl((0, 1), (1.0,), (1.0, 1.5)), r"switch_values\[1\]"),
    (PControl((1, 0), (-0.1,), (1.0, 0.5)), r"start_values\[0\]"),
])
def test_bad_input(built, control, match):
    compiled, _ = built("polar")
    with pytest.raises(SimulationError, match=match):
        simulate(compiled, control)
    with pytest.raises(ValueError):
        Simulator(compiled).run(control)


def test_bad_sample_times(built):
    with pytest.raises(SimulationError, match="sample_times"):
        simulate(built("polar")[0], PControl((0, 1), (1.0,), (1.0, 0.5)), sample_times=[1.0, 0.5])


# -- compiled vs reference --------------------------------------------------------------------

def random_controls(model, rng, count):
    q0, qf = np.asarray(model.task.start), np.asarray(model.task.target)
    moving = [i for i in range(model.n) if qf[i] != q0[i]]
    for _ in range(count):
        order = tuple(int(i) for i in rng.permutation(moving))
        starts = tuple(float(q0[j] + rng.uniform(0.0, 0.9) * (qf[j] - q0[j])) for j in order[:-1])
        switch = tuple(float(q0[i] + rng.uniform(0.3, 0.8) * (qf[i] - q0[i])) for i in range(model.n))
        yield PControl(order, starts, switch)


@pytest.mark.parametrize("name", sorted(MODEL_BUILDERS))
def test_compiled_matches_reference(built, name):
    compiled, dynamics = built(name)
    sim = Simulator(compiled)
    rng = np.random.default_rng(42)
    compared = 0
    count = 4 if compiled.model.n > 3 else 12  # the lambdified PUMA reference is slow
    for control in random_controls(compiled.model, rng, count):
        r = sim.run(control)
        ref = reference_simulate(dynamics, compiled.model, control)
        assert r.status is ref.status, control
        if r.status not in (SimulationStatus.SUCCESS, SimulationStatus.HOLDING_INFEASIBLE):
            continue
        compared += 1
        np.testing.assert_allclose(r.final, ref.final, atol=1e-8, err_msg=str(control))
        assert abs(r.T - ref.T) < 1e-8, control
        ev, ev_ref = event_map(r), event_map(ref)
        assert ev.keys() == ev_ref.keys()
        for key in ev:
            assert abs(ev[key].t - ev_ref[key].t) < 1e-8, (control, key)
        # the largest holding force is sampled at each simulator's own steps and events: a
        # smooth interior maximum differs by the sampling, not by the dynamics
        np.testing.assert_allclose(r.holding_max, ref.holding_max, rtol=1e-2, atol=1e-8)
        assert r.holding_within_bounds == ref.holding_within_bounds
        state = sim.final(control.order, control.start_values, control.switch_values)
        assert state.status is r.status and state.complete
        np.testing.assert_array_equal(state.F, r.final)
        assert state.T == r.T
        stops = {e.joint: e.t for e in r.events if e.kind == "stop"}
        np.testing.assert_array_equal(state.t_stop[list(stops)], list(stops.values()))
    assert compared >= count // 2


def test_fallback_without_library(built):
    compiled, _ = built("polar")
    no_lib = types.SimpleNamespace(model=compiled.model, library=None, functions=compiled.functions)
    control = PControl((0, 1), (1.011,), (1.151, 0.326))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        import dyngen.pcontrol.backend as module
        module._WARNED.clear()
        r = simulate(no_lib, control)
        simulate(no_lib, control)
    assert sum("reference" in str(w.message) for w in caught) == 1
    c = simulate(compiled, control)
    assert abs(r.T - c.T) < 1e-8
    np.testing.assert_allclose(r.final, c.final, atol=1e-8)
    assert abs(c.T - 2.121) < 1e-3  # Table 1 row 7 of the paper prints T = 2.121 s
