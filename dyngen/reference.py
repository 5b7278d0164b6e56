"""Reference P-control simulator in pure Python (scipy ``solve_ivp``, DOP853).

The same semantics as the compiled simulator (DESIGN.md section 2, :mod:`dyngen.pcontrol`),
written for clarity, not speed: every segment between two events is one ``solve_ivp`` call
with terminal events (the armed events of :func:`dyngen.pcontrol.events.candidates`),
restarted from the located state with the new modes. It is the baseline of the tests and
benchmarks and, as :class:`ReferenceSimulator`, the ``reference`` backend of the simulator
protocol (the fallback when no C compiler exists). Joint indices are 0-based.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from scipy.integrate import solve_ivp

from .pcontrol.backend import SimulateConfig, Simulator, validate_samples
from .pcontrol.events import Candidate, candidates, locate_event, start_at_stop, start_due
from .pcontrol.semantics import moving_argument, relay_forces, validate_control
from .pcontrol.types import (PIVOT_RATIO_MIN, Event, EventKind, FinalState, Mode, PControl,
                             SimulationResult, SimulationStatus, Trajectory)

HeldDynamics = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                        tuple[np.ndarray, np.ndarray, float]]
WAITING, REGIME_I, REGIME_II, STOPPED = Mode.WAITING, Mode.REGIME_I, Mode.REGIME_II, Mode.STOPPED
STAGES = 12  # right-hand side evaluations of one DOP853 step


class _Abort(Exception):
    """Raised inside the right-hand side to end the simulation with a status."""

    def __init__(self, status: SimulationStatus):
        super().__init__(status.name)
        self.status = status


def lambdify_held_dynamics(M_sym, N_sym, q_syms: Sequence, u_syms: Sequence,
                           parameters: dict | None = None) -> HeldDynamics:
    """Held dynamics from sympy M(q), N(q, qdot) via ``sympy.lambdify`` and numpy.

    Parameters
    ----------
    M_sym, N_sym : sympy.Matrix
        Mass matrix (n, n) and bias (n,) of M qddot + N = R.
    q_syms, u_syms : sequence of sympy.Symbol
        Coordinate and velocity symbols.
    parameters : dict, optional
        Parameter values substituted before lambdifying.

    Returns
    -------
    callable
        ``(q, qdot, R, moving) -> (qddot, R_full, pivot)`` as the CasADi ``held_dynamics``
        (``moving`` = sign_i or 0), with a ``mass_matrix(q)`` attribute.
    """
    import sympy as sp

    subs = parameters or {}
    M_fun = sp.lambdify([*q_syms], sp.Matrix(M_sym).xreplace(subs), "numpy")
    N_fun = sp.lambdify([*q_syms, *u_syms], sp.Matrix(N_sym).xreplace(subs), "numpy")

    def held_dynamics(q, qdot, R, moving):
        M = np.asarray(M_fun(*q), dtype=float)
        N = np.asarray(N_fun(*q, *qdot), dtype=float).ravel()
        return _solve_held(M, N, np.asarray(R, float), np.asarray(moving, float))

    held_dynamics.mass_matrix = lambda q: np.asarray(M_fun(*q), dtype=float)
    return held_dynamics


def _solve_held(M: np.ndarray, N: np.ndarray, R: np.ndarray, moving: np.ndarray):
    m = moving != 0.0
    qddot = np.zeros(len(N))
    pivot = 1.0 if not m.all() else np.inf
    if m.any():
        try:
            L = np.linalg.cholesky(M[np.ix_(m, m)])
        except np.linalg.LinAlgError:
            return qddot, np.full(len(N), np.nan), -1.0
        pivot = min(pivot, float(np.min(np.diag(L) ** 2)))
        qddot[m] = np.linalg.solve(M[np.ix_(m, m)], (R - N)[m])
    R_full = np.where(m, R, M @ qddot + N)
    return qddot, R_full, pivot


def casadi_held_dynamics(function: Any, mass_matrix: Any = None) -> HeldDynamics:
    """Wrap a CasADi ``held_dynamics`` Function (and optionally ``mass_matrix``, for the
    conditioning test) as a numpy callable (slow: ~10 us a call)."""

    def held_dynamics(q, qdot, R, moving):
        qddot, R_full, pivot = function(q, qdot, R, moving)
        return (np.asarray(qddot).ravel(), np.asarray(R_full).ravel(), float(pivot))

    if mass_matrix is not None:
        held_dynamics.mass_matrix = lambda q: np.asarray(mass_matrix(q), dtype=float)
    return held_dynamics


def pivot_floor(dynamics: HeldDynamics, q0: np.ndarray) -> float:
    """PIVOT_RATIO_MIN times the largest |M_ii(q0)| (0 without a ``mass_matrix``)."""
    mass_matrix = getattr(dynamics, "mass_matrix", None)
    if mass_matrix is None:
        return 0.0
    scale = float(np.max(np.abs(np.diag(mass_matrix(q0)))))
    return PIVOT_RATIO_MIN * scale if np.isfinite(scale) else 0.0


def _pivot_status(pivot: float, floor: float) -> SimulationStatus:
    if pivot > -floor:
        return SimulationStatus.ILL_CONDITIONED_MASS_MATRIX
    return SimulationStatus.SINGULAR_MASS_MATRIX


@dataclass
class _State:
    """Mutable simulation state: modes, next joint to start, outputs so far."""

    model: Any
    control: PControl
    sign: np.ndarray
    mode: list[Mode]
    k_next: int = 0
    final: np.ndarray = None
    t_stop: np.ndarray = None
    events: list[Event] = field(default_factory=list)
    just_started: list[int] = field(default_factory=list)
    hmin: np.ndarray = None
    hmax: np.ndarray = None
    last_R: np.ndarray = None
    floor: float = 0.0
    last: tuple = (0.0, None)  #: (t, y) of the last state reached (accepted step or event)
    #: finiteness of the last step's right-hand side evaluations (stages)
    recent_finite: deque = field(default_factory=lambda: deque(maxlen=STAGES))

    def forces(self) -> tuple[np.ndarray, np.ndarray]:
        """Commanded R and the ``moving`` argument (sign_i or 0) for the current modes."""
        bounds = self.model.bounds
        return (relay_forces(self.mode, self.sign, bounds.upper, bounds.lower),
                moving_argument(self.mode, self.sign))

    def record(self, joint: int, kind: EventKind, t: float, y: np.ndarray) -> None:
        n = len(self.sign)
        self.events.append(Event(joint, kind.label, float(t), y[:n].copy(), y[n:].copy()))

    def stop(self, i: int, t: float, y: np.ndarray) -> None:
        y[len(self.sign) + i] = 0.0
        self.mode[i] = STOPPED
        self.final[i], self.t_stop[i] = y[i], t
        self.record(i, EventKind.STOP, t, y)

    def start(self, j: int, t: float, y: np.ndarray) -> None:
        self.mode[j] = REGIME_I
        self.k_next += 1
        self.record(j, EventKind.START, t, y)
        if self.sign[j] * (y[j] - self.control.switch_values[j]) >= 0.0:
            self.record(j, EventKind.SWITCH, t, y)  # regime II from rest: an immediate stop
            self.stop(j, t, y)
        else:
            self.just_started.append(j)

    def start_due(self, y: np.ndarray) -> bool:
        return start_due(self.control, self.k_next, self.mode, self.sign, self.model.task.target, y)

    def done(self) -> bool:
        return self.k_next >= len(self.control.order) and not any(m.moving for m in self.mode)


def _instant(st: _State, t: float, y: np.ndarray, dyn: HeldDynamics) -> SimulationStatus | None:
    """Fire every event whose condition holds at (t, y); check start accelerations."""
    n, sw = len(st.sign), st.control.switch_values
    changed = True
    while changed:
        changed = False
        if st.start_due(y):
            st.start(st.control.order[st.k_next], t, y)
            changed = True
        for i in range(n):
            if (st.mode[i] == REGIME_I and i not in st.just_started
                    and st.sign[i] * (y[i] - sw[i]) >= 0.0):
                st.mode[i] = REGIME_II
                st.record(i, EventKind.SWITCH, t, y)
                changed = True
            if st.mode[i] == REGIME_II and st.sign[i] * y[n + i] <= 0.0:
                st.stop(i, t, y)
                changed = True
    qddot = _track(st, dyn, y)
    started, st.just_started = st.just_started, []
    if any(not st.sign[j] * qddot[j] > 0.0 for j in started):
        return SimulationStatus.STALL
    return None


def _track(st: _State, dyn: HeldDynamics, y: np.ndarray) -> np.ndarray:
    """Evaluate the dynamics at y, update the holding-force extremes, return qddot."""
    n = len(st.sign)
    R, moving = st.forces()
    qddot, R_full, pivot = dyn(y[:n], y[n:], R, moving)
    if not pivot > st.floor and not np.isnan(pivot):
        raise _Abort(_pivot_status(pivot, st.floor))
    if not (np.isfinite(pivot) and np.all(np.isfinite(qddot)) and np.all(np.isfinite(R_full))):
        raise _Abort(SimulationStatus.NON_FINITE_DYNAMICS)
    held = moving == 0.0
    st.hmin[held] = np.minimum(st.hmin[held], R_full[held])
    st.hmax[held] = np.maximum(st.hmax[held], R_full[held])
    return qddot


def _event_functions(st: _State) -> list[tuple[Callable, Candidate]]:
    """(g, candidate) of the armed events; each happens when g crosses 0 upward."""
    evs = []
    for c in candidates(st.control, st.k_next, st.mode, st.sign, st.model.task.target, st.model.limits):
        g = (lambda t, y, c=c: c.value(y))
        g.terminal, g.direction = True, 1.0
        evs.append((g, c))
    return evs


def _segment(st: _State, dyn: HeldDynamics, t: float, y: np.ndarray, opts: dict):
    """Integrate from (t, y) to the next event; returns (solution, fired events)."""
    n = len(st.sign)
    R, moving = st.forces()

    def rhs(_t, x):
        qddot, _, pivot = dyn(x[:n], x[n:], R, moving)
        if not pivot > st.floor and not np.isnan(pivot):
            raise _Abort(_pivot_status(pivot, st.floor))
        # NaN or inf dynamics at a trial point: scipy shrinks the step (as the C driver
        # does); where it cannot, _failure names the cause from the last step's stages
        st.recent_finite.append(bool(np.all(np.isfinite(qddot))))
        return np.concatenate([np.where(moving != 0.0, x[n:], 0.0), qddot])

    evs = _event_functions(st)
    c = st.control
    start_in_regime_ii = 0 < st.k_next < len(c.order) and st.mode[c.order[st.k_next - 1]] == REGIME_II
    limits_in_regime_ii = st.model.limits is not None and REGIME_II in st.mode
    sol = solve_ivp(rhs, (t, opts["t_max"]), y, method="DOP853", rtol=opts["rtol"],
                    atol=opts["atol"], events=[g for g, _ in evs] or None,
                    dense_output=opts["dense"] or start_in_regime_ii or limits_in_regime_ii)
    fired = [(c.kind.label, c.joint) for (g, c), te in zip(evs, sol.t_events or [])
             if len(te)] if sol.status == 1 else []
    sol, fired = _missed_limit(st, sol, fired, t)
    return _missed_start(st, sol, fired, t)


def _truncate(sol, t_event: float):
    """Cut a segment's solution at t_event (on its dense output)."""
    y_event = sol.sol(t_event)
    keep = sol.t <= t_event
    sol.t, sol.y = np.append(sol.t[keep], t_event), np.column_stack([sol.y[:, keep], y_event])
    return sol


def _first_crossing(candidate: Candidate, sol, t0: float, t1: float) -> float:
    """The first time on [t0, t1] at which ``candidate`` has happened on ``sol``'s dense output."""
    return locate_event(candidate, sol.sol, t0, t1)


def _missed_limit(st: _State, sol, fired, t0: float):
    """A limit passed just before a joint's stop can be stepped over in the same way as a
    start value (see :func:`_missed_start`); check the stopping joint's limits at its stop."""
    limits = st.model.limits
    if limits is None or sol.status != 1 or sol.sol is None:
        return sol, fired
    for kind, i in fired:
        if kind != "stop":
            continue
        lo, hi = limits.lower[i], limits.upper[i]
        qi = sol.y[i, -1]
        if lo <= qi <= hi:
            continue
        c = (Candidate(i, EventKind.LIMIT, i, 1.0, -hi) if qi > hi
             else Candidate(i, EventKind.LIMIT, i, -1.0, lo))
        return _truncate(sol, _first_crossing(c, sol, t0, float(sol.t[-1]))), [("limit", i)]
    return sol, fired


def _missed_start(st: _State, sol, fired, t0: float):
    """A start value passed shortly before the previous joint's stop can be stepped over:
    inside one step q_p rises past p, the joint stops, and the free solution falls back, so
    the event function changes sign twice and solve_ivp sees none. q_p is monotone up to
    its stop, so the start is found on the dense output between t0 and the stop."""
    c, s = st.control, st.sign
    if not (0 < st.k_next < len(c.order)) or sol.status != 1 or sol.sol is None:
        return sol, fired
    p, v = c.order[st.k_next - 1], c.start_values[st.k_next - 1]
    if (("stop", p) not in fired or ("start", c.order[st.k_next]) in fired
            or start_at_stop(c, st.k_next - 1, st.model.task.target)):
        return sol, fired
    if not s[p] * (sol.y[p, -1] - v) > 0.0:
        return sol, fired
    trigger = Candidate(c.order[st.k_next], EventKind.START, p, s[p], -s[p] * v)
    t_start = _first_crossing(trigger, sol, t0, float(sol.t[-1]))
    return _truncate(sol, t_start), [("start", c.order[st.k_next])]


def reference_simulate(held_dynamics: HeldDynamics, model: Any, control: PControl, *,
                       rtol: float = 1e-12, atol: float = 1e-12, t_max: float = 100.0,
                       sample_times: np.ndarray | None = None) -> SimulationResult:
    """Simulate one P-control motion with scipy (same semantics as :func:`dyngen.simulate.simulate`).

    Parameters
    ----------
    held_dynamics : callable
        ``(q, qdot, R, moving) -> (qddot, R_full, pivot)``, e.g. from
        :func:`lambdify_held_dynamics` or :func:`casadi_held_dynamics`.
    model : ManipulatorModel
        Bounds, task and optional limits.
    control : PControl
        Order, start values, switching values (0-based joints).
    rtol, atol : float
        DOP853 tolerances.
    t_max : float
        Time horizon (s).
    sample_times : ndarray, shape (m,), optional
        Nondecreasing times (s) at which q, qdot and R are sampled.

    Returns
    -------
    SimulationResult
        ``rejected`` is 0 (scipy does not report it).
    """
    validate_control(model, control)
    return _simulate(held_dynamics, model, control, rtol=rtol, atol=atol, t_max=t_max,
                     sample_times=sample_times)[0]


def _simulate(held_dynamics, model, control, *, rtol, atol, t_max, sample_times):
    """reference_simulate without validation; returns (result, t_stop)."""
    n = model.n
    q0 = np.asarray(model.task.start, float)
    st = _State(model, control, np.asarray(model.task.signs, float), [STOPPED] * n,
                final=q0.copy(), t_stop=np.zeros(n), hmin=np.full(n, np.inf),
                hmax=np.full(n, -np.inf), floor=pivot_floor(held_dynamics, q0))
    for j in control.order:
        st.mode[j] = WAITING
    ts = None if sample_times is None else np.asarray(sample_times, float)
    samples = [] if ts is not None else None
    opts = {"rtol": rtol, "atol": atol, "t_max": t_max, "dense": ts is not None}
    t, y = 0.0, np.concatenate([q0, np.zeros(n)])
    counts = {"steps": 0, "nfev": 0}
    try:
        status = _run(st, held_dynamics, t, y, opts, counts, ts, samples)
    except _Abort as abort:  # joints that did not stop report the last state reached
        status = abort.status
        _end(st, *st.last)
    return _result(st, status, counts, ts, samples), st.t_stop.copy()


def _run(st, dyn, t, y, opts, counts, ts, samples) -> SimulationStatus:
    st.last = (t, y)
    status = _instant(st, t, y, dyn)
    while status is None:
        if st.done():
            R, moving = st.forces()
            st.last_R = dyn(y[:len(st.sign)], y[len(st.sign):], R, moving)[1]
            return SimulationStatus.SUCCESS
        sol, fired = _segment(st, dyn, t, y, opts)
        counts["steps"] += len(sol.t) - 1
        counts["nfev"] += sol.nfev
        for k in range(1, len(sol.t)):
            st.last = (float(sol.t[k]), sol.y[:, k])
            _track(st, dyn, sol.y[:, k])
        if samples is not None:
            _sample(st, dyn, sol, ts, samples, sol.t[-1])
        t, y = float(sol.t[-1]), sol.y[:, -1].copy()
        if sol.status != 1:
            _end(st, t, y)
            return SimulationStatus.NO_STOP if sol.status == 0 else _failure(st, dyn, y)
        _snap_event_coordinates(st, fired, y)
        st.last = (t, y)
        for kind, joint in fired:
            if kind in ("stall", "limit"):
                _end(st, t, y)
                return SimulationStatus.STALL if kind == "stall" else SimulationStatus.LIMIT_VIOLATED
            if kind == "start":
                st.start(joint, t, y)
            elif kind == "switch":
                st.mode[joint] = REGIME_II
                st.record(joint, EventKind.SWITCH, t, y)
            else:
                st.stop(joint, t, y)
        status = _instant(st, t, y, dyn)
    _end(st, t, y)
    return status


def _failure(st: _State, dyn: HeldDynamics, y: np.ndarray) -> SimulationStatus:
    """The cause of a step-size failure of solve_ivp (as the C driver's underflow_status):
    non-finite dynamics in the last step's stages, a non-finite state, or tolerances that
    cannot be met."""
    if not all(st.recent_finite):
        return SimulationStatus.NON_FINITE_DYNAMICS
    if not np.all(np.isfinite(y)):
        return SimulationStatus.NON_FINITE
    return SimulationStatus.STEP_UNDERFLOW


def _snap_event_coordinates(st: _State, fired, y: np.ndarray) -> None:
    """Put the coordinate of a located start or switch exactly on its value, so every other
    condition on the same coordinate at that instant (a switch value equal to a start value)
    is seen as reached too, as in the compiled simulator."""
    c = st.control
    for kind, joint in fired:
        if kind == "switch":
            y[joint] = c.switch_values[joint]
        elif kind == "start" and st.k_next > 0:
            y[c.order[st.k_next - 1]] = c.start_values[st.k_next - 1]


def _end(st: _State, t: float, y: np.ndarray) -> None:
    """After a failure: joints that did not stop report their state at time t."""
    for i, m in enumerate(st.mode):
        if m != STOPPED:
            st.final[i], st.t_stop[i] = y[i], t


def _sample(st, dyn, sol, ts, samples, t1) -> None:
    n = len(st.sign)
    R, moving = st.forces()
    done = len(samples)
    for tk in ts[done:]:
        if tk > t1:
            break
        x = sol.sol(tk)
        _, R_full, _ = dyn(x[:n], x[n:], R, moving)
        samples.append((x[:n], x[n:], R_full))


def _result(st: _State, status: SimulationStatus, counts: dict, ts, samples) -> SimulationResult:
    n = len(st.sign)
    ok = status is SimulationStatus.SUCCESS
    held = np.isfinite(st.hmin)
    bounds = st.model.bounds
    within = bool(np.all(~held | ((st.hmin >= np.asarray(bounds.lower))
                                  & (st.hmax <= np.asarray(bounds.upper)))))
    if ok and not within:
        status = SimulationStatus.HOLDING_INFEASIBLE
    moving = [i for i in range(n) if st.sign[i] != 0]
    T = max((st.t_stop[i] for i in moving), default=0.0)
    trajectory = None
    if ts is not None:
        trajectory = _trajectory(st, ts, samples, status)
    hmax = np.where(held, np.maximum(np.abs(st.hmin), np.abs(st.hmax)), 0.0)
    return SimulationResult(status=status, message=status.value, T=float(T), final=st.final.copy(),
                            events=tuple(st.events), holding_max=hmax,
                            holding_within_bounds=within, steps=counts["steps"], rejected=0,
                            nfev=counts["nfev"], trajectory=trajectory)


def _trajectory(st: _State, ts: np.ndarray, samples: list, status: SimulationStatus) -> Trajectory:
    n, m = len(st.sign), len(ts)
    q, qd, R = (np.full((m, n), np.nan) for _ in range(3))
    for k, (a, b, c) in enumerate(samples):
        q[k], qd[k], R[k] = a, b, c
    if status in (SimulationStatus.SUCCESS, SimulationStatus.HOLDING_INFEASIBLE):
        q[len(samples):], qd[len(samples):] = st.final, 0.0
        R[len(samples):] = st.last_R
    return Trajectory(ts.copy(), q, qd, R)


class ReferenceSimulator(Simulator):
    """The ``reference`` backend of the simulator protocol (:mod:`dyngen.pcontrol.backend`).

    Parameters
    ----------
    compiled : CompiledModel
        Needs ``model`` and, unless ``dynamics`` is given, ``functions`` (the CasADi
        ``held_dynamics`` and ``mass_matrix``, evaluated in-process).
    config : SimulateConfig
        ``rtol``, ``atol`` and ``t_max`` are used (scipy's DOP853 has no step budget).
    dynamics : callable, optional
        ``(q, qdot, R, moving) -> (qddot, R_full, pivot)``, e.g. from
        :func:`lambdify_held_dynamics`.
    """

    def __init__(self, compiled: Any, config: SimulateConfig = SimulateConfig(),
                 dynamics: HeldDynamics | None = None):
        self.compiled, self.model, self.config = compiled, compiled.model, config
        self.n = compiled.model.n
        if dynamics is None:
            f = compiled.functions
            dynamics = casadi_held_dynamics(f.held_dynamics, f.mass_matrix)
        self.dynamics = dynamics
        self.simulations = 0

    def final(self, order, start_values, switch_values) -> FinalState:
        """Simulate without validating the control (protocol ``final``); fresh arrays."""
        control = PControl(tuple(int(k) for k in order), tuple(float(v) for v in start_values),
                           tuple(float(v) for v in switch_values))
        result, t_stop = self._simulate(control, None)
        return FinalState(result.status, result.final, result.T, t_stop)

    def run(self, control: PControl, sample_times: np.ndarray | None = None) -> SimulationResult:
        """Validate ``control``, simulate it and return the full result (protocol ``run``)."""
        validate_control(self.model, control)
        return self._simulate(control, validate_samples(sample_times))[0]

    def _simulate(self, control: PControl, sample_times):
        self.simulations += 1
        c = self.config
        return _simulate(self.dynamics, self.model, control, rtol=c.rtol, atol=c.atol,
                         t_max=c.t_max, sample_times=sample_times)
