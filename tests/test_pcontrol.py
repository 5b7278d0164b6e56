"""The P-control's semantics and pure event helpers (dyngen.pcontrol), without integrating."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dyngen.errors import SimulationError
from dyngen.model import ActuatorBounds, ManipulatorModel, PositionLimits, Task
from dyngen.pcontrol import (ControlNames, EventKind, Mode, PControl, moving_argument, moving_joints,
                             orders, relay_force, relay_forces, signs, validate_control)
from dyngen.pcontrol.events import (Candidate, candidates, earliest_event, find_active_events,
                                    locate_event, start_due)


def _model(start=(0.0, 1.0, 0.5), target=(2.0, 0.0, 0.5), limits=None):
    n = len(start)
    return ManipulatorModel(name="m", coordinates=tuple(f"q{i + 1}" for i in range(n)), parameters={},
                            bounds=ActuatorBounds(upper=(600.0,) * n, lower=(-300.0,) * n),
                            task=Task(start=start, target=target, tolerance=(0.01,) * n), limits=limits)


def test_signs_moving_joints_and_orders():
    m = _model()
    np.testing.assert_array_equal(signs(m), [1.0, -1.0, 0.0])
    assert moving_joints(m) == (0, 1)
    assert list(orders(m)) == [(0, 1), (1, 0)]


@pytest.mark.parametrize("mode, sign, force", [
    (Mode.REGIME_I, 1.0, 600.0), (Mode.REGIME_II, 1.0, -300.0),
    (Mode.REGIME_I, -1.0, -300.0), (Mode.REGIME_II, -1.0, 600.0),
    (Mode.WAITING, 1.0, 0.0), (Mode.STOPPED, -1.0, 0.0),
])
def test_relay_force_asymmetric_bounds(mode, sign, force):
    """Regime I pushes with the bound in the direction of motion, regime II the opposite."""
    assert relay_force(mode, sign, 600.0, -300.0) == force
    np.testing.assert_array_equal(relay_forces([mode], np.array([sign]), [600.0], [-300.0]), [force])


def test_moving_argument_is_sign_or_zero():
    modes = [Mode.REGIME_I, Mode.REGIME_II, Mode.STOPPED, Mode.WAITING]
    np.testing.assert_array_equal(moving_argument(modes, np.array([1.0, -1.0, 1.0, -1.0])),
                                  [1.0, -1.0, 0.0, 0.0])


@pytest.mark.parametrize("control, fragment", [
    (PControl((0, 0), (1.0,), (1.0, 0.5, 0.5)), "`order` (0, 0) must be a permutation of the moving joints (0, 1)"),
    (PControl((0, 2), (1.0,), (1.0, 0.5, 0.5)), "permutation"),
    (PControl((0, 1), (), (1.0, 0.5, 0.5)), "`start_values` has 0 values, expected 1"),
    (PControl((0, 1), (1.0,), (1.0, 0.5)), "`switch_values` has 2 values, expected 3"),
    (PControl((0, 1), (math.nan,), (1.0, 0.5, 0.5)), "`start_values[0]` = nan is not finite (joint 0)"),
    (PControl((0, 1), (1.0,), (1.0, 1.5, 0.5)), "`switch_values[1]` = 1.5 must lie in the travel [0.0, 1.0] (joint 1)"),
    (PControl((1, 0), (-0.1,), (1.0, 0.5, 0.5)), "`start_values[0]` = -0.1 must lie in the travel"),
])
def test_validator_api_messages(control, fragment):
    with pytest.raises(SimulationError) as info:
        validate_control(_model(), control)
    assert fragment in str(info.value)


def test_validator_cli_names_and_numbering():
    names = ControlNames(order="--order", start_values="--start", switch_values="--switch", base=1)
    with pytest.raises(ValueError, match=r"--switch: value 2.5 of joint 1 must lie in the travel \[0.0, 2.0\]"):
        validate_control(_model(), PControl((0, 1), (1.0,), (2.5, 0.5, 0.5)), names=names, error=ValueError)
    with pytest.raises(ValueError, match=r"--order \(1, 1\): must be a permutation of the moving joints \(1, 2\)"):
        validate_control(_model(), PControl((0, 0), (1.0,), (1.0, 0.5, 0.5)), names=names, error=ValueError)
    # the zero-travel joint's switch value is ignored; a valid control passes
    validate_control(_model(), PControl((1, 0), (0.5,), (1.0, 0.5, 99.0)), names=names)


def test_candidates_follow_the_modes():
    m = _model(limits=PositionLimits(lower=(-1.0, -1.0, -1.0), upper=(3.0, 3.0, 3.0)))
    s = signs(m)
    c = PControl((0, 1), (1.2,), (1.0, 0.5, 0.5))
    kinds = lambda evs: sorted((e.joint, e.kind.name) for e in evs)  # noqa: E731
    evs = candidates(c, 1, [Mode.REGIME_I, Mode.WAITING, Mode.STOPPED], s, m.task.target, m.limits)
    assert kinds(evs) == [(0, "LIMIT"), (0, "LIMIT"), (0, "STALL"), (0, "SWITCH"), (1, "START")]
    evs = candidates(c, 2, [Mode.REGIME_II, Mode.REGIME_I, Mode.STOPPED], s, m.task.target)
    assert kinds(evs) == [(0, "STOP"), (1, "STALL"), (1, "SWITCH")]
    # a start value equal to q^f of the previous joint means "start at its stop": no trigger
    at_stop = PControl((0, 1), (2.0,), (1.0, 0.5, 0.5))
    evs = candidates(at_stop, 1, [Mode.REGIME_II, Mode.WAITING, Mode.STOPPED], s, m.task.target)
    assert kinds(evs) == [(0, "STOP")]
    y = np.array([1.9, 1.0, 0.5, 0.1, 0.0, 0.0])
    assert not start_due(at_stop, 1, [Mode.REGIME_II, Mode.WAITING, Mode.STOPPED], s, m.task.target, y)
    assert start_due(at_stop, 1, [Mode.STOPPED, Mode.WAITING, Mode.STOPPED], s, m.task.target, y)


def test_switch_event_value_and_direction():
    """A switch of a joint moving down (sign -1) happens when q falls to q^s."""
    e = Candidate(1, EventKind.SWITCH, 1, -1.0, 0.5)  # -(q - 0.5) >= 0
    y_old, y_new = np.array([0.0, 0.7, 0.0, -1.0]), np.array([0.0, 0.4, 0.0, -1.0])
    assert find_active_events([e], y_old, y_new) == [0]
    assert find_active_events([e], y_new, y_old) == []
    limit = Candidate(0, EventKind.LIMIT, 0, 1.0, -1.0)  # violated only strictly above 1
    assert not limit.happened(limit.value(np.array([1.0, 0, 0, 0])))


def test_locate_and_earliest_event_on_an_interpolant():
    """q(t) = t^2 - t/2 (a joint that first moves back), qdot = 2t - 1/2: the switch at
    q = 1 is at t = (1/2 + sqrt(1/4 + 4)) / 2, found by brentq to 1e-14."""
    sol = lambda t: np.array([t * t - 0.5 * t, 2 * t - 0.5])  # noqa: E731
    switch = Candidate(0, EventKind.SWITCH, 0, 1.0, -1.0)
    t_switch = (0.5 + math.sqrt(0.25 + 4.0)) / 2
    assert abs(locate_event(switch, sol, 0.5, 2.0) - t_switch) < 1e-14
    stop = Candidate(0, EventKind.STOP, 1, -1.0, 0.0)  # -qdot >= 0: the velocity is negative at t = 0
    assert locate_event(stop, sol, 0.0, 2.0) == 0.0  # already happened at the left end
    # the stop of a joint that moves up then down: q(t) = t - t^2, stop at t = 1/2
    sol2 = lambda t: np.array([t - t * t, 1 - 2 * t])  # noqa: E731
    stop2 = Candidate(0, EventKind.STOP, 1, -1.0, 0.0)
    start = Candidate(1, EventKind.START, 0, 1.0, -0.2)  # q = 0.2 at t = (1 - sqrt(0.2)) / 2
    best = earliest_event([start, stop2], sol2, 0.0, 1.0)
    assert best is not None and best[0] == 0 and abs(best[1] - (1 - math.sqrt(0.2)) / 2) < 1e-14
    # a start value the joint never reaches before its stop (q peaks at 1/4) is not found,
    # although q at the step end (0) says nothing
    late = Candidate(1, EventKind.START, 0, 1.0, -0.3)
    best = earliest_event([late, stop2], sol2, 0.0, 1.0)
    assert best[0] == 1 and abs(best[1] - 0.5) < 1e-14
    # a start passed before the stop, where q has fallen back below it at the step end
    passed = Candidate(1, EventKind.START, 0, 1.0, -0.1)
    best = earliest_event([passed, stop2], sol2, 0.0, 0.95)
    assert best[0] == 0 and abs(best[1] - (1 - math.sqrt(0.6)) / 2) < 1e-14
