"""Simulation of one P-control motion (docs/DESIGN.md section 2) in the model's compiled C.

The loop (integration, event location on the dense output, mode changes) runs in the static
driver ``templates/c/dyngen_pcontrol.c``, built with the model's generated sources; Python
makes one ctypes call per simulation. :class:`CompiledSimulator` is the ``compiled`` backend
of the simulator protocol (:mod:`dyngen.pcontrol.backend`); ``Simulator(compiled, config)``
picks it, or the scipy reference (:mod:`dyngen.reference`) when there is no library.

The P-control's types live in :mod:`dyngen.pcontrol` and are re-exported here.
Joint indices are 0-based in this module.
"""
from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from .errors import SimulationError
from .pcontrol.abi import ABI_VERSION, SimIO
from .pcontrol.backend import _WARNED, SimulateConfig, Simulator, validate_samples
from .pcontrol.semantics import validate_control
from .pcontrol.types import (STATUS_CODES, Event, EventKind, FinalState, PControl,
                             SimulationResult, SimulationStatus, Trajectory)

__all__ = ["ABI_VERSION", "EVENT_KINDS", "STATUS_CODES", "CompiledSimulator", "Event", "FinalState",
           "PControl", "SimIO", "SimulateConfig", "SimulationResult", "SimulationStatus", "Simulator",
           "Trajectory", "simulate", "validate_control", "_WARNED"]

#: Event labels by C code (EventKind order).
EVENT_KINDS: tuple[str, ...] = tuple(k.label for k in EventKind)

_new_tuple = tuple.__new__  # FinalState without NamedTuple.__new__'s keyword handling (2x faster)
_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)


def _ptr(array: np.ndarray, ctype=_D):
    return array.ctypes.data_as(ctype)


class CompiledSimulator(Simulator):
    """The ``compiled`` backend: repeated simulations in C with preallocated buffers.

    Parameters
    ----------
    compiled : CompiledModel
        Needs ``model`` (ManipulatorModel) and ``library`` (path of the shared library).
    config : SimulateConfig
        Integrator settings.

    Raises
    ------
    SimulationError
        No library, or a library of another ABI, size or integrator.

    Notes
    -----
    :meth:`final` is the hot path (a few microseconds of Python): no validation, results in
    reused buffers. :meth:`run` validates and returns a full :class:`SimulationResult`.
    """

    def __init__(self, compiled: Any, config: SimulateConfig = SimulateConfig()):
        self.compiled, self.model, self.config = compiled, compiled.model, config
        self.n = n = compiled.model.n
        if compiled.library is None:
            raise SimulationError("the compiled backend needs a library (no C compiler?); use backend='reference'")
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
        from .build import load_library  # verifies the library before loading it

        lib = load_library(self.compiled)
        if lib.dyngen_sim_abi() != ABI_VERSION or lib.dyngen_sim_nq() != self.n:
            raise SimulationError(f"library {path} does not match this dyngen version or model; rebuild it")
        lib.dyngen_sim_method.restype = ctypes.c_char_p
        method = lib.dyngen_sim_method().decode()
        if method != self.config.method:
            raise SimulationError(f"library {path} integrates with {method!r}, not `method` "
                                  f"{self.config.method!r}; rebuild it")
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

    def final(self, order, start_values, switch_values) -> FinalState:
        """Simulate without validation (the protocol's hot path); F and t_stop are views of
        internal buffers, overwritten by the next call."""
        m = len(order)
        self._order[:m] = order
        if m > 1:
            self._start_values[:m - 1] = start_values
        self._switch_values[:] = switch_values
        io = self.io
        io.n_order = m
        code = self._call(self._io_ref)
        if code < 0:
            raise SimulationError(f"the compiled simulator rejected the input (code {code}): `order` "
                                  f"{tuple(order)} is not a permutation of the moving joints")
        return _new_tuple(FinalState, (STATUS_CODES[code], self.F, io.T, self.t_stop))

    def run(self, control: PControl, sample_times: np.ndarray | None = None) -> SimulationResult:
        """Validate ``control``, simulate it and return the full result (protocol ``run``)."""
        validate_control(self.model, control)
        ts = validate_samples(sample_times)
        io, n = self.io, self.n
        samples = None
        if ts is not None:
            samples = (ts, np.zeros((len(ts), n)), np.zeros((len(ts), n)), np.zeros((len(ts), n)))
            io.n_samples = len(ts)
            io.sample_t, io.sample_q, io.sample_qdot, io.sample_R = (_ptr(a) for a in samples)
        try:
            status = self.final(tuple(int(k) for k in control.order),
                                tuple(float(v) for v in control.start_values),
                                tuple(float(v) for v in control.switch_values)).status
        finally:
            io.n_samples = 0
            io.sample_t = io.sample_q = io.sample_qdot = io.sample_R = None
        trajectory = Trajectory(*samples) if samples is not None else None
        return self._result(status, trajectory)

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
        Integrator settings and backend.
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
