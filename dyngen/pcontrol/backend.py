"""The simulator protocol: what every simulator backend provides, and the registry.

A backend simulates P-control motions of one model with one :class:`SimulateConfig`.
Implementations: ``compiled`` (:class:`dyngen.simulate.CompiledSimulator`, the generated C,
one call per simulation) and ``reference`` (:class:`dyngen.reference.ReferenceSimulator`,
scipy). ``Simulator(compiled, config)`` returns the backend that ``config.backend`` names,
or, by default, the compiled one when the model has a library and the reference otherwise
(with one warning per process).

Contract for implementers (in the manner of scipy's ``OdeSolver``):

1. Subclass :class:`Simulator` and add the class to :data:`BACKENDS` (as "module:Class").
2. ``__init__(self, compiled, config)`` takes a :class:`~dyngen.build.CompiledModel`
   (``model``, ``library``, ``functions``, ``eom``) and a :class:`SimulateConfig`; it may
   raise :class:`~dyngen.errors.SimulationError` if it cannot run the model. It sets
   ``self.model``, ``self.config`` and ``self.n``.
3. ``final(order, start_values, switch_values) -> FinalState`` is the hot path of shooting:
   no validation (the caller validated the order and start values once), no allocation
   that scales with the motion. ``F`` and ``t_stop`` may be views of buffers that the next
   call overwrites. ``status`` is a :class:`SimulationStatus`; F and T are those of a
   complete motion exactly when ``FinalState.complete``.
4. ``run(control, sample_times=None) -> SimulationResult`` validates ``control`` with
   :func:`~dyngen.pcontrol.validate_control` and the sample times, then returns the full
   result (events, holding forces, counters, and the trajectory sampled at
   ``sample_times`` from the dense output).
5. Optionally, a backend solves a whole shooting problem in one call: register a shooter
   class (``__init__(simulator)``, ``solve(...)`` as :class:`dyngen.cshoot.CompiledShooter`)
   for the simulator class in :data:`SHOOTERS`; :meth:`Simulator.shooter` finds it, and
   :func:`dyngen.shoot.shoot` uses it instead of its Python loop over ``final``. It must
   give the Python loop's statuses, iterates and counts (tests/test_shoot_c.py).
6. Both follow DESIGN.md section 2 (:mod:`dyngen.pcontrol.semantics`): the relay forces,
   the start rules, the events of :mod:`dyngen.pcontrol.events`, ``moving`` = sign_i for
   the moving joints and 0 for held ones, and the statuses' causes. Two backends given the
   same control agree on status, F, T and the event times to the integrator's accuracy
   (tests/test_simulate_backends.py runs every test over every backend).
"""
from __future__ import annotations

import abc
import importlib
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import SimulationError
from .integrators import DEFAULT_METHOD, INTEGRATORS
from .types import FinalState, PControl, SimulationResult

#: Backend name -> "module:Class".
BACKENDS: dict[str, str] = {
    "compiled": "dyngen.simulate:CompiledSimulator",
    "reference": "dyngen.reference:ReferenceSimulator",
}
#: Simulator class ("module:Class") -> "module:Class" of its native shooting solver.
SHOOTERS: dict[str, str] = {
    "dyngen.simulate:CompiledSimulator": "dyngen.cshoot:CompiledShooter",
}
_WARNED: list[bool] = []  # the no-library fallback warns once per process


@dataclass(frozen=True)
class SimulateConfig:
    """Integrator settings.

    ``method``: the integrator (a key of :data:`~dyngen.pcontrol.integrators.INTEGRATORS`;
    only ``"dop853"`` now); ``rtol``, ``atol``: its tolerances; ``t_max``: the time horizon
    (s); ``max_steps``: the step budget; ``event_tol``: event location tolerance (s);
    ``backend``: a key of :data:`BACKENDS`, or None for compiled-with-fallback.
    """

    rtol: float = 1e-10
    atol: float = 1e-10
    t_max: float = 100.0
    max_steps: int = 200_000
    event_tol: float = 1e-13
    method: str = DEFAULT_METHOD
    backend: str | None = None

    def __post_init__(self):
        problems = [f"`{k}` must be a finite number > 0, got {getattr(self, k)!r}"
                    for k in ("rtol", "atol", "t_max", "max_steps", "event_tol")
                    if not (isinstance(getattr(self, k), (int, float)) and not isinstance(getattr(self, k), bool)
                            and 0 < getattr(self, k) < math.inf)]
        if not problems and self.rtol < 1e-15:
            problems.append(f"`rtol` = {self.rtol} is below the floating-point resolution (use >= 1e-15)")
        if self.method not in INTEGRATORS:
            problems.append(f"`method` {self.method!r} is unknown (choose from {', '.join(INTEGRATORS)})")
        if self.backend is not None and self.backend not in BACKENDS:
            problems.append(f"`backend` {self.backend!r} is unknown (choose from {', '.join(BACKENDS)})")
        if problems:
            raise SimulationError("; ".join(problems))


def _load(target: str):
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def backend_class(name: str) -> type[Simulator]:
    """The class registered as ``name`` in :data:`BACKENDS`."""
    return _load(BACKENDS[name])


def select_backend(compiled: Any, config: SimulateConfig) -> str:
    """``config.backend``, or ``compiled`` if the model has a library, else ``reference``
    (warning once per process that the slow fallback is used)."""
    if config.backend is not None:
        return config.backend
    if getattr(compiled, "library", None) is not None:
        return "compiled"
    if not _WARNED:
        _WARNED.append(True)
        warnings.warn("no compiled simulator library: using the slow pure-Python reference "
                      "simulator", RuntimeWarning, stacklevel=4)
    return "reference"


class Simulator(abc.ABC):
    """A simulator backend (module docstring: the contract).

    ``Simulator(compiled, config)`` called on this base class returns an instance of the
    selected backend (:func:`select_backend`), as ``pathlib.Path`` returns a ``PosixPath``.
    """

    model: Any
    config: SimulateConfig
    n: int

    def __new__(cls, compiled: Any = None, config: SimulateConfig = SimulateConfig(), *args, **kwargs):
        if cls is Simulator:
            cls = backend_class(select_backend(compiled, config))
        return super().__new__(cls)

    def shooter(self) -> Any | None:
        """The native shooting solver of this backend (:data:`SHOOTERS`), built once per
        simulator, or None: shooting then loops over :meth:`final` in Python."""
        try:
            return self.__dict__["_shooter"]
        except KeyError:
            pass
        cls = type(self)
        target = SHOOTERS.get(f"{cls.__module__}:{cls.__qualname__}")
        shooter = _load(target)(self) if target is not None else None
        self.__dict__["_shooter"] = shooter
        return shooter

    @abc.abstractmethod
    def final(self, order, start_values, switch_values) -> FinalState:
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
        FinalState
            status, F (n,), T (s), t_stop (n,); F and t_stop may be overwritten by the
            next call.
        """

    @abc.abstractmethod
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


def validate_samples(sample_times) -> np.ndarray | None:
    """``sample_times`` as a float array (None stays None).

    Raises
    ------
    SimulationError
        Not finite, negative or decreasing.
    """
    if sample_times is None:
        return None
    ts = np.ascontiguousarray(sample_times, dtype=float).ravel()
    if not np.all(np.isfinite(ts)) or np.any(ts < 0.0) or np.any(np.diff(ts) < 0.0):
        raise SimulationError("`sample_times` must be finite, >= 0 and nondecreasing")
    return ts
