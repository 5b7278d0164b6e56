"""The switching structure of a P-control: the phases its events cut the motion into.

The ordered events (start / switch / stop) of a P-control cut the motion into phases; in
every phase each joint has a mode: held (waiting before its start, or stopped), regime I
(R_i = upper if sign_i > 0 else lower) or regime II (the opposite bound). Among
simultaneous events stops come first, then switches, then starts (docs/DESIGN.md
section 2). Joints are 0-based in this module.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from ..errors import CrosscheckError
from ..model import ManipulatorModel
from ..pcontrol.semantics import moving_argument, relay_forces
from ..pcontrol.types import Mode
from ..simulate import Event

__all__ = ["HELD", "REGIME_I", "REGIME_II", "Phase", "SwitchingStructure", "structure_from_events"]

# Joint modes inside a phase.
HELD = "held"          # waiting before its start or stopped (qddot = 0, R = holding force)
REGIME_I = "I"         # R = upper if sign > 0 else lower
REGIME_II = "II"       # the opposite bound


@dataclass(frozen=True)
class Phase:
    """One phase of a fixed switching structure: a mode per joint (``held``, ``I``,
    ``II``), the event ``(joint, kind)`` that ends it and a duration guess (s)."""

    modes: tuple[str, ...]
    end_event: tuple[int, str]
    duration_guess: float

    def _modes(self) -> list[Mode]:
        return [_PCONTROL_MODE[m] for m in self.modes]

    def moving(self, model: ManipulatorModel) -> np.ndarray:
        """The ``moving`` input of ``held_dynamics``: sign_i for a moving joint, 0 for a
        held one (:func:`dyngen.pcontrol.semantics.moving_argument`)."""
        return moving_argument(self._modes(), np.asarray(model.task.signs, float))

    def forces(self, model: ManipulatorModel) -> np.ndarray:
        """The relay force of each moving joint, 0 for held joints
        (:func:`dyngen.pcontrol.semantics.relay_forces`)."""
        return relay_forces(self._modes(), np.asarray(model.task.signs, float),
                            model.bounds.upper, model.bounds.lower)


#: The modes of :mod:`dyngen.pcontrol` (a held joint is held whether waiting or stopped).
_PCONTROL_MODE = {HELD: Mode.STOPPED, REGIME_I: Mode.REGIME_I, REGIME_II: Mode.REGIME_II}
_NEXT_MODE = {"start": REGIME_I, "switch": REGIME_II, "stop": HELD}


@dataclass(frozen=True)
class SwitchingStructure:
    """An event sequence of a P-control: the modes at t = 0, the events ``(joint, kind)``
    in time order (each ends one phase), their guessed times (s) and the guessed states
    [q, qdot] at them, and the start order (0-based)."""

    initial_modes: tuple[str, ...]
    sequence: tuple[tuple[int, str], ...]
    event_times: tuple[float, ...]
    boundary_guess: tuple[np.ndarray, ...]
    order: tuple[int, ...]

    @property
    def phases(self) -> tuple[Phase, ...]:
        modes = list(self.initial_modes)
        out = []
        t_prev = 0.0
        for ev, t in zip(self.sequence, self.event_times):
            out.append(Phase(tuple(modes), ev, max(float(t) - t_prev, 0.0)))
            t_prev = max(t_prev, float(t))
            modes[ev[0]] = _NEXT_MODE[ev[1]]
        return tuple(out)

    @property
    def T_guess(self) -> float:
        return float(self.event_times[-1])

    def index(self, joint: int, kind: str) -> int | None:
        """Position of an event in the sequence (None if absent)."""
        try:
            return self.sequence.index((joint, kind))
        except ValueError:
            return None

    def zero_phases(self) -> list[int]:
        """Phases forced to zero duration: between the stop of joint order[k] and the
        start of order[k+1] when that start comes later (start at the stop, DESIGN 2)."""
        out: list[int] = []
        for prev, nxt in zip(self.order[:-1], self.order[1:]):
            js, jb = self.index(prev, "stop"), self.index(nxt, "start")
            if js is not None and jb is not None and jb > js:
                out.extend(range(js + 1, jb + 1))
        return sorted(set(out))

    def swapped(self, a: int) -> "SwitchingStructure | None":
        """The structure with events a and a+1 exchanged (None if not a P-control)."""
        if a < 0 or a + 1 >= len(self.sequence):
            return None
        e1, e2 = self.sequence[a], self.sequence[a + 1]
        if e1[0] == e2[0]:
            return None
        if e1[1] == "start" and e2[1] == "start":
            return None
        for prev, nxt in zip(self.order[:-1], self.order[1:]):
            if e1 == (prev, "start") and e2 == (nxt, "start"):
                return None
        if e2[1] == "start" and e1 == (e2[0], "start"):
            return None
        seq = list(self.sequence)
        seq[a], seq[a + 1] = e2, e1
        return replace(self, sequence=tuple(seq))


def structure_from_events(model: ManipulatorModel, events: Sequence[Event],
                          order: Sequence[int] | None = None,
                          time_tol: float = 1e-9) -> SwitchingStructure:
    """The event sequence of the P-control whose located events are ``events``.

    A joint with nonzero travel is moving (regime I) from t = 0 unless it has a start
    event later than ``time_tol``; joints with zero travel are held throughout. Each event
    later than ``time_tol`` ends one phase (simultaneous events give phases of zero
    duration; among simultaneous events stops come first, then switches, then starts).
    Every moving joint must have a stop event.
    """
    n = model.n
    signs = model.task.signs
    rank = {"stop": 0, "switch": 1, "start": 2}
    for e in events:
        if e.joint < 0 or e.joint >= n or e.kind not in rank:
            raise CrosscheckError(f"bad event {e.kind!r} of joint {e.joint + 1}")
    evs = sorted(events, key=lambda e: e.t)
    changed = True
    while changed:  # order simultaneous events by rank
        changed = False
        for k in range(len(evs) - 1):
            if abs(evs[k + 1].t - evs[k].t) <= time_tol and rank[evs[k + 1].kind] < rank[evs[k].kind]:
                evs[k], evs[k + 1] = evs[k + 1], evs[k]
                changed = True
    modes = [HELD] * n
    late_start = {e.joint for e in evs if e.kind == "start" and e.t > time_tol}
    for i in range(n):
        if signs[i] != 0 and i not in late_start:
            modes[i] = REGIME_I
    stops = {e.joint for e in evs if e.kind == "stop"}
    for i in range(n):
        if signs[i] != 0 and i not in stops:
            raise CrosscheckError(f"joint {i + 1} has no stop event; the P-control did not "
                                  "complete")
    seq: list[tuple[int, str]] = []
    times: list[float] = []
    states: list[np.ndarray] = []
    for e in evs:
        if e.t <= time_tol:
            if e.kind == "switch":
                modes[e.joint] = REGIME_II
            elif e.kind == "stop":
                raise CrosscheckError(f"joint {e.joint + 1} stops at t = 0")
            continue
        if signs[e.joint] == 0:
            continue
        seq.append((int(e.joint), e.kind))
        times.append(float(e.t))
        states.append(np.concatenate([np.asarray(e.q, float), np.asarray(e.qdot, float)]))
    if not seq:
        raise CrosscheckError("the P-control has no events")
    if order is None:
        start_t = {e.joint: e.t for e in evs if e.kind == "start"}
        order = tuple(sorted((i for i in range(n) if signs[i] != 0),
                             key=lambda i: start_t.get(i, 0.0)))
    return SwitchingStructure(tuple(modes), tuple(seq), tuple(times), tuple(states),
                              tuple(int(i) for i in order))


