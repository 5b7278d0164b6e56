"""The exported P-control in the loop with a plant model, at a fixed control period.

:func:`closedloop` compiles the exported controller (:mod:`dyngen.export`) with the plant's
generated forward dynamics and a small C driver (``templates/c/MODEL_closedloop.c.jinja``):
at t = k * period the controller reads q and qdot and sets R; the plant integrates
M(q) qddot + N(q, qdot) = R with R constant over the period (RK4, ``substeps`` steps per
period). The whole loop is one ctypes call.

The plant may differ from the controller's model: :func:`perturbed_model` scales named
parameters (``M=+10%``). The same control also runs time-scheduled (start and switch at the
predicted times instead of at the position thresholds), so the two final-position errors can be
put side by side. Joint indices are 0-based in this module.
"""
from __future__ import annotations

import ctypes
import enum
import math
import re
from dataclasses import dataclass, replace

import numpy as np

from .errors import DyngenError
from .export import ControllerSpec, controller_sources, controller_spec

CLOSEDLOOP_TEMPLATE = "c/MODEL_closedloop.c.jinja"
CFLAGS = ("-O2", "-fPIC", "-shared", "-std=c99")
MAX_SUBSTEP = 2.5e-5  # s, largest RK4 step of the plant
_PERTURBATION = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*([+-]?\d+(?:\.\d*)?(?:[eE][+-]?\d+)?)\s*%\s*$")


class ClosedLoopError(DyngenError, ValueError):
    """Invalid closed-loop settings (period, perturbation)."""


class ClosedLoopStatus(enum.Enum):
    """Outcome of one closed-loop run; the value is the fix-it message."""

    DONE = "every joint stopped"
    T_MAX = "t_max reached before every joint stopped; the controller stalls on this plant"
    PLANT_NON_FINITE = "the plant state became non-finite"
    FAULT_NONFINITE = "the controller saw a non-finite measurement"
    FAULT_TIME = "the controller saw time go backwards"
    FAULT_DYNAMICS = "the controller's holding-force computation failed (singular mass matrix)"


_STATUS_OF_CODE = {1: ClosedLoopStatus.DONE, 2: ClosedLoopStatus.T_MAX, 3: ClosedLoopStatus.PLANT_NON_FINITE,
                   -1: ClosedLoopStatus.FAULT_NONFINITE, -2: ClosedLoopStatus.FAULT_TIME,
                   -3: ClosedLoopStatus.FAULT_DYNAMICS}


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Control period (s), plant RK4 steps per period (None: period / 2.5e-5 rounded up),
    time horizon (None: 3 T + 1 s of the prediction)."""

    period: float = 1e-3
    substeps: int | None = None
    t_max: float | None = None

    def __post_init__(self):
        if not (isinstance(self.period, (int, float)) and math.isfinite(self.period) and 0 < self.period <= 1.0):
            raise ClosedLoopError(f"--period must be a number in (0, 1] s, got {self.period!r}")
        if self.substeps is not None and not (isinstance(self.substeps, int) and 1 <= self.substeps <= 100_000):
            raise ClosedLoopError(f"`substeps` must be an integer in [1, 100000], got {self.substeps!r}")
        if self.t_max is not None and not (math.isfinite(self.t_max) and self.t_max > 0):
            raise ClosedLoopError(f"`t_max` must be a finite number > 0 (s), got {self.t_max!r}")

    def steps_per_period(self) -> int:
        return self.substeps or max(1, math.ceil(self.period / MAX_SUBSTEP - 1e-9))


@dataclass(frozen=True)
class ClosedLoopRun:
    """One closed-loop motion: T = the last detected stop (s), F = q at each stop, errors
    against the prediction (T - T_pred in s; F - F_pred per joint), samples one per period."""

    policy: str  # "threshold" | "time_scheduled"
    status: ClosedLoopStatus
    T: float
    final: np.ndarray
    error_T: float
    error_final: np.ndarray
    periods: int
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    R: np.ndarray

    @property
    def max_error_final(self) -> float:
        return float(np.max(np.abs(self.error_final))) if self.error_final.size else 0.0


@dataclass(frozen=True)
class ClosedLoopReport:
    """The prediction and the threshold and time-scheduled closed-loop runs."""

    spec: ControllerSpec
    period: float
    substeps: int
    perturbation: dict
    threshold: ClosedLoopRun
    time_scheduled: ClosedLoopRun


def parse_perturbation(text: str | None, model) -> dict[str, float]:
    """``"M=+10%,J=-5%"`` -> {"M": 1.1, "J": 0.95}; one-line errors naming the entry."""
    if not text:
        return {}
    factors: dict[str, float] = {}
    for item in text.split(","):
        match = _PERTURBATION.match(item)
        if match is None:
            raise ClosedLoopError(f"--perturb {item.strip()!r}: expected name=+N% or name=-N%, e.g. M=+10%")
        name, percent = match.group(1), float(match.group(2))
        if name not in model.parameters:
            known = ", ".join(sorted(model.parameters)) or "none"
            raise ClosedLoopError(f"--perturb {name}: not a parameter of model {model.name} (parameters: {known})")
        factor = 1.0 + percent / 100.0
        if not (math.isfinite(factor) and factor > 0):
            raise ClosedLoopError(f"--perturb {item.strip()}: the factor 1 + N/100 must be finite and > 0")
        factors[name] = factor
    return factors


def perturbed_model(model, factors: dict[str, float]):
    """The plant: ``model`` with each named parameter multiplied by its factor."""
    params = {k: float(v) * factors.get(k, 1.0) for k, v in model.parameters.items()}
    return replace(model, parameters=params)


class _IO(ctypes.Structure):
    _D = ctypes.POINTER(ctypes.c_double)
    _fields_ = [("period", ctypes.c_double), ("t_max", ctypes.c_double), ("substeps", ctypes.c_int),
                ("time_scheduled", ctypes.c_int), ("q0", _D), ("max_samples", ctypes.c_int),
                ("sample_t", _D), ("sample_q", _D), ("sample_qdot", _D), ("sample_R", _D),
                ("status", ctypes.c_int), ("n_samples", ctypes.c_int), ("periods", ctypes.c_int),
                ("t_end", ctypes.c_double), ("final", _D), ("t_stopped", _D)]


def closedloop_library(compiled, spec: ControllerSpec, plant) -> ctypes.CDLL:
    """Build (or reuse, verified) the closed-loop library of ``spec`` with ``plant`` (a
    CompiledModel of the same coordinates, e.g. with perturbed parameters)."""
    from ._templating import render_template
    from .build import compile_standalone

    files = controller_sources(compiled, spec)
    fd = plant.functions.forward_dynamics
    for suffix in (".c", ".h"):
        fname = f"{plant.model.name}_casadi{suffix}"
        files[fname] = plant.sources.files[fname]
    name = compiled.model.name
    files[f"{name}_closedloop.c"] = render_template(CLOSEDLOOP_TEMPLATE, {
        "name": name, "NAME": name.upper(), "plant_function": fd.name(),
        "plant_header": f"{plant.model.name}_casadi.h",
        "plant_sz_iw": int(fd.sz_iw()), "plant_sz_w": int(fd.sz_w())})
    return compile_standalone(files, f"{name}-closedloop", CFLAGS)


def _run(lib, spec: ControllerSpec, q0, period: float, substeps: int, t_max: float,
         time_scheduled: bool) -> ClosedLoopRun:
    n = len(q0)
    capacity = int(t_max / period) + 2
    t = np.zeros(capacity)
    q, qd, R = (np.zeros((capacity, n)) for _ in range(3))
    final, t_stopped = np.zeros(n), np.zeros(n)
    q0 = np.ascontiguousarray(q0, dtype=float)
    ptr = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))  # noqa: E731
    io = _IO(period=period, t_max=t_max, substeps=substeps, time_scheduled=int(time_scheduled),
             q0=ptr(q0), max_samples=capacity, sample_t=ptr(t), sample_q=ptr(q), sample_qdot=ptr(qd),
             sample_R=ptr(R), final=ptr(final), t_stopped=ptr(t_stopped))
    code = lib.dyngen_closedloop(ctypes.byref(io))
    if code == -100:
        raise ClosedLoopError("the closed-loop driver rejected its settings")
    status = _STATUS_OF_CODE.get(code, ClosedLoopStatus.T_MAX)
    m = io.n_samples
    moved = np.asarray(spec.t_stop) >= 0.0  # joints with travel (zero-travel joints never stop)
    if status is not ClosedLoopStatus.DONE:
        T = math.inf
    else:
        T = float(np.max(t_stopped[moved])) if moved.any() else 0.0
    return ClosedLoopRun(policy="time_scheduled" if time_scheduled else "threshold", status=status, T=T,
                         final=final.copy(), error_T=T - spec.T, error_final=final - np.asarray(spec.final),
                         periods=int(io.periods), t=t[:m].copy(), q=q[:m].copy(), qdot=qd[:m].copy(),
                         R=R[:m].copy())


def closedloop(compiled, control, *, config: ClosedLoopConfig = ClosedLoopConfig(),
               perturbation: dict[str, float] | None = None, plant=None) -> ClosedLoopReport:
    """Run the exported controller of ``control`` in the loop with the (perturbed) plant.

    Parameters
    ----------
    compiled : CompiledModel
        The controller's model and task.
    control : PControl
        The P-control to export (e.g. the P0-control).
    config : ClosedLoopConfig
        Control period and plant integration.
    perturbation : dict, optional
        Parameter name -> factor applied to the plant only (see :func:`parse_perturbation`).
    plant : CompiledModel, optional
        A ready plant with the same coordinates; by default ``compiled`` itself, or the
        perturbed model when ``perturbation`` is given.

    Returns
    -------
    ClosedLoopReport
        The threshold and the time-scheduled runs, each against the prediction.
    """
    from .build import build_model

    spec = controller_spec(compiled, control)
    perturbation = dict(perturbation or {})
    if plant is None:
        plant = build_model(perturbed_model(compiled.model, perturbation)) if perturbation else compiled
    lib = closedloop_library(compiled, spec, plant)
    if lib.dyngen_closedloop_nq() != compiled.model.n:
        raise ClosedLoopError("the closed-loop library does not match the model; clear the cache")
    lib.dyngen_closedloop.restype = ctypes.c_int
    t_max = config.t_max or 3.0 * spec.T + 1.0
    substeps = config.steps_per_period()
    runs = [_run(lib, spec, compiled.model.task.start, config.period, substeps, t_max, ts) for ts in (False, True)]
    return ClosedLoopReport(spec=spec, period=config.period, substeps=substeps, perturbation=perturbation,
                            threshold=runs[0], time_scheduled=runs[1])


def step_time_ns(compiled, control, *, reps: int = 200_000) -> float:
    """ns per ``<model>_pcontrol_step`` call (holding force included), timed in C at the
    state of the predicted motion at T/2."""
    from .simulate import Simulator

    spec = controller_spec(compiled, control)
    lib = closedloop_library(compiled, spec, compiled)
    mid = Simulator(compiled).run(control, sample_times=np.array([0.5 * spec.T])).trajectory
    q = np.ascontiguousarray(mid.q[0])
    qd = np.ascontiguousarray(mid.qdot[0])
    lib.dyngen_pcontrol_step_ns.restype = ctypes.c_double
    lib.dyngen_pcontrol_step_ns.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double),
                                            ctypes.c_longlong]
    return float(lib.dyngen_pcontrol_step_ns(q.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                                             qd.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), reps))


def report_json(rep: ClosedLoopReport, model) -> dict:
    """JSON document of ``dyngen closedloop``."""
    def run(r: ClosedLoopRun) -> dict:
        return {"status": r.status.name.lower(), "message": r.status.value, "T": r.T, "final": r.final,
                "error_T": r.error_T, "error_final": r.error_final, "max_error_final": r.max_error_final,
                "periods": r.periods}
    return {"model": model.name, "period": rep.period, "substeps": rep.substeps,
            "perturb": {k: v - 1.0 for k, v in rep.perturbation.items()},
            "predicted": {"T": rep.spec.T, "final": list(rep.spec.final), "order": [k + 1 for k in rep.spec.order],
                          "start": list(rep.spec.start_values), "switch": list(rep.spec.switch_values)},
            "threshold": run(rep.threshold), "time_scheduled": run(rep.time_scheduled)}
