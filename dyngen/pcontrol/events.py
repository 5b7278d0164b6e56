"""Pure event helpers of the P-control (after scipy's ``ivp.py``), testable without integrating.

An event is a :class:`Candidate`: it "has happened" at state y when
``scale * y[component] + offset >= 0`` (> 0 for a position limit, which is violated only
strictly outside). :func:`candidates` lists the events armed in the current modes (the
table the C driver's ``collect_candidates`` implements for the compiled simulator);
:func:`find_active_events` finds those that happened over a step; :func:`locate_event`
finds the earliest time of one on the step's interpolant (brentq, as scipy's
``solve_event_equation``) and :func:`earliest_event` the first of several.
The state is y = (q, qdot), shape (2n,).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .types import EventKind, Mode, PControl

#: brentq tolerances on an interpolant (as scipy's solve_event_equation)
EVENT_XTOL = 1e-15
EVENT_RTOL = 4 * np.finfo(float).eps


@dataclass(frozen=True)
class Candidate:
    """An armed event: ``kind`` of ``joint`` happens when ``scale * y[component] + offset``
    reaches 0 from below."""

    joint: int
    kind: EventKind
    component: int
    scale: float
    offset: float

    def value(self, y: np.ndarray) -> float:
        return self.scale * y[self.component] + self.offset

    def happened(self, value: float) -> bool:
        return value > 0.0 if self.kind is EventKind.LIMIT else value >= 0.0

    @property
    def on_velocity(self) -> bool:
        return self.kind in (EventKind.STOP, EventKind.STALL)


def start_at_stop(control: PControl, k: int, target: Sequence[float]) -> bool:
    """Start value k (the trigger of joint order[k+1]) equals q^f of joint order[k]: the
    next joint starts when that joint stops (Table 1 row 3), not at a coordinate value."""
    return control.start_values[k] == target[control.order[k]]


def start_due(control: PControl, k_next: int, modes: Sequence[int], sign: np.ndarray,
              target: Sequence[float], y: np.ndarray) -> bool:
    """Whether joint order[k_next] starts at state y: the first joint at t = 0, the others
    when the previous joint reaches its start value or stops."""
    if k_next >= len(control.order):
        return False
    if k_next == 0:
        return True
    p = control.order[k_next - 1]
    if modes[p] == Mode.STOPPED:
        return True
    v = control.start_values[k_next - 1]
    return not start_at_stop(control, k_next - 1, target) and sign[p] * (y[p] - v) >= 0.0


def candidates(control: PControl, k_next: int, modes: Sequence[int], sign: np.ndarray,
               target: Sequence[float], limits=None) -> list[Candidate]:
    """The events armed in the current modes: the next start (if triggered by a coordinate),
    switch and stall in regime I, stop in regime II, and the limits of moving joints."""
    n = len(sign)
    out: list[Candidate] = []
    if 0 < k_next < len(control.order):
        p = control.order[k_next - 1]
        if Mode(modes[p]).moving and not start_at_stop(control, k_next - 1, target):
            v = control.start_values[k_next - 1]
            out.append(Candidate(control.order[k_next], EventKind.START, p, sign[p], -sign[p] * v))
    for i in range(n):
        m = modes[i]
        if m == Mode.REGIME_I:
            v = control.switch_values[i]
            out.append(Candidate(i, EventKind.SWITCH, i, sign[i], -sign[i] * v))
            out.append(Candidate(i, EventKind.STALL, n + i, -sign[i], 0.0))
        elif m == Mode.REGIME_II:
            out.append(Candidate(i, EventKind.STOP, n + i, -sign[i], 0.0))
        if Mode(m).moving and limits is not None:
            out.append(Candidate(i, EventKind.LIMIT, i, -1.0, float(limits.lower[i])))
            out.append(Candidate(i, EventKind.LIMIT, i, 1.0, -float(limits.upper[i])))
    return out


def find_active_events(events: Sequence[Candidate], y_old: np.ndarray, y_new: np.ndarray) -> list[int]:
    """Indices of the events that had not happened at y_old and have at y_new (the sign
    changes of scipy's ``find_active_events`` with direction +1)."""
    return [k for k, e in enumerate(events)
            if not e.happened(e.value(y_old)) and e.happened(e.value(y_new))]


def locate_event(event: Candidate, sol: Callable[[float], np.ndarray], t_old: float, t_new: float) -> float:
    """The earliest t in (t_old, t_new] at which ``event`` has happened on the interpolant
    ``sol`` (t -> y), given it had not at t_old and has at t_new; brentq as scipy's
    ``solve_event_equation``. Returns t_old if it has already happened there."""
    from scipy.optimize import brentq

    g = lambda t: event.value(sol(t))  # noqa: E731
    if event.happened(g(t_old)):
        return t_old
    return brentq(g, t_old, t_new, xtol=EVENT_XTOL, rtol=EVENT_RTOL)


def earliest_event(events: Sequence[Candidate], sol: Callable[[float], np.ndarray], t_old: float,
                   t_new: float) -> tuple[int, float] | None:
    """(index, time) of the first event of ``events`` on ``sol`` over (t_old, t_new], or None.

    Velocity events (stop, stall) are located first; a coordinate event of a joint counts
    only up to that joint's velocity event, since past it the free interpolant runs backwards
    (a start value passed just before the previous joint's stop is found this way, where the
    sign test at the step end sees none)."""
    y_old, y_new = sol(t_old), sol(t_new)
    n = len(y_old) // 2
    t_vel = np.full(n, t_new)
    best: tuple[int, float] | None = None
    for velocity_pass in (True, False):
        for k, e in enumerate(events):
            if e.on_velocity != velocity_pass:
                continue
            t_end = t_new if velocity_pass else float(t_vel[e.component])
            y_end = y_new if t_end == t_new else sol(t_end)
            if e.happened(e.value(y_old)) or not e.happened(e.value(y_end)):
                continue
            t = locate_event(e, sol, t_old, t_end)
            if velocity_pass:
                t_vel[e.component - n] = min(t_vel[e.component - n], t)
            if best is None or t < best[1]:
                best = (k, t)
    return best
