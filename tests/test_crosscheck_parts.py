"""The parts of dyngen.crosscheck on their own: the transcription (closed forms, order of
convergence, both code paths agree), the IPOPT statuses, the config validation and a task
with no motion."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from dyngen.crosscheck import CrosscheckConfig, NlpStatus, crosscheck
from dyngen.crosscheck.transcription import (
    TRANSCRIPTIONS,
    AbstractTranscription,
    Dynamics,
    MultipleShootingRK4,
    SegmentNodes,
)
from dyngen.errors import CrosscheckError
from dyngen.functions import build_functions
from dyngen.model import ActuatorBounds, ManipulatorModel, Task
from dyngen.simulate import PControl, SimulationResult, SimulationStatus


def _constant_force() -> Dynamics:
    """x = (q, qd), q'' = u / 2 (aux: q'' itself)."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    return Dynamics(ca.Function("f", [x, u], [ca.vertcat(x[1], u / 2), u / 2]))


def _pendulum() -> Dynamics:
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    return Dynamics(ca.Function("f", [x, u], [ca.vertcat(x[1], -ca.sin(x[0]) + u), ca.SX(0, 1)]))


@pytest.mark.parametrize("unroll", [True, False])
def test_rk4_is_exact_for_constant_acceleration(unroll):
    trans = MultipleShootingRK4(5, unroll=unroll)
    t, X, aux = trans.sample(_constant_force(), np.array([0.3, -1.0]), np.array([4.0]), 1.5)
    np.testing.assert_allclose(t, np.linspace(0, 1.5, 6), rtol=0, atol=1e-15)
    np.testing.assert_allclose(X[:, 0], 0.3 - t + t**2, rtol=0, atol=1e-13)
    np.testing.assert_allclose(X[:, 1], -1.0 + 2 * t, rtol=0, atol=1e-13)
    np.testing.assert_allclose(aux[:, 0], 2.0, rtol=0, atol=0)
    assert trans.describe() == "RK4, 5 substeps"


def test_unrolled_and_loop_paths_agree_symbolically_and_numerically():
    dyn = _pendulum()
    x0, u, h = np.array([1.0, 0.2]), np.array([0.1]), 0.7
    a = MultipleShootingRK4(3, unroll=True)
    b = MultipleShootingRK4(3, unroll=False)
    _, Xa, _ = a.sample(dyn, x0, u, h)
    _, Xb, _ = b.sample(dyn, x0, u, h)
    np.testing.assert_allclose(Xa, Xb, rtol=0, atol=1e-15)
    H = ca.MX.sym("H")
    seg = a.segment(dyn, ca.DM(x0), ca.DM(u), H)
    end = ca.Function("e", [H], [seg.end])(h)
    np.testing.assert_allclose(np.asarray(end).ravel(), Xa[-1], rtol=0, atol=1e-15)
    # the batched ends (the free NLP's path) equal the single segments
    ends = a.segments(dyn, ca.DM(np.column_stack([x0, x0 + 0.1])), ca.DM([[0.1, -0.2]]),
                      ca.DM([[h, 2 * h]])).end
    _, X2, _ = a.sample(dyn, x0 + 0.1, np.array([-0.2]), 2 * h)
    np.testing.assert_allclose(np.asarray(ca.evalf(ends)), np.column_stack([Xa[-1], X2[-1]]),
                               rtol=0, atol=1e-15)


def test_rk4_converges_with_order_four():
    """Pendulum over 2 s against scipy's DOP853 at 1e-13: the error falls by 2^4 per halving."""
    from scipy.integrate import solve_ivp

    x0 = np.array([1.2, 0.0])
    ref = solve_ivp(lambda t, x: [x[1], -math.sin(x[0])], (0, 2.0), x0, method="DOP853",
                    rtol=1e-13, atol=1e-13).y[:, -1]
    errors = []
    trans = MultipleShootingRK4(4)
    for _ in range(4):
        _, X, _ = trans.sample(_pendulum(), x0, np.array([0.0]), 2.0)
        errors.append(np.max(np.abs(X[-1] - ref)))
        trans = trans.refined()
    slopes = -np.diff(np.log2(errors))
    assert np.all(np.abs(slopes - MultipleShootingRK4.order) < 0.3), (errors, slopes)


def test_transcriptions_registry_and_contract():
    assert TRANSCRIPTIONS["multiple-shooting-rk4"] is MultipleShootingRK4
    assert MultipleShootingRK4(7).refined().substeps == 14
    with pytest.raises(ValueError, match="`substeps`"):
        MultipleShootingRK4(0)


def test_status_strings_are_ipopts():
    assert NlpStatus.from_ipopt("Solve_Succeeded") is NlpStatus.SOLVE_SUCCEEDED
    assert NlpStatus.from_ipopt("Maximum_CpuTime_Exceeded") is NlpStatus.MAXIMUM_CPUTIME_EXCEEDED
    assert str(NlpStatus.MAXIMUM_ITERATIONS_EXCEEDED) == "Maximum_Iterations_Exceeded"
    assert NlpStatus.from_ipopt("Something_New") is NlpStatus.UNKNOWN
    for s in NlpStatus:
        assert NlpStatus.from_ipopt(s.ipopt_name) is s


@pytest.mark.parametrize("field, value", [("substeps", 0), ("intervals", 1), ("tol", 0.0),
                                          ("tol", math.inf), ("max_iter", -5),
                                          ("transcription", "collocation")])
def test_config_rejects_bad_values(field, value):
    with pytest.raises(CrosscheckError, match=f"`{field}`"):
        CrosscheckConfig(**{field: value})


def _still_model():
    q = ca.SX.sym("q", 2)
    qd = ca.SX.sym("qd", 2)
    M = ca.diag(ca.vertcat(293.0, 197.0))
    functions = build_functions("still", q, qd, M, ca.SX.zeros(2, 1))
    model = ManipulatorModel(name="still", coordinates=("q1", "q2"), parameters={},
                             bounds=ActuatorBounds(upper=(600.0, 500.0), lower=(-600.0, -500.0)),
                             task=Task(start=(0.5, 0.25), target=(0.5, 0.25), tolerance=(0.01, 0.01)))
    return model, functions


def test_no_motion_gives_zero_without_solving():
    model, functions = _still_model()
    sim = SimulationResult(SimulationStatus.SUCCESS, SimulationStatus.SUCCESS.value, 0.0,
                           np.array([0.5, 0.25]), (), np.zeros(2), True, 0, 0, 0, None)
    rep = crosscheck(model, functions, PControl((), (), (0.5, 0.25)), sim)
    assert rep.T_shooting == 0.0 and rep.T_nlp_fixed == 0.0 and rep.T_free == 0.0
    assert rep.fixed.status is NlpStatus.NO_MOTION and rep.free.status is NlpStatus.NO_MOTION
    assert rep.rel_diff_fixed == 0.0 and rep.gap_free_percent == 0.0
    d = rep.to_dict()
    assert d["fixed"]["status"] == "No_Motion" and d["free"]["iterations"] == 0
    # without a P-control: the reason, and the free problem still says T = 0
    rep = crosscheck(model, functions, None, None)
    assert rep.fixed is None and rep.fixed_reason and rep.T_free == 0.0
    assert rep.gap_free_percent is None


def test_json_helper_converts_numpy_and_non_finite_values():
    import json
    from pathlib import Path

    from dyngen._json import jsonable

    doc = {1: np.float64(0.5), "a": np.array([[1, 2]]), "b": (np.int32(3), np.bool_(True)),
           "c": [math.nan, -math.inf], "p": Path("/x/y.png"), "s": NlpStatus.NO_MOTION}
    out = jsonable(doc)
    assert out == {"1": 0.5, "a": [[1, 2]], "b": [3, True], "c": [None, None], "p": "/x/y.png",
                   "s": "No_Motion"}
    assert jsonable(doc, path=lambda p: p.name)["p"] == "y.png"
    assert type(out["b"][1]) is bool and type(out["b"][0]) is int
    json.dumps(out, allow_nan=False)


# ------------------------------------------------------------------------------------------
# The transcription seam: a second transcription (trapezoidal collocation, with its own
# variables and defects) plugged into both problems without touching them.
# ------------------------------------------------------------------------------------------

class Trapezoid(AbstractTranscription):
    """Trapezoidal collocation: node states are NLP variables, the trapezoid rule the defects."""

    order = 2
    name = "trapezoidal collocation"

    def __init__(self, substeps: int) -> None:
        self.substeps = substeps

    def describe(self) -> str:
        return f"trapezoid, {self.substeps} steps"

    def refined(self) -> "Trapezoid":
        return Trapezoid(2 * self.substeps)

    def segment(self, dynamics, x_start, u, h):
        m = self.substeps
        Z = ca.MX.sym("Z", dynamics.nx, m)
        nodes = [x_start] + [Z[:, k] for k in range(m)]
        f = [dynamics.rhs(x, u) for x in nodes]
        defects = ca.vertcat(*(nodes[k + 1] - nodes[k] - h / m / 2 * (f[k][0] + f[k + 1][0])
                               for k in range(m)))
        aux = ca.horzcat(*(f[k][1] for k in range(m)))
        return SegmentNodes(Z[:, m - 1], Z, aux, ca.vec(Z), defects)

    def sample(self, dynamics, x_start, u, h):
        nx = dynamics.nx
        xn, xp, hh = ca.MX.sym("xn", nx), ca.MX.sym("xp", nx), ca.MX.sym("h")
        uu = ca.MX.sym("u", dynamics.nu)
        g = ca.Function("g", [xn, xp, uu, hh],
                        [xn - xp - hh / 2 * (dynamics.rhs(xp, uu)[0] + dynamics.rhs(xn, uu)[0])])
        step = ca.rootfinder("step", "newton", g)
        X = [np.asarray(x_start, float)]
        for _ in range(self.substeps):
            X.append(np.asarray(step(X[-1], X[-1], u, h / self.substeps)).ravel())
        A = np.array([np.asarray(dynamics.rhs(x, u)[1]).ravel() for x in X])
        return np.linspace(0.0, h, self.substeps + 1), np.array(X), A


T_SINGLE = 2.0 * math.sqrt(2.0 * 293.0 / 600.0)  # bang-bang with constant inertia, 0 -> 2


@pytest.mark.ipopt
def test_a_collocation_transcription_plugs_into_both_problems(monkeypatch):
    """The trapezoid rule is exact for constant accelerations: both NLPs give the closed form."""
    from dyngen.crosscheck import solve_fixed_structure, solve_free, structure_from_events
    from dyngen.crosscheck.transcription import TRANSCRIPTIONS
    from dyngen.simulate import Event

    monkeypatch.setitem(TRANSCRIPTIONS, "trapezoid", Trapezoid)
    q = ca.SX.sym("q", 1)
    qd = ca.SX.sym("qd", 1)
    functions = build_functions("single", q, qd, ca.SX(293.0), ca.vertcat(0 * qd[0]))
    model = ManipulatorModel(name="single", coordinates=("q1",), parameters={},
                             bounds=ActuatorBounds(upper=(600.0,), lower=(-600.0,)),
                             task=Task(start=(0.0,), target=(2.0,), tolerance=(0.01,)))
    config = CrosscheckConfig(transcription="trapezoid", substeps=4, intervals=20,
                              free_refine=False)
    events = (Event(0, "start", 0.0, np.zeros(1), np.zeros(1)),
              Event(0, "switch", 1.1, np.array([1.2]), np.array([2.2])),  # a rough guess
              Event(0, "stop", 2.0, np.array([2.0]), np.zeros(1)))
    fixed = solve_fixed_structure(model, functions, structure_from_events(model, events, (0,)),
                                  config=config)
    assert fixed.success, fixed.message
    assert fixed.T == pytest.approx(T_SINGLE, rel=1e-8)
    assert fixed.event_values[0] == (0, "switch", pytest.approx(1.0, rel=1e-8))
    assert fixed.discretization.startswith("trapezoid, 8 steps per phase")
    assert fixed.discretization_error < 1e-9
    assert fixed.trajectory.q[-1] == pytest.approx([2.0], abs=1e-8)
    free = solve_free(model, functions, config=config)
    assert free.success, free.message
    assert free.T == pytest.approx(T_SINGLE, rel=1e-6)
    assert free.discretization.startswith("trapezoidal collocation, 20 piecewise-constant")
