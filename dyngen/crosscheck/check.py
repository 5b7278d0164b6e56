"""The cross-check of one P-control: the fixed-structure and the free NLP beside it."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import CrosscheckError
from ..functions import ModelFunctions
from ..model import ManipulatorModel
from ..simulate import PControl, SimulationResult
from .config import CrosscheckConfig
from .fixed import solve_fixed_structure
from .free import ControlSwitches, control_switches, solve_free
from .ipopt import NlpResult
from .report import CrosscheckReport, relative_difference
from .structure import structure_from_events

__all__ = ["crosscheck"]


def crosscheck(model: ManipulatorModel, functions: ModelFunctions, p0: PControl | None,
               p0_result: SimulationResult | None, *,
               config: CrosscheckConfig = CrosscheckConfig()) -> CrosscheckReport:
    """Cross-check a P-control (normally the P0-control) by direct optimization.

    Solves the fixed-structure NLP from the events of ``p0_result`` (start and switching
    values free; also with the start values fixed when ``config.solve_fixed_start``) and
    the free time-optimal NLP, initialized from the P-control motion. Without a P-control
    (``p0`` None) or without a successful simulation of it, the fixed part is None with a
    reason and the free problem starts from a straight-line guess. A task with no moving
    joint (start == target) needs no NLP: every T is 0 with the status ``NO_MOTION``.
    """
    T_sh = reason = None
    if p0 is None:
        reason = "no P-control exists for the task"
    elif p0_result is None:
        reason = "no simulation of the P-control was given"
    elif not p0_result.success:
        reason = f"the P-control simulation failed: {p0_result.message}"
    else:
        T_sh = float(p0_result.T)
    if not np.any(np.asarray(model.task.signs) != 0):
        fixed = NlpResult.no_motion("fixed") if T_sh is not None else None
        free = solve_free(model, functions, config=config) if config.free else None
        return _report(model, T_sh, fixed, None, free, (), reason)
    fixed = fixed_start = None
    if T_sh is not None:
        fixed, fixed_start, reason = _fixed(model, functions, p0, p0_result, config)
    free = None
    switches: tuple[ControlSwitches, ...] = ()
    if config.free:
        guess = None
        if fixed is not None and fixed.success:
            guess = fixed.trajectory
        elif p0_result is not None and p0_result.success and p0_result.trajectory is not None:
            guess = p0_result.trajectory
        free = solve_free(model, functions, guess=guess, config=config)
        switches = control_switches(model, free, config.bang_tol)
    return _report(model, T_sh, fixed, fixed_start, free, switches, reason)


def _fixed(model: ManipulatorModel, functions: ModelFunctions, p0: PControl,
           p0_result: SimulationResult, config: CrosscheckConfig):
    """(fixed, fixed_start, reason): the fixed-structure NLPs of the P-control's events."""
    try:
        structure = structure_from_events(model, p0_result.events, p0.order,
                                          config.event_time_tol)
    except CrosscheckError as exc:
        return None, None, f"no switching structure: {exc}"
    fixed = solve_fixed_structure(model, functions, structure, config=config, name="fixed")
    fixed_start = None
    if config.solve_fixed_start and len(p0.order) > 1:
        fixed_start = solve_fixed_structure(model, functions, structure,
                                            start_values=p0.start_values, config=config,
                                            name="fixed_start")
        if not fixed_start.success and fixed.success:
            # again from the free-start optimum (the same order of events)
            retry = solve_fixed_structure(model, functions, structure,
                                          start_values=p0.start_values, config=config,
                                          name="fixed_start", guess=fixed)
            fixed_start = replace(retry, iterations=retry.iterations + fixed_start.iterations,
                                  solve_time=retry.solve_time + fixed_start.solve_time)
    return fixed, fixed_start, None


def _report(model: ManipulatorModel, T_sh: float | None, fixed: NlpResult | None,
            fixed_start: NlpResult | None, free: NlpResult | None,
            switches: tuple[ControlSwitches, ...], reason: str | None) -> CrosscheckReport:
    def T(res: NlpResult | None) -> float | None:
        return None if res is None else res.T

    gap = relative_difference(T(free), T_sh)
    if gap is not None and T_sh:
        gap = 100.0 * (T_sh - T(free)) / T_sh  # percent of T_P0
    return CrosscheckReport(model.name, T_sh, fixed, free, reason,
                            relative_difference(T(fixed), T_sh), gap, switches,
                            fixed_start, relative_difference(T(fixed_start), T_sh))
