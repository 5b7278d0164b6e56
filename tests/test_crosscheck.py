"""Tests of the cross-check by direct optimization (dyngen.crosscheck).

The P-control motions used as input are simulated here with scipy (DOP853 with located
events), independently of the compiled simulator.
"""
from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dyngen.crosscheck import (
    HELD,
    REGIME_I,
    REGIME_II,
    CrosscheckConfig,
    CrosscheckReport,
    NlpResult,
    NlpStatus,
    control_switches,
    crosscheck,
    solve_fixed_structure,
    solve_free,
    structure_from_events,
)
from dyngen.functions import build_functions
from dyngen.model import ActuatorBounds, ManipulatorModel, PositionLimits, Task
from dyngen.report import plot_crosscheck
from dyngen.simulate import Event, PControl, SimulationResult, SimulationStatus, Trajectory

T_SINGLE = 2.0 * math.sqrt(2.0 * 293.0 / 600.0)  # 1.97653 s, bang-bang with constant inertia
ROW7 = PControl(order=(0, 1), start_values=(1.011,), switch_values=(1.151, 0.326))


# ---------------------------------------------------------------------------------------
# Models and a reference P-control simulation
# ---------------------------------------------------------------------------------------

def polar_model(limits: PositionLimits | None = None):
    q = ca.SX.sym("q", 2)
    qd = ca.SX.sym("qd", 2)
    M = ca.SX.zeros(2, 2)
    M[0, 0] = 193 + 97 * q[1] ** 2 + 100 * (q[1] + 1) ** 2
    M[1, 1] = 197
    c = 97 * q[1] + 100 * (q[1] + 1)
    N = ca.vertcat(2 * c * qd[1] * qd[0], -c * qd[0] ** 2)
    functions = build_functions("polar", q, qd, M, N)
    model = ManipulatorModel(
        name="polar", coordinates=("q1", "q2"), parameters={},
        bounds=ActuatorBounds(upper=(600.0, 500.0), lower=(-600.0, -500.0)),
        task=Task(start=(0.0, 0.0), target=(2.0, 1.0), tolerance=(0.01, 0.01)),
        limits=limits)
    return model, functions


def single_model():
    q = ca.SX.sym("q", 1)
    qd = ca.SX.sym("qd", 1)
    M = ca.SX(293.0)
    N = ca.vertcat(0 * qd[0])
    functions = build_functions("single", q, qd, M, N)
    model = ManipulatorModel(
        name="single", coordinates=("q1",), parameters={},
        bounds=ActuatorBounds(upper=(600.0,), lower=(-600.0,)),
        task=Task(start=(0.0,), target=(2.0,), tolerance=(0.01,)))
    return model, functions


def simulate_pcontrol(model, functions, pc: PControl, t_max: float = 50.0) -> SimulationResult:
    """P-control simulation (DESIGN.md section 2) with scipy; events located by DOP853."""
    n = model.n
    s = model.task.signs
    up = np.asarray(model.bounds.upper, float)
    lo = np.asarray(model.bounds.lower, float)
    mode = [HELD] * n
    mode[pc.order[0]] = REGIME_I
    started = {pc.order[0]}
    x = np.concatenate([model.task.start, np.zeros(n)]).astype(float)
    t = 0.0
    events: list[Event] = []
    pieces = []

    def start(j: int) -> None:
        mode[j] = REGIME_I
        started.add(j)
        events.append(Event(j, "start", t, x[:n].copy(), x[n:].copy()))

    while any(m != HELD for m in mode):
        # held_dynamics contract: moving[i] = sign_i for a moving joint, 0 for a held one
        mv = np.array([0.0 if m == HELD else float(s[i]) for i, m in enumerate(mode)])
        R = np.zeros(n)
        for i in range(n):
            if mode[i] == REGIME_I:
                R[i] = up[i] if s[i] > 0 else lo[i]
            elif mode[i] == REGIME_II:
                R[i] = lo[i] if s[i] > 0 else up[i]

        def rhs(_t, xx, R=R, mv=mv):
            qdd = np.asarray(functions.held_dynamics(xx[:n], xx[n:], R, mv)[0]).ravel()
            return np.concatenate([xx[n:] * mv**2, qdd])

        fns, info = [], []
        for i in range(n):
            if mode[i] == REGIME_I:
                fns.append(lambda _t, xx, i=i: s[i] * (xx[i] - pc.switch_values[i]))
                info.append((i, "switch"))
            elif mode[i] == REGIME_II:
                fns.append(lambda _t, xx, i=i: s[i] * xx[n + i])
                info.append((i, "stop"))
        for k in range(len(pc.order) - 1):
            a, b = pc.order[k], pc.order[k + 1]
            if mode[a] != HELD and b not in started:
                fns.append(lambda _t, xx, a=a, k=k: s[a] * (xx[a] - pc.start_values[k]))
                info.append((b, "start"))
        for fn, (_, kind) in zip(fns, info):
            fn.terminal = True
            fn.direction = -1 if kind == "stop" else 1
        sol = solve_ivp(rhs, (t, t_max), x, method="DOP853", rtol=1e-12, atol=1e-12,
                        events=fns)
        Rf = np.array([np.asarray(functions.held_dynamics(xx[:n], xx[n:], R, mv)[1]).ravel()
                       for xx in sol.y.T])
        pieces.append((sol.t, sol.y.T, Rf))
        hits = [(te[0], j) for j, te in enumerate(sol.t_events) if len(te)]
        assert hits, "the reference simulation found no event"
        t, j = min(hits)
        x = sol.y_events[j][0].copy()
        joint, kind = info[j]
        if kind == "start":
            start(joint)
        elif kind == "switch":
            mode[joint] = REGIME_II
            events.append(Event(joint, kind, t, x[:n].copy(), x[n:].copy()))
        else:
            x[n + joint] = 0.0
            mode[joint] = HELD
            events.append(Event(joint, kind, t, x[:n].copy(), x[n:].copy()))
            for k in range(len(pc.order) - 1):  # a start at the stop
                if pc.order[k] == joint and pc.order[k + 1] not in started:
                    start(pc.order[k + 1])
    tt = np.concatenate([p[0] for p in pieces])
    X = np.vstack([p[1] for p in pieces])
    RR = np.vstack([p[2] for p in pieces])
    final = np.array([next((e.q[i] for e in events if e.joint == i and e.kind == "stop"),
                           x[i]) for i in range(n)])
    return SimulationResult(SimulationStatus.SUCCESS, SimulationStatus.SUCCESS.value, t, final,
                            tuple(events), np.zeros(n), True, 0, 0, 0,
                            Trajectory(tt, X[:, :n], X[:, n:], RR))


@pytest.fixture(scope="module")
def polar():
    return polar_model()


@pytest.fixture(scope="module")
def row7(polar):
    model, functions = polar
    return simulate_pcontrol(model, functions, ROW7)


@pytest.fixture(scope="module")
def polar_report(polar, row7):
    model, functions = polar
    return crosscheck(model, functions, ROW7, row7)


@pytest.fixture(scope="module")
def single():
    return single_model()


# ---------------------------------------------------------------------------------------
# Structure (fast)
# ---------------------------------------------------------------------------------------

def test_reference_simulation_row7(row7):
    assert row7.T == pytest.approx(2.121, abs=2e-3)
    assert row7.final == pytest.approx([2.002, 0.998], abs=1.5e-2)


def test_structure_from_row7_events(polar, row7):
    model, _ = polar
    st = structure_from_events(model, row7.events, ROW7.order)
    assert st.initial_modes == (REGIME_I, HELD)
    assert st.sequence == ((1, "start"), (0, "switch"), (1, "switch"), (1, "stop"), (0, "stop"))
    modes = [p.modes for p in st.phases]
    assert modes == [(REGIME_I, HELD), (REGIME_I, REGIME_I), (REGIME_II, REGIME_I),
                     (REGIME_II, REGIME_II), (REGIME_II, HELD)]
    assert sum(p.duration_guess for p in st.phases) == pytest.approx(row7.T)
    # forces of regime I / II follow the signs of the task
    assert st.phases[2].forces(model).tolist() == [-600.0, 500.0]
    # exchanges: the two stops may swap, a joint's own events and two starts may not
    assert st.swapped(3).sequence[-2:] == ((0, "stop"), (1, "stop"))
    assert st.swapped(2) is None  # switch and stop of joint 2
    assert st.zero_phases() == []


def test_start_at_stop_forces_zero_phases(polar):
    model, _ = polar
    z = np.zeros(2)
    events = (Event(0, "switch", 1.0, z, z), Event(1, "start", 2.0, z, z),
              Event(0, "stop", 2.0, z, z), Event(1, "switch", 2.5, z, z),
              Event(1, "stop", 3.0, z, z))
    st = structure_from_events(model, events, (0, 1))
    # simultaneous stop and start: the stop comes first, the start is "at the stop"
    assert st.sequence[1:3] == ((0, "stop"), (1, "start"))
    assert st.zero_phases() == [2]


# ---------------------------------------------------------------------------------------
# Single joint with constant inertia: closed form
# ---------------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.ipopt
def test_single_joint_closed_form(single):
    model, functions = single
    pc = PControl(order=(0,), start_values=(), switch_values=(1.2,))  # not the optimum
    sim = simulate_pcontrol(model, functions, pc)
    report = crosscheck(model, functions, pc, sim)
    assert report.fixed.success and report.free.success
    assert report.T_nlp_fixed == pytest.approx(T_SINGLE, rel=1e-6)
    # bang-bang switching at T/2 lies on the grid (N even) and RK4 is exact for constant
    # accelerations, so the free NLP is exact up to the IPOPT tolerance
    assert report.T_free == pytest.approx(T_SINGLE, rel=1e-6)
    assert report.fixed.event_values[0] == (0, "switch", pytest.approx(1.0, rel=1e-6))
    sw = report.control_switches[0]
    assert sw.sign_changes == 1 and sw.bang_bang
    assert sw.switch_times[0] == pytest.approx(T_SINGLE / 2, rel=1e-3)
    # fixed switching value: the NLP is the simulation
    fixed = solve_fixed_structure(model, functions,
                                  structure_from_events(model, sim.events, pc.order),
                                  start_values=(), switch_values=pc.switch_values)
    assert fixed.T == pytest.approx(sim.T, rel=1e-6)


@pytest.mark.slow
@pytest.mark.ipopt
def test_polar_joint_1_alone_with_joint_2_held():
    """Zero travel of joint 2: it is held at q2 = 0 (I = 293), DESIGN.md check value."""
    import dataclasses
    model, functions = polar_model()
    model = dataclasses.replace(model, task=Task(start=(0.0, 0.0), target=(2.0, 0.0),
                                                 tolerance=(0.01, 0.01)))
    pc = PControl(order=(0,), start_values=(), switch_values=(1.1, 0.0))
    sim = simulate_pcontrol(model, functions, pc)
    st = structure_from_events(model, sim.events, pc.order)
    assert st.initial_modes == (REGIME_I, HELD)
    cfg = CrosscheckConfig(free=False)
    report = crosscheck(model, functions, pc, sim, config=cfg)
    assert report.T_nlp_fixed == pytest.approx(T_SINGLE, rel=1e-6)
    assert np.all(report.fixed.trajectory.q[:, 1] == 0.0)
    assert report.free is None and report.to_dict()["T_free"] is None


@pytest.mark.slow
@pytest.mark.ipopt
def test_no_pcontrol_free_problem_still_solved(single, tmp_path):
    model, functions = single
    report = crosscheck(model, functions, None, None)
    assert report.fixed is None and report.fixed_reason
    assert report.free.success
    assert report.T_free == pytest.approx(T_SINGLE, rel=1e-6)
    d = json.loads(report.to_json())
    assert d["T_shooting"] is None and d["T_nlp_fixed"] is None
    assert d["T_free"] == pytest.approx(T_SINGLE, rel=1e-6)
    assert d["reason"] == report.fixed_reason
    assert d["fixed"] is None
    assert {"status", "iterations", "solve_time"} <= set(d["free"])
    path = tmp_path / "single.png"
    plot_crosscheck(report, None, str(path))
    assert path.stat().st_size > 0


# ---------------------------------------------------------------------------------------
# polar
# ---------------------------------------------------------------------------------------

def _at_rest_at_target(model, traj, tol=1e-8):
    assert traj.q[-1] == pytest.approx(np.asarray(model.task.target), abs=tol)
    assert traj.qdot[-1] == pytest.approx(np.zeros(model.n), abs=tol)


@pytest.mark.slow
@pytest.mark.ipopt
def test_polar_fixed_structure_from_row7(polar, polar_report):
    model, _ = polar
    r = polar_report
    assert r.fixed.success, r.fixed.message
    assert r.fixed.status is NlpStatus.SOLVE_SUCCEEDED
    assert r.T_nlp_fixed <= 2.121 + 1e-6
    assert r.T_nlp_fixed <= r.T_shooting
    assert r.fixed.discretization_error < 1e-7 * r.T_nlp_fixed
    assert r.fixed.max_constraint_violation < 1e-8
    _at_rest_at_target(model, r.fixed.trajectory)
    assert np.all(r.fixed.phase_durations >= 0.0)
    # holding forces inside the bounds, forces inside the bounds everywhere
    R = r.fixed.trajectory.R
    assert np.all(R <= np.asarray(model.bounds.upper) + 1e-9)
    assert np.all(R >= np.asarray(model.bounds.lower) - 1e-9)
    # with the start value fixed (shooting equation F(q^s) = q^f): a restriction of the
    # free-start problem, so not faster
    assert r.fixed_start.success, r.fixed_start.message
    assert r.fixed_start.T >= r.T_nlp_fixed - 1e-9
    assert r.fixed_start.event_values[0] == (1, "start", pytest.approx(1.011, abs=1e-9))
    _at_rest_at_target(model, r.fixed_start.trajectory)


@pytest.mark.slow
@pytest.mark.ipopt
def test_polar_fixed_values_reproduce_simulation(polar, row7):
    model, functions = polar
    st = structure_from_events(model, row7.events, ROW7.order)
    res = solve_fixed_structure(model, functions, st, start_values=ROW7.start_values,
                                switch_values=ROW7.switch_values)
    assert res.success, res.message
    assert res.T == pytest.approx(row7.T, rel=1e-6)
    assert res.trajectory.q[-1] == pytest.approx(row7.final, abs=1e-6)


@pytest.mark.slow
@pytest.mark.ipopt
def test_polar_free_time_optimal(polar, polar_report):
    model, _ = polar
    r = polar_report
    assert r.free.success, r.free.message
    assert r.T_free <= r.T_nlp_fixed + 1e-6
    assert r.gap_free_percent > 0
    tr = r.free.trajectory
    _at_rest_at_target(model, tr)
    assert np.all(r.free.controls <= np.asarray(model.bounds.upper) + 1e-9)
    assert np.all(r.free.controls >= np.asarray(model.bounds.lower) - 1e-9)
    assert r.free.discretization_error < 1e-3 * r.T_free
    assert len(r.control_switches) == 2
    assert all(c.bang_bang for c in r.control_switches)
    d = json.loads(r.to_json())
    assert d["T_shooting"] == pytest.approx(r.T_shooting)
    assert d["T_nlp_fixed"] == pytest.approx(r.T_nlp_fixed)
    assert d["T_free"] == pytest.approx(r.T_free)
    for key in ("fixed", "free"):
        assert d[key]["status"] == "Solve_Succeeded"
        assert d[key]["iterations"] > 0 and d[key]["solve_time"] > 0
    assert "reason" not in d


@pytest.mark.slow
@pytest.mark.ipopt
def test_polar_position_limits(polar_report):
    model, functions = polar_model(PositionLimits(lower=(-np.inf, 0.0), upper=(np.inf, np.inf)))
    guess = polar_report.fixed.trajectory
    res = solve_free(model, functions, guess=guess, config=CrosscheckConfig(free_refine=False))
    assert res.success, res.message
    assert np.min(res.trajectory.q[:, 1]) >= -1e-9  # the free optimum goes to q2 < 0 otherwise
    assert np.min(polar_report.free.trajectory.q[:, 1]) < -0.1
    # inside q2 >= 0 the free optimum is the P0-control: joint 2 held at 0 (an interior
    # arc of R2), then bang-bang; T agrees with the fixed-structure NLP to the free NLP's
    # discretization error (about 5e-6 s with N = 200)
    assert polar_report.T_free < res.T
    assert res.T == pytest.approx(polar_report.T_nlp_fixed, rel=1e-5)
    sw = control_switches(model, res)
    assert sw[0].sign_changes == 1 and sw[0].bang_bang
    assert not sw[1].bang_bang and sw[1].interior_arcs[0][0] == 0.0


@pytest.mark.slow
@pytest.mark.ipopt
def test_failed_solve_is_a_status(polar, row7):
    model, functions = polar
    cfg = CrosscheckConfig(max_iter=1, refine=False, free_refine=False, max_swaps=0)
    report = crosscheck(model, functions, ROW7, row7, config=cfg)
    for res in (report.fixed, report.free):
        assert not res.success
        assert res.T is None and res.trajectory is None
        assert res.status is NlpStatus.MAXIMUM_ITERATIONS_EXCEEDED
        assert "Maximum_Iterations_Exceeded" in res.message
    assert report.T_nlp_fixed is None and report.T_free is None
    assert report.rel_diff_fixed is None and report.gap_free_percent is None
    d = json.loads(report.to_json())
    assert d["T_nlp_fixed"] is None and d["T_free"] is None
    assert d["fixed"]["status"] == "Maximum_Iterations_Exceeded"
    assert d["fixed"]["success"] is False


@pytest.mark.slow
@pytest.mark.ipopt
def test_plot(polar_report, row7, tmp_path):
    path = tmp_path / "crosscheck.png"
    plot_crosscheck(polar_report, row7.trajectory, str(path),
                    units=[("rad", "rad/s", "N m"), ("m", "m/s", "N")])
    assert path.stat().st_size > 10_000


def test_control_switches_of_failed_result_is_empty(polar):
    model, _ = polar
    res = NlpResult("free", None, NlpStatus.MAXIMUM_ITERATIONS_EXCEEDED, False, 1, 0.0, "x")
    assert control_switches(model, res) == ()
    assert isinstance(CrosscheckReport, type)


@pytest.mark.slow
@pytest.mark.ipopt
def test_negative_direction_follows_the_held_dynamics_contract():
    """Joint 2 moves down (sign -1): held_dynamics gets moving = sign_i, so a wrong mask
    (moving instead of moving**2) would flip its acceleration. The NLP with every value
    fixed is the simulation and must reproduce the scipy reference."""
    import dataclasses
    model, functions = polar_model()
    model = dataclasses.replace(model, task=Task(start=(0.0, 0.5), target=(2.0, -0.5),
                                                 tolerance=(0.01, 0.01)))
    assert tuple(model.task.signs) == (1, -1)
    pc = PControl(order=(0, 1), start_values=(0.3,), switch_values=(1.1, 0.0))
    sim = simulate_pcontrol(model, functions, pc)
    st = structure_from_events(model, sim.events, pc.order)
    res = solve_fixed_structure(model, functions, st, start_values=pc.start_values,
                                switch_values=pc.switch_values)
    assert res.success, res.message
    assert res.T == pytest.approx(sim.T, rel=1e-6)
    assert res.trajectory.q[-1] == pytest.approx(sim.final, abs=1e-6)
    assert np.all(res.trajectory.qdot[:, 1] <= 1e-12)  # eq. (4) for sign -1
