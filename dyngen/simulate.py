"""Simulation of one P-control motion (docs/DESIGN.md section 2) in the model's compiled C.

The loop (DOP853 integration, event location on the dense output, mode changes) runs in
the generated ``<model>_psim.c`` (template ``templates/c/MODEL_psim.c.jinja``); Python makes
one ctypes call per simulation. Without a compiled library, :func:`simulate` falls back to
the pure-Python reference simulator (:mod:`dyngen.reference`), which has the same semantics.

Joint indices are 0-based in this module.
"""
from __future__ import annotations

import ctypes
import enum
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import SimulationError


class SimulationStatus(enum.Enum):
    """Outcome of one simulation; the value is the fix-it message."""

    SUCCESS = "every joint reached rest"
    STALL = "a joint's velocity returned to zero in regime I (stall); move its switching value toward its target or raise its bound"
    NO_STOP = "a joint did not stop before t_max; its switching value is too close to its target or t_max is too short"
    NON_FINITE = "the state became non-finite"
    SINGULAR_MASS_MATRIX = "the mass matrix became singular (not positive definite)"
    HOLDING_INFEASIBLE = "a held joint needs a force outside its bounds; the motion is infeasible"
    LIMIT_VIOLATED = "a coordinate left its position limits"
    MAX_STEPS = "the integrator reached max_steps"


#: Status codes of the C simulator, in the order of its ``ST_*`` enum.
STATUS_CODES: tuple[SimulationStatus, ...] = tuple(SimulationStatus)
#: Event kinds of the C simulator (``EV_START``, ``EV_SWITCH``, ``EV_STOP``).
EVENT_KINDS: tuple[str, ...] = ("start", "switch", "stop")
ABI_VERSION = 1
_WARNED: list[bool] = []  # the no-library fallback warns once per process


@dataclass(frozen=True)
class PControl:
    """A P-control: start order, start values p and switching values q^s.

    ``order``: 0-based indices of the moving joints in the order they start (joints with
    zero travel are not in it). ``start_values[i]`` is the value of q[order[i]] at which
    joint order[i+1] starts (units of that coordinate). ``switch_values`` has one entry
    per joint (q^s); entries of zero-travel joints are ignored.
    """

    order: tuple[int, ...]
    start_values: tuple[float, ...]
    switch_values: tuple[float, ...]


@dataclass(frozen=True)
class SimulateConfig:
    """Integrator settings: DOP853 tolerances, time horizon (s), step budget."""

    rtol: float = 1e-10
    atol: float = 1e-10
    t_max: float = 100.0
    max_steps: int = 200_000
    event_tol: float = 1e-13

    def __post_init__(self):
        problems = [f"`{k}` must be a finite number > 0, got {getattr(self, k)!r}"
                    for k in ("rtol", "atol", "t_max", "max_steps", "event_tol")
                    if not (isinstance(getattr(self, k), (int, float)) and 0 < getattr(self, k) < math.inf)]
        if not problems and self.rtol < 1e-15:
            problems.append(f"`rtol` = {self.rtol} is below the floating-point resolution (use >= 1e-15)")
        if problems:
            raise SimulationError("; ".join(problems))


@dataclass(frozen=True)
class Event:
    """A located event: joint (0-based), kind ``start|switch|stop``, time (s), state."""

    joint: int
    kind: str
    t: float
    q: np.ndarray
    qdot: np.ndarray


@dataclass(frozen=True)
class Trajectory:
    """The motion sampled on a time grid: t (m,), q, qdot, R (m, n)."""

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    R: np.ndarray


@dataclass(frozen=True)
class SimulationResult:
    """Result of one P-control simulation.

    ``final`` is F (q at each joint's stop), ``T`` = max_i t_i^f (eq. 5), ``holding_max``
    the largest |R_h| of each joint while held, ``holding_within_bounds`` whether every
    holding force stayed inside [lower, upper]. After a failure (status other than SUCCESS
    or HOLDING_INFEASIBLE) joints that had not stopped report their state and the time at
    which the simulation ended.
    """

    status: SimulationStatus
    message: str
    T: float
    final: np.ndarray
    events: tuple[Event, ...]
    holding_max: np.ndarray
    holding_within_bounds: bool
    steps: int
    rejected: int
    nfev: int
    trajectory: Trajectory | None = None

    @property
    def success(self) -> bool:
        return self.status is SimulationStatus.SUCCESS


_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)


class SimIO(ctypes.Structure):
    """ctypes mirror of ``dyngen_sim_io`` in ``MODEL_psim.c.jinja`` (keep in sync)."""

    _fields_ = [
        ("n", ctypes.c_int), ("n_order", ctypes.c_int), ("order", _I),
        ("start_values", _D), ("switch_values", _D), ("q0", _D), ("qf", _D),
        ("upper", _D), ("lower", _D), ("limit_lower", _D), ("limit_upper", _D),
        ("rtol", ctypes.c_double), ("atol", ctypes.c_double), ("t_max", ctypes.c_double),
        ("event_tol", ctypes.c_double), ("max_steps", ctypes.c_longlong),
        ("n_samples", ctypes.c_int), ("sample_t", _D), ("sample_q", _D),
        ("sample_qdot", _D), ("sample_R", _D), ("max_events", ctypes.c_int),
        ("status", ctypes.c_int), ("n_events", ctypes.c_int), ("T", ctypes.c_double),
        ("final", _D), ("t_stop", _D), ("holding_min", _D), ("holding_max", _D),
        ("event_joint", _I), ("event_kind", _I), ("event_t", _D), ("event_q", _D),
        ("event_qdot", _D), ("steps", ctypes.c_longlong), ("rejected", ctypes.c_longlong),
        ("nfev", ctypes.c_longlong),
    ]


def _ptr(array: np.ndarray, ctype=_D):
    return array.ctypes.data_as(ctype)


def validate_control(model: Any, control: PControl) -> None:
    """Check a P-control against the model's task.

    Raises
    ------
    SimulationError
        ``order`` is not a permutation of the moving joints, a value is missing, non-finite
        or outside the task's range [min(q0, qf), max(q0, qf)] of its joint.
    """
    n = model.n
    q0, qf = np.asarray(model.task.start, float), np.asarray(model.task.target, float)
    moving = sorted(int(i) for i in np.flatnonzero(np.sign(qf - q0)))
    order = tuple(control.order)
    if sorted(order) != moving or any(not isinstance(k, (int, np.integer)) for k in order):
        raise SimulationError(f"`order` {order} must be a permutation of the moving joints "
                              f"{tuple(moving)} (0-based)")
    if len(control.start_values) != max(len(order) - 1, 0):
        raise SimulationError(f"`start_values` has {len(control.start_values)} entries, "
                              f"expected {max(len(order) - 1, 0)} (one per joint after the first)")
    if len(control.switch_values) != n:
        raise SimulationError(f"`switch_values` has {len(control.switch_values)} entries, "
                              f"expected {n} (one per joint)")
    lo, hi = np.minimum(q0, qf), np.maximum(q0, qf)
    checks = [("start_values", k, order[k], v) for k, v in enumerate(control.start_values)]
    checks += [("switch_values", j, j, control.switch_values[j]) for j in moving]
    for field, k, joint, value in checks:
        value = float(value)
        if not np.isfinite(value):
            raise SimulationError(f"`{field}[{k}]` = {value} is not finite")
        if not lo[joint] <= value <= hi[joint]:
            raise SimulationError(f"`{field}[{k}]` = {value} is outside the task range "
                                  f"[{lo[joint]}, {hi[joint]}] of joint {joint}")


def _validate_samples(sample_times) -> np.ndarray | None:
    if sample_times is None:
        return None
    ts = np.ascontiguousarray(sample_times, dtype=float).ravel()
    if not np.all(np.isfinite(ts)) or np.any(ts < 0.0) or np.any(np.diff(ts) < 0.0):
        raise SimulationError("`sample_times` must be finite, >= 0 and nondecreasing")
    return ts


class Simulator:
    """Repeated simulations of one compiled model with preallocated buffers.

    Parameters
    ----------
    compiled : CompiledModel
        Needs ``model`` (ManipulatorModel), ``library`` (path of the shared library or None)
        and ``functions`` (ModelFunctions, used when ``library`` is None).
    config : SimulateConfig
        Integrator settings.

    Notes
    -----
    :meth:`final` is the hot path (a few microseconds of Python): no validation, results in
    reused buffers. :meth:`run` validates and returns a full :class:`SimulationResult`.
    """

    def __init__(self, compiled: Any, config: SimulateConfig = SimulateConfig()):
        self.compiled, self.model, self.config = compiled, compiled.model, config
        self.n = n = compiled.model.n
        self._lib = None
        if compiled.library is not None:
            self._load(compiled.library)
        task, bounds = self.model.task, self.model.bounds
        self._keep = {name: np.ascontiguousarray(v, dtype=float) for name, v in (
            ("q0", task.start), ("qf", task.target), ("upper", bounds.upper), ("lower", bounds.lower))}
        # inputs as ctypes arrays: slice assignment from a tuple is ~2x faster than numpy's
        self._order = (ctypes.c_int * n)()
        self._start_values = (ctypes.c_double * max(n - 1, 1))()
        self._switch_values = (ctypes.c_double * n)()
        self.F = np.zeros(n)
        self.t_stop = np.zeros(n)
        self.holding_min, self.holding_max = np.zeros(n), np.zeros(n)
        self.max_events = 3 * n + 4
        self.event_joint = np.zeros(self.max_events, dtype=np.intc)
        self.event_kind = np.zeros(self.max_events, dtype=np.intc)
        self.event_t = np.zeros(self.max_events)
        self.event_q = np.zeros((self.max_events, n))
        self.event_qdot = np.zeros((self.max_events, n))
        self.io = self._make_io()
        self._io_ref = ctypes.byref(self.io)

    def _load(self, path) -> None:
        lib = ctypes.CDLL(str(path), mode=getattr(ctypes, "RTLD_LOCAL", 0))
        if lib.dyngen_sim_abi() != ABI_VERSION or lib.dyngen_sim_nq() != self.n:
            raise SimulationError(f"library {path} does not match this dyngen version or model; rebuild it")
        self._lib = lib
        self._call = lib.dyngen_simulate
        self._call.argtypes = None  # the pre-built byref(io) is passed as it is
        self._call.restype = ctypes.c_int

    def _make_io(self) -> SimIO:
        c, k, limits = self.config, self._keep, self.model.limits
        io = SimIO(n=self.n, order=ctypes.cast(self._order, _I),
                   start_values=ctypes.cast(self._start_values, _D),
                   switch_values=ctypes.cast(self._switch_values, _D), q0=_ptr(k["q0"]), qf=_ptr(k["qf"]),
                   upper=_ptr(k["upper"]), lower=_ptr(k["lower"]), rtol=c.rtol, atol=c.atol,
                   t_max=c.t_max, event_tol=c.event_tol, max_steps=c.max_steps,
                   max_events=self.max_events, final=_ptr(self.F), t_stop=_ptr(self.t_stop),
                   holding_min=_ptr(self.holding_min), holding_max=_ptr(self.holding_max),
                   event_joint=_ptr(self.event_joint, _I), event_kind=_ptr(self.event_kind, _I),
                   event_t=_ptr(self.event_t), event_q=_ptr(self.event_q),
                   event_qdot=_ptr(self.event_qdot))
        if limits is not None:
            k["limit_lower"] = np.ascontiguousarray(limits.lower, dtype=float)
            k["limit_upper"] = np.ascontiguousarray(limits.upper, dtype=float)
            io.limit_lower, io.limit_upper = _ptr(k["limit_lower"]), _ptr(k["limit_upper"])
        return io

    def final(self, order, start_values, switch_values) -> tuple[int, np.ndarray, float]:
        """Simulate without validation; the hot path of shooting.

        Parameters
        ----------
        order : sequence of int
            0-based start order of the moving joints.
        start_values : sequence of float
            p, ``len(order) - 1`` values.
        switch_values : sequence of float
            q^s, one per joint.

        Returns
        -------
        status : int
            Index into :data:`STATUS_CODES` (0 = SUCCESS, 5 = HOLDING_INFEASIBLE).
        F : ndarray, shape (n,)
            q at each joint's stop; a view of an internal buffer, overwritten by the next call.
        T : float
            max_i t_i^f (s).
        """
        if self._lib is None:
            res = self._reference(PControl(tuple(order), tuple(start_values), tuple(switch_values)))
            self.F[:] = res.final
            return STATUS_CODES.index(res.status), self.F, res.T
        m = len(order)
        self._order[:m] = order
        if m > 1:
            self._start_values[:m - 1] = start_values
        self._switch_values[:] = switch_values
        io = self.io
        io.n_order = m
        status = self._call(self._io_ref)
        return status, self.F, io.T

    def run(self, control: PControl, sample_times: np.ndarray | None = None) -> SimulationResult:
        """Validate ``control``, simulate it and return the full result.

        Parameters
        ----------
        control : PControl
            Order, start values and switching values (0-based joints).
        sample_times : ndarray, shape (m,), optional
            Nondecreasing times (s) at which to sample q, qdot and R from the dense output.

        Raises
        ------
        SimulationError
            Invalid control or sample times (one-line message naming the field).
        """
        validate_control(self.model, control)
        ts = _validate_samples(sample_times)
        if self._lib is None:
            return self._reference(control, ts)
        io, n = self.io, self.n
        samples = None
        if ts is not None:
            samples = (ts, np.zeros((len(ts), n)), np.zeros((len(ts), n)), np.zeros((len(ts), n)))
            io.n_samples = len(ts)
            io.sample_t, io.sample_q, io.sample_qdot, io.sample_R = (_ptr(a) for a in samples)
        try:
            code = self.final(tuple(int(k) for k in control.order),
                              tuple(float(v) for v in control.start_values),
                              tuple(float(v) for v in control.switch_values))[0]
        finally:
            io.n_samples = 0
            io.sample_t = io.sample_q = io.sample_qdot = io.sample_R = None
        if code < 0:
            raise SimulationError(f"the compiled simulator rejected the input (code {code})")
        trajectory = Trajectory(*samples) if samples is not None else None
        return self._result(STATUS_CODES[code], trajectory)

    def _result(self, status: SimulationStatus, trajectory: Trajectory | None) -> SimulationResult:
        io = self.io
        events = tuple(Event(int(self.event_joint[k]), EVENT_KINDS[self.event_kind[k]],
                             float(self.event_t[k]), self.event_q[k].copy(), self.event_qdot[k].copy())
                       for k in range(io.n_events))
        held = np.isfinite(self.holding_min)
        hmax = np.where(held, np.maximum(np.abs(self.holding_min), np.abs(self.holding_max)), 0.0)
        bounds = self.model.bounds
        within = bool(np.all(~held | ((self.holding_min >= np.asarray(bounds.lower))
                                      & (self.holding_max <= np.asarray(bounds.upper)))))
        return SimulationResult(status=status, message=status.value, T=float(io.T),
                                final=self.F.copy(), events=events, holding_max=hmax,
                                holding_within_bounds=within, steps=int(io.steps),
                                rejected=int(io.rejected), nfev=int(io.nfev), trajectory=trajectory)

    def _reference(self, control: PControl, sample_times: np.ndarray | None = None) -> SimulationResult:
        from .reference import casadi_held_dynamics, reference_simulate

        if not hasattr(self, "_ref_dynamics"):
            if not _WARNED:
                _WARNED.append(True)
                warnings.warn("no compiled simulator library: using the slow pure-Python reference "
                              "simulator", RuntimeWarning, stacklevel=3)
            self._ref_dynamics = casadi_held_dynamics(self.compiled.functions.held_dynamics)
        c = self.config
        return reference_simulate(self._ref_dynamics, self.model, control, rtol=c.rtol,
                                  atol=c.atol, t_max=c.t_max, sample_times=sample_times)


def simulate(compiled: Any, control: PControl, *, config: SimulateConfig = SimulateConfig(),
             sample_times: np.ndarray | None = None) -> SimulationResult:
    """Simulate one P-control motion of a compiled model (one call into C).

    Parameters
    ----------
    compiled : CompiledModel
        ``model``, ``library`` (None: fall back to the reference simulator, with a warning)
        and ``functions``.
    control : PControl
        Order, start values and switching values (0-based joints).
    config : SimulateConfig
        Integrator settings.
    sample_times : ndarray, shape (m,), optional
        Times (s) at which the trajectory (q, qdot, R) is sampled.

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationError
        Invalid control or sample times.
    """
    return Simulator(compiled, config).run(control, sample_times)
