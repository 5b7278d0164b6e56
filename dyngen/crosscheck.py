"""Cross-check of the P-control synthesis by direct optimization (CasADi + IPOPT).

Two NLPs, independent of the shooting route of eq. (8):

1. **Fixed switching structure.** The ordered events (start / switch / stop) of a P-control
   cut the motion into phases; in every phase each joint has a mode: held (waiting before
   its start, or stopped), regime I (R_i = upper if sign_i > 0 else lower) or regime II (the
   opposite bound). Decision variables are the phase durations (>= 0) and the states at the
   phase boundaries (multiple shooting, one shooting interval per phase). Each phase is
   integrated with K fixed RK4 substeps of the held dynamics (held joints: qddot_i = 0 and
   R_i = the holding force). Constraints: continuity, qdot_i = 0 at the stop of joint i,
   q = q^f at the end, holding forces inside the bounds at every RK4 node of a held phase,
   position limits (if any) and sign_i qdot_i >= 0 (eq. 4) of the moving joints at every
   node and phase boundary, zero duration between a stop and a start "at that stop"
   (docs/DESIGN.md section 2). Start and switching values are free by default
   (a start or a switch is only a change of mode), so the optimum is the best P-control
   with this event sequence: the P0 time of the order. With the start values fixed the NLP
   is the shooting equation F(q^s) = q^f; with start and switching values fixed it is a
   plain simulation of the P-control (no terminal position constraint). The objective is
   the total time T = sum of the durations. The RK4 error of T is estimated by solving
   again with 2K substeps (warm started) and comparing (Richardson, fourth order): the
   reported T is the 2K solution, ``discretization_error`` is |T_2K - T_K| / 15.
   Where two consecutive events coincide at the optimum (the optimum of T = max t_i^f is
   typically where the last joints stop together), their order is exchanged and the NLP
   solved again; the better event order is kept.

2. **Free time-optimal problem.** Controls anywhere inside the bounds, piecewise constant
   on N uniform intervals of a free final time T, all joints free to move from t = 0,
   direct multiple shooting with S RK4 substeps per interval on the forward dynamics.
   Variables: T, the states at the N+1 grid points and the N scaled controls. Position
   limits are bounds on the grid states. The initial guess is the P-control motion (the
   fixed-structure NLP's trajectory, or the simulation's) when available, else a smooth
   straight-line motion. The error of T is dominated by the piecewise-constant control
   (about first order in 1/N; about 4e-6 relative on polar with N = 200); it is
   estimated as |T_{N/2} - T_N| by a second solve with N/2 intervals.

IPOPT runs with exact bounds (``bound_relax_factor`` 0, so durations are never slightly
negative), ``tol`` 1e-10 and no printing.

A failed IPOPT solve is reported as a status with IPOPT's message, never as a number:
``NlpResult.T`` is None unless IPOPT succeeded.

Joints are 0-based in this module.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from .errors import CrosscheckError
from .functions import ModelFunctions
from .model import ManipulatorModel
from .simulate import Event, PControl, SimulationResult, Trajectory

__all__ = [
    "CrosscheckConfig",
    "Phase",
    "SwitchingStructure",
    "NlpResult",
    "ControlSwitches",
    "CrosscheckReport",
    "structure_from_events",
    "solve_fixed_structure",
    "solve_free",
    "control_switches",
    "crosscheck",
    "plot_crosscheck",
]

# Joint modes inside a phase.
HELD = "held"          # waiting before its start or stopped (qddot = 0, R = holding force)
REGIME_I = "I"         # R = upper if sign > 0 else lower
REGIME_II = "II"       # the opposite bound


@dataclass(frozen=True)
class CrosscheckConfig:
    """Settings of both NLPs.

    ``substeps``: RK4 substeps K per phase of the fixed-structure NLP; ``refine``: solve
    again with 2K substeps to estimate the discretization error. ``intervals``: control
    intervals N of the free NLP, ``free_substeps``: RK4 substeps per interval;
    ``free_refine``: also solve with N/2 intervals, |T_{N/2} - T_N| estimates the error.
    ``event_time_tol``: events closer than this (s) to t = 0 define the initial modes.
    ``solve_fixed_start``: also solve the fixed-structure NLP with the start values fixed
    to the P-control's (the shooting equation; its T should equal the shooting T).
    ``tol``/``max_iter``/``print_level``/``ipopt_options``: passed to IPOPT.
    """

    substeps: int = 40
    refine: bool = True
    intervals: int = 200
    free_substeps: int = 2
    free: bool = True
    free_refine: bool = True
    solve_fixed_start: bool = True
    holding_constraints: bool = True
    event_time_tol: float = 1e-9
    tol: float = 1e-10
    max_iter: int = 3000
    print_level: int = 0
    max_swaps: int = 6
    swap_window: float = 0.02
    ipopt_options: Mapping[str, Any] = field(default_factory=dict)
    bang_tol: float = 0.02  # relative distance to a bound counted as "at the bound"


@dataclass(frozen=True)
class Phase:
    """One phase of a fixed switching structure: a mode per joint (``held``, ``I``,
    ``II``), the event ``(joint, kind)`` that ends it and a duration guess (s)."""

    modes: tuple[str, ...]
    end_event: tuple[int, str]
    duration_guess: float

    def moving(self) -> np.ndarray:
        return np.array([0.0 if m == HELD else 1.0 for m in self.modes])

    def forces(self, model: ManipulatorModel) -> np.ndarray:
        """The relay force of each moving joint (0 for held joints)."""
        signs = model.task.signs
        up = np.asarray(model.bounds.upper, float)
        lo = np.asarray(model.bounds.lower, float)
        R = np.zeros(model.n)
        for i, m in enumerate(self.modes):
            if m == REGIME_I:
                R[i] = up[i] if signs[i] > 0 else lo[i]
            elif m == REGIME_II:
                R[i] = lo[i] if signs[i] > 0 else up[i]
        return R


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


@dataclass(frozen=True)
class NlpResult:
    """Outcome of one NLP solve.

    ``T`` (s) is None unless IPOPT succeeded; ``status`` is IPOPT's return status,
    ``message`` a one-line explanation. ``trajectory`` is the optimal motion (t, q, qdot,
    R), ``discretization_error`` an estimate of the error of T (s) where computed.
    ``phase_durations`` (fixed structure) or ``controls`` (free NLP, shape (N, n)) give
    the optimal variables; ``last_iterate_T`` is the objective at the last iterate (a
    diagnostic, also of a failed solve).
    """

    name: str
    T: float | None
    status: str
    success: bool
    iterations: int
    solve_time: float
    message: str
    trajectory: Trajectory | None = None
    discretization_error: float | None = None
    T_coarse: float | None = None
    phase_durations: np.ndarray | None = None
    event_values: tuple[tuple[int, str, float], ...] = ()
    controls: np.ndarray | None = None
    max_constraint_violation: float | None = None
    last_iterate_T: float | None = None
    discretization: str = ""
    variables: np.ndarray | None = None  # the optimal NLP variable vector (warm starts)
    sequence: tuple[tuple[int, str], ...] = ()  # event order of the fixed structure
    swaps: int = 0  # event-order exchanges tried (fixed structure)

    def stats(self) -> dict[str, Any]:
        d = {"status": self.status, "success": self.success, "iterations": self.iterations,
             "solve_time": self.solve_time, "T": self.T, "message": self.message,
             "discretization": self.discretization}
        if self.discretization_error is not None:
            d["discretization_error"] = self.discretization_error
        return d


@dataclass(frozen=True)
class ControlSwitches:
    """Switching structure of one control of the free optimum.

    Each interval is labelled upper / lower bound (within ``bang_tol`` of the range) or
    interior. ``sign_changes``: switches between the two bounds (interior intervals in
    between are skipped), at ``switch_times`` (s); ``interior_arcs``: time spans (s) of runs
    of at least 3 interior intervals (singular or state-constrained arcs);
    ``fraction_at_bounds``; ``bang_bang``: no interior arc.
    """

    joint: int
    sign_changes: int
    switch_times: tuple[float, ...]
    fraction_at_bounds: float
    bang_bang: bool
    interior_arcs: tuple[tuple[float, float], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"joint": self.joint + 1, "sign_changes": self.sign_changes,
                "switch_times": list(self.switch_times),
                "fraction_at_bounds": self.fraction_at_bounds, "bang_bang": self.bang_bang,
                "interior_arcs": [list(a) for a in self.interior_arcs]}


@dataclass(frozen=True)
class CrosscheckReport:
    """Both cross-checks of one P-control.

    ``T_shooting``: the P-control's T from the simulation (None without a P-control);
    ``fixed``: the fixed-structure NLP with free start and switching values (None with
    ``fixed_reason``); ``fixed_start``: the same with the start values fixed;
    ``rel_diff_fixed`` = (T_fixed - T_shooting) / T_shooting; ``gap_free_percent`` =
    100 (T_P0 - T_free) / T_P0 with T_P0 = T_shooting; ``control_switches`` of the free
    optimum.
    """

    model: str
    T_shooting: float | None
    fixed: NlpResult | None
    free: NlpResult | None
    fixed_reason: str | None
    rel_diff_fixed: float | None
    gap_free_percent: float | None
    control_switches: tuple[ControlSwitches, ...]
    fixed_start: NlpResult | None = None
    rel_diff_fixed_start: float | None = None

    @property
    def T_nlp_fixed(self) -> float | None:
        return None if self.fixed is None else self.fixed.T

    @property
    def T_free(self) -> float | None:
        return None if self.free is None else self.free.T

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "model": self.model,
            "T_shooting": self.T_shooting,
            "T_nlp_fixed": self.T_nlp_fixed,
            "T_free": self.T_free,
            "rel_diff_fixed": self.rel_diff_fixed,
            "gap_free_percent": self.gap_free_percent,
            "fixed": None if self.fixed is None else self.fixed.stats(),
            "free": None if self.free is None else self.free.stats(),
            "control_switches": [c.to_dict() for c in self.control_switches],
        }
        if self.fixed is not None and self.fixed.event_values:
            d["fixed"]["events"] = [{"joint": j + 1, "kind": k, "value": v}
                                    for j, k, v in self.fixed.event_values]
        if self.fixed_start is not None:
            d["T_nlp_fixed_start"] = self.fixed_start.T
            d["rel_diff_fixed_start"] = self.rel_diff_fixed_start
            d["fixed_start"] = self.fixed_start.stats()
        for key, res in (("fixed", self.fixed), ("fixed_start", self.fixed_start)):
            if res is not None and d.get(key) is not None:
                d[key]["sequence"] = [{"joint": j + 1, "kind": k} for j, k in res.sequence]
                d[key]["swaps"] = res.swaps
        if self.fixed_reason is not None:
            d["reason"] = self.fixed_reason
        return d

    def to_json(self, **kwargs: Any) -> str:
        return json.dumps(_jsonable(self.to_dict()), **kwargs)


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


# ---------------------------------------------------------------------------------------
# IPOPT utilities
# ---------------------------------------------------------------------------------------

def _ipopt_opts(config: CrosscheckConfig) -> dict[str, Any]:
    opts: dict[str, Any] = {
        "ipopt.print_level": int(config.print_level),
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.tol": float(config.tol),
        "ipopt.max_iter": int(config.max_iter),
        "ipopt.mu_strategy": "adaptive",
        "ipopt.honor_original_bounds": "yes",
        "ipopt.bound_relax_factor": 0.0,  # exact bounds: durations >= 0 are structural
    }
    for k, v in config.ipopt_options.items():
        opts[k if "." in k or k in ("print_time", "expand") else f"ipopt.{k}"] = v
    return opts


def _solve(solver: ca.Function, args: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any], float]:
    t0 = time.perf_counter()
    try:
        sol = solver(**args)
    except RuntimeError as exc:  # evaluation errors (NaN in the dynamics etc.)
        elapsed = time.perf_counter() - t0
        try:
            stats = dict(solver.stats())
        except RuntimeError:
            stats = {}
        stats.setdefault("return_status", f"Error: {str(exc).strip().splitlines()[-1]}")
        stats["success"] = False
        return {}, stats, elapsed
    elapsed = time.perf_counter() - t0
    return sol, dict(solver.stats()), elapsed


_MESSAGES = {
    "Solve_Succeeded": "IPOPT found an optimal point",
    "Solved_To_Acceptable_Level": "IPOPT converged to the acceptable tolerance only",
    "Maximum_Iterations_Exceeded": "IPOPT reached max_iter before converging",
    "Infeasible_Problem_Detected": "IPOPT found the constraints locally infeasible",
    "Restoration_Failed": "IPOPT's feasibility restoration failed",
    "Maximum_CpuTime_Exceeded": "IPOPT reached its time limit",
    "Invalid_Number_Detected": "a function evaluation returned NaN or Inf",
}


def _message(status: str, success: bool, name: str) -> str:
    text = _MESSAGES.get(status, f"IPOPT returned {status}")
    return f"{name}: {text} ({status})" if not success or status != "Solve_Succeeded" else text


def _constraint_violation(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> float:
    if g.size == 0:
        return 0.0
    v = np.maximum(lbg - g, 0.0) + np.maximum(g - ubg, 0.0)
    return float(np.max(v))


# ---------------------------------------------------------------------------------------
# Fixed switching structure NLP
# ---------------------------------------------------------------------------------------

def _held_step(functions: ModelFunctions, n: int, K: int) -> ca.Function:
    """One RK4 substep of the held dynamics as an SX function, mapped K times.

    step(x, h, R, moving) -> (x_next, R_full(x), qddot(x)); the map accumulates x.
    """
    x = ca.SX.sym("x", 2 * n)
    h = ca.SX.sym("h")
    R = ca.SX.sym("R", n)
    mv = ca.SX.sym("moving", n)

    def f(xx: ca.SX) -> tuple[ca.SX, ca.SX]:
        qdd, Rf, _ = functions.held_dynamics(xx[:n], xx[n:], R, mv)
        return ca.vertcat(xx[n:] * mv, qdd), Rf

    k1, Rf = f(x)
    k2, _ = f(x + h / 2 * k1)
    k3, _ = f(x + h / 2 * k2)
    k4, _ = f(x + h * k3)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("held_rk4_step", [x, h, R, mv], [x_next, Rf])
    return step.mapaccum("held_rk4_phase", K)


def solve_fixed_structure(model: ManipulatorModel, functions: ModelFunctions,
                          structure: SwitchingStructure, *,
                          start_values: Sequence[float] | None = None,
                          switch_values: Sequence[float] | None = None,
                          config: CrosscheckConfig = CrosscheckConfig(),
                          name: str = "fixed",
                          guess: NlpResult | None = None) -> NlpResult:
    """Solve the fixed-switching-structure NLP (module docstring, part 1).

    ``guess``: a solved fixed-structure result to start from (its event sequence and
    optimal variables replace the structure's guesses).

    ``start_values`` (as in :class:`PControl`, one per consecutive pair of ``order``) fix
    the start conditions q[order[k]] = start_values[k] at the start of joint order[k+1]
    (not imposed where that start comes after the stop of order[k]: a start at the stop);
    ``switch_values`` (one per joint) fix q_i = q_i^s at the switch of joint i. With both
    given, the terminal position constraint is dropped (the NLP is a simulation).

    Event order: when two consecutive events coincide at the optimum (a phase of zero
    duration), the order of these two events is exchanged and the NLP solved again; the
    better structure is kept (up to ``config.max_swaps`` exchanges). When the NLP is
    infeasible, exchanges of events closer than ``config.swap_window`` * T in the initial
    guess are tried. The result's ``sequence`` is the event order used.
    With ``config.refine`` the final structure is solved again with 2K substeps.
    """
    K = int(config.substeps)
    if K < 1:
        raise CrosscheckError("substeps must be >= 1")
    args = (model, functions)
    kw = {"start_values": start_values, "switch_values": switch_values, "config": config,
          "name": name}
    if guess is not None and guess.success and guess.variables is not None:
        structure = _structure_from_result(structure, guess, model.n)
    best_s = structure
    best = _solve_fixed_once(*args, best_s, K, guess=guess, **kw)
    iters, elapsed = best.iterations, best.solve_time
    tried = {structure.sequence}
    swaps = 0
    fix_all = start_values is not None and switch_values is not None
    while swaps < config.max_swaps and not fix_all:
        if best.success:
            H = best.phase_durations
            cands = [a for a in range(len(H) - 1) if H[a + 1] <= 1e-7 * max(best.T, 1e-12)]
        else:
            t = np.asarray(best_s.event_times)
            cands = [a for a in range(len(t) - 1)
                     if t[a + 1] - t[a] <= config.swap_window * max(t[-1], 1e-12)]
        improved = False
        for a in cands:
            cand = best_s.swapped(a)
            if cand is None or cand.sequence in tried:
                continue
            if start_values is not None and _changes_start_at_stop(best_s, cand):
                continue
            tried.add(cand.sequence)
            res = _solve_fixed_once(*args, cand, K, guess=best if best.success else None, **kw)
            iters += res.iterations
            elapsed += res.solve_time
            swaps += 1
            if res.success and (not best.success or res.T < best.T - 1e-9 * best.T):
                best, best_s, improved = res, cand, True
                break
            if swaps >= config.max_swaps:
                break
        if not improved:
            break
    if config.refine and best.success:
        fine = _solve_fixed_once(*args, best_s, 2 * K, guess=best, **kw)
        iters += fine.iterations
        elapsed += fine.solve_time
        if fine.success:
            err = abs(fine.T - best.T) / 15.0
            best = replace(fine, discretization_error=err, T_coarse=best.T,
                           discretization=f"RK4, {2 * K} substeps per phase (error estimated "
                                          f"against {K} substeps, Richardson)")
        else:
            best = fine
    return replace(best, iterations=iters, solve_time=elapsed, swaps=swaps)


def _structure_from_result(structure: SwitchingStructure, res: NlpResult,
                           n: int) -> SwitchingStructure:
    P = len(res.sequence)
    H = res.variables[:P]
    X = res.variables[P:].reshape(P, 2 * n)
    return replace(structure, sequence=tuple(res.sequence),
                   event_times=tuple(np.cumsum(H).tolist()),
                   boundary_guess=tuple(X[j].copy() for j in range(P)))


def _changes_start_at_stop(a: SwitchingStructure, b: SwitchingStructure) -> bool:
    return a.zero_phases() != b.zero_phases()


def _solve_fixed_once(model: ManipulatorModel, functions: ModelFunctions,
                      structure: SwitchingStructure, K: int, *,
                      start_values: Sequence[float] | None,
                      switch_values: Sequence[float] | None,
                      config: CrosscheckConfig, name: str,
                      guess: NlpResult | None) -> NlpResult:
    n = model.n
    phases = structure.phases
    P = len(phases)
    signs = model.task.signs
    moving_joints = [i for i in range(n) if signs[i] != 0]
    q0 = np.asarray(model.task.start, float)
    qf = np.asarray(model.task.target, float)
    up = np.asarray(model.bounds.upper, float)
    lo = np.asarray(model.bounds.lower, float)
    x0 = np.concatenate([q0, np.zeros(n)])
    fix_all = start_values is not None and switch_values is not None
    order = list(structure.order)

    phase_fn = _held_step(functions, n, K)

    H = ca.MX.sym("H", P)                   # phase durations
    Xb = ca.MX.sym("X", 2 * n, P)           # states at the ends of the phases
    g: list[ca.MX] = []
    lbg: list[float] = []
    ubg: list[float] = []

    def add(expr: ca.MX, lb: float | np.ndarray, ub: float | np.ndarray) -> None:
        m = expr.numel()
        g.append(ca.reshape(expr, m, 1))
        lbg.extend(np.broadcast_to(np.asarray(lb, float), (m,)).tolist())
        ubg.extend(np.broadcast_to(np.asarray(ub, float), (m,)).tolist())

    lim_lo = lim_hi = None
    if model.limits is not None:
        lim_lo = np.asarray(model.limits.lower, float)
        lim_hi = np.asarray(model.limits.upper, float)

    x_prev: ca.MX = ca.DM(x0)
    for j, ph in enumerate(phases):
        mv = ph.moving()
        R = ph.forces(model)
        hs = H[j] / K
        Xs, Rs = phase_fn(x_prev, ca.repmat(hs, 1, K), ca.repmat(ca.DM(R), 1, K),
                          ca.repmat(ca.DM(mv), 1, K))
        add(Xb[:, j] - Xs[:, K - 1], 0.0, 0.0)            # continuity
        if config.holding_constraints:
            for i in range(n):
                if mv[i] == 0.0:
                    add(Rs[i, :], lo[i], up[i])          # holding force at the RK4 nodes
        if K > 1:
            for i in range(n):
                if mv[i] == 1.0:  # eq. (4): sign_i qdot_i >= 0 at every RK4 node, not only at the ends
                    add(signs[i] * Xs[n + i, : K - 1], 0.0, np.inf)
                    if lim_lo is not None:
                        add(Xs[i, : K - 1], lim_lo[i], lim_hi[i])
        x_prev = Xb[:, j]

    # Event conditions.
    last = P - 1
    for i in moving_joints:
        jb = structure.index(i, "stop")
        if jb is None:
            raise CrosscheckError(f"joint {i + 1} has no stop event")
        add(Xb[n + i, jb], 0.0, 0.0)                        # stop: qdot_i = 0
    if not fix_all:
        for i in moving_joints:
            add(Xb[i, last], qf[i], qf[i])                  # q = q^f at the end
    if start_values is not None:
        if len(start_values) != len(order) - 1:
            raise CrosscheckError(f"{len(order) - 1} start values expected, got "
                                  f"{len(start_values)}")
        for k in range(len(order) - 1):
            prev, nxt = order[k], order[k + 1]
            jb = structure.index(nxt, "start")
            js = structure.index(prev, "stop")
            if jb is None or (js is not None and jb > js):
                continue  # simultaneous start at t = 0, or a start at the stop
            add(Xb[prev, jb], start_values[k], start_values[k])
    if switch_values is not None:
        for i in moving_joints:
            jb = structure.index(i, "switch")
            if jb is not None:
                add(Xb[i, jb], switch_values[i], switch_values[i])

    # Variable bounds: durations >= 0 (zero for a start at a stop), monotony (eq. 4) of
    # the velocities at the phase boundaries, position limits.
    h_ub = np.full(P, np.inf)
    h_ub[structure.zero_phases()] = 0.0
    lbx_X = np.full((2 * n, P), -np.inf)
    ubx_X = np.full((2 * n, P), np.inf)
    for i in moving_joints:
        if signs[i] > 0:
            lbx_X[n + i, :] = 0.0
        else:
            ubx_X[n + i, :] = 0.0
    if lim_lo is not None:
        lbx_X[:n, :] = lim_lo[:, None]
        ubx_X[:n, :] = lim_hi[:, None]

    w = ca.vertcat(H, ca.vec(Xb))
    G = ca.vertcat(*g)
    T_expr = ca.sum1(H)
    solver = ca.nlpsol(f"crosscheck_{name}", "ipopt", {"x": w, "f": T_expr, "g": G},
                       _ipopt_opts(config))

    if guess is not None and guess.variables is not None and guess.variables.size == P * (2 * n + 1):
        w0 = np.asarray(guess.variables, float)
    else:
        Xg = np.column_stack(structure.boundary_guess)
        Hg = np.array([p.duration_guess for p in phases])
        w0 = np.concatenate([Hg, Xg.T.reshape(-1)])
    lbx = np.concatenate([np.zeros(P), lbx_X.T.reshape(-1)])
    ubx = np.concatenate([h_ub, ubx_X.T.reshape(-1)])
    w0 = np.clip(w0, lbx, ubx)
    lbg_a, ubg_a = np.array(lbg), np.array(ubg)
    sol, stats, elapsed = _solve(solver, {"x0": w0, "lbx": lbx, "ubx": ubx,
                                          "lbg": lbg_a, "ubg": ubg_a})
    status = str(stats.get("return_status", "unknown"))
    success = bool(stats.get("success", False))
    iters = int(stats.get("iter_count", 0))
    disc = f"RK4, {K} substeps per phase"
    common = {"discretization": disc, "sequence": structure.sequence}
    if not sol:
        return NlpResult(name, None, status, False, iters, elapsed,
                         _message(status, False, name), **common)
    w_opt = np.clip(np.asarray(sol["x"]).ravel(), lbx, ubx)
    T_val = float(np.sum(w_opt[:P]))
    viol = _constraint_violation(np.asarray(sol["g"]).ravel(), lbg_a, ubg_a)
    if not success:
        return NlpResult(name, None, status, False, iters, elapsed,
                         _message(status, False, name), last_iterate_T=T_val,
                         max_constraint_violation=viol, **common)
    H_opt = w_opt[:P]
    X_opt = w_opt[P:].reshape(P, 2 * n).T
    traj = _fixed_trajectory(model, functions, phases, H_opt, x0, K)
    values: list[tuple[int, str, float]] = []
    for j, (joint, kind) in enumerate(structure.sequence):
        if kind == "start":
            k = order.index(joint) if joint in order else 0
            if k > 0:
                values.append((joint, kind, float(X_opt[order[k - 1], j])))
        else:
            values.append((joint, kind, float(X_opt[joint, j])))
    return NlpResult(name, T_val, status, success, iters, elapsed,
                     _message(status, success, name), trajectory=traj,
                     phase_durations=H_opt, event_values=tuple(values),
                     max_constraint_violation=viol, last_iterate_T=T_val,
                     variables=w_opt, **common)


def _fixed_trajectory(model: ManipulatorModel, functions: ModelFunctions,
                      phases: Sequence[Phase], H: np.ndarray, x0: np.ndarray,
                      K: int) -> Trajectory:
    """Re-integrate the optimal phases (same RK4 as the NLP) and sample the nodes."""
    n = model.n
    phase_fn = _held_step(functions, n, K)
    ts, xs, Rs = [], [], []
    x = np.asarray(x0, float)
    t = 0.0
    for ph, h in zip(phases, H):
        mv = ph.moving()
        R = ph.forces(model)
        Xs, Rf = phase_fn(x, np.full((1, K), h / K), np.tile(R[:, None], (1, K)),
                          np.tile(mv[:, None], (1, K)))
        Xs = np.asarray(Xs)
        Rf = np.asarray(Rf)
        _, R_end, _ = functions.held_dynamics(Xs[:n, -1], Xs[n:, -1], R, mv)
        nodes = np.column_stack([x, Xs])
        ts.append(t + np.linspace(0.0, h, K + 1))
        xs.append(nodes)
        Rs.append(np.column_stack([Rf, np.asarray(R_end)]))
        x = Xs[:, -1]
        t += h
    tt = np.concatenate(ts)
    X = np.column_stack(xs).T
    RR = np.column_stack(Rs).T
    return Trajectory(tt, X[:, :n].copy(), X[:, n:].copy(), RR)


# ---------------------------------------------------------------------------------------
# Free time-optimal NLP
# ---------------------------------------------------------------------------------------

def _free_step(functions: ModelFunctions, n: int, S: int, mid: np.ndarray,
               half: np.ndarray) -> ca.Function:
    """One control interval: S RK4 substeps of the forward dynamics with the scaled
    control v in [-1, 1] (R = mid + half * v) over the duration dt."""
    x = ca.SX.sym("x", 2 * n)
    v = ca.SX.sym("v", n)
    dt = ca.SX.sym("dt")
    R = ca.DM(mid) + ca.DM(half) * v

    def f(xx: ca.SX) -> ca.SX:
        return ca.vertcat(xx[n:], functions.forward_dynamics(xx[:n], xx[n:], R))

    h = dt / S
    xk = x
    for _ in range(S):
        k1 = f(xk)
        k2 = f(xk + h / 2 * k1)
        k3 = f(xk + h / 2 * k2)
        k4 = f(xk + h * k3)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("free_rk4_interval", [x, v, dt], [xk])


def _straight_line_guess(model: ManipulatorModel, functions: ModelFunctions) -> Trajectory:
    """A smooth straight-line motion (cubic in time, rest to rest) of a rough duration."""
    n = model.n
    q0 = np.asarray(model.task.start, float)
    qf = np.asarray(model.task.target, float)
    up = np.asarray(model.bounds.upper, float)
    lo = np.asarray(model.bounds.lower, float)
    Mq = np.asarray(functions.mass_matrix(q0))
    Rmax = np.minimum(np.abs(up), np.abs(lo))
    Rmax = np.where(Rmax > 0, Rmax, np.maximum(np.abs(up), np.abs(lo)))
    Ti = 2.0 * np.sqrt(np.abs(qf - q0) * np.abs(np.diag(Mq)) / np.maximum(Rmax, 1e-12))
    T = float(max(np.max(Ti) * 1.5, 1e-2))
    t = np.linspace(0.0, T, 201)
    s = t / T
    q = q0 + np.outer(3 * s**2 - 2 * s**3, qf - q0)
    qd = np.outer((6 * s - 6 * s**2) / T, qf - q0)
    qdd = np.outer((6 - 12 * s) / T**2, qf - q0)
    R = np.array([np.asarray(functions.inverse_dynamics(q[k], qd[k], qdd[k])).ravel()
                  for k in range(t.size)])
    R = np.clip(R, lo, up)
    return Trajectory(t, q, qd, R)


def _sample(traj: Trajectory, N: int) -> tuple[float, np.ndarray, np.ndarray]:
    t = np.asarray(traj.t, float)
    T = float(t[-1])
    grid = np.linspace(0.0, T, N + 1)
    order = np.argsort(t, kind="stable")
    t = t[order]
    X = np.column_stack([np.asarray(traj.q)[order], np.asarray(traj.qdot)[order]])
    Xg = np.column_stack([np.interp(grid, t, X[:, c]) for c in range(X.shape[1])])
    mids = 0.5 * (grid[:-1] + grid[1:])
    idx = np.clip(np.searchsorted(t, mids, side="right") - 1, 0, t.size - 1)
    U = np.asarray(traj.R)[order][idx]
    return T, Xg, U


def solve_free(model: ManipulatorModel, functions: ModelFunctions, *,
               guess: Trajectory | None = None,
               config: CrosscheckConfig = CrosscheckConfig(),
               name: str = "free") -> NlpResult:
    """Solve the free time-optimal NLP (module docstring, part 2).

    The error of T is dominated by the control parametrization (about first order in
    1/N; RK4 with 2 substeps contributes ~1e-10 relative on polar). With
    ``config.free_refine`` the problem is also solved with N/2 intervals and
    ``discretization_error`` = |T_{N/2} - T_N|, a conservative estimate.
    """
    res = _solve_free_once(model, functions, guess, config, name, int(config.intervals))
    if not (config.free_refine and res.success and config.intervals >= 8):
        return res
    coarse = _solve_free_once(model, functions, guess if guess is not None else res.trajectory,
                              config, name, int(config.intervals) // 2)
    if not coarse.success:
        return replace(res, message=res.message + f"; the error estimate with N/2 intervals "
                                                  f"failed ({coarse.status})")
    return replace(res, discretization_error=abs(coarse.T - res.T), T_coarse=coarse.T,
                   iterations=res.iterations + coarse.iterations,
                   solve_time=res.solve_time + coarse.solve_time,
                   discretization=res.discretization + f" (error estimated against "
                                                       f"{int(config.intervals) // 2} intervals)")


def _solve_free_once(model: ManipulatorModel, functions: ModelFunctions,
                     guess: Trajectory | None, config: CrosscheckConfig, name: str,
                     N: int) -> NlpResult:
    n = model.n
    S = int(config.free_substeps)
    if N < 2 or S < 1:
        raise CrosscheckError("intervals must be >= 2 and free_substeps >= 1")
    q0 = np.asarray(model.task.start, float)
    qf = np.asarray(model.task.target, float)
    up = np.asarray(model.bounds.upper, float)
    lo = np.asarray(model.bounds.lower, float)
    mid = 0.5 * (up + lo)
    half = 0.5 * (up - lo)
    if np.any(half <= 0):
        raise CrosscheckError("actuator bounds must satisfy lower < upper")
    interval = _free_step(functions, n, S, mid, half).map(N)

    T = ca.MX.sym("T")
    X = ca.MX.sym("X", 2 * n, N + 1)
    V = ca.MX.sym("V", n, N)
    dt = T / N
    Xn = interval(X[:, :N], V, ca.repmat(dt, 1, N))
    G = ca.vec(X[:, 1:] - Xn)
    w = ca.vertcat(T, ca.vec(X), ca.vec(V))
    solver = ca.nlpsol(f"crosscheck_{name}", "ipopt", {"x": w, "f": T, "g": G},
                       _ipopt_opts(config))

    if guess is None:
        guess = _straight_line_guess(model, functions)
    T0, Xg, Ug = _sample(guess, N)
    Vg = np.clip((Ug - mid) / half, -1.0, 1.0)

    lbX = np.full((2 * n, N + 1), -np.inf)
    ubX = np.full((2 * n, N + 1), np.inf)
    if model.limits is not None:
        lbX[:n, :] = np.asarray(model.limits.lower, float)[:, None]
        ubX[:n, :] = np.asarray(model.limits.upper, float)[:, None]
    xs0 = np.concatenate([q0, np.zeros(n)])
    xsf = np.concatenate([qf, np.zeros(n)])
    lbX[:, 0] = ubX[:, 0] = xs0
    lbX[:, N] = ubX[:, N] = xsf
    Xg[0], Xg[-1] = xs0, xsf
    T_ub = max(100.0 * T0, 1.0)
    lbx = np.concatenate([[1e-6 * T0], lbX.T.reshape(-1), -np.ones(n * N)])
    ubx = np.concatenate([[T_ub], ubX.T.reshape(-1), np.ones(n * N)])
    w0 = np.clip(np.concatenate([[T0], Xg.reshape(-1), Vg.reshape(-1)]), lbx, ubx)
    zeros = np.zeros(2 * n * N)
    sol, stats, elapsed = _solve(solver, {"x0": w0, "lbx": lbx, "ubx": ubx,
                                          "lbg": zeros, "ubg": zeros})
    status = str(stats.get("return_status", "unknown"))
    success = bool(stats.get("success", False))
    iters = int(stats.get("iter_count", 0))
    disc = f"multiple shooting, {N} piecewise-constant control intervals, RK4 with {S} substeps"
    if not sol:
        return NlpResult(name, None, status, False, iters, elapsed,
                         _message(status, False, name), discretization=disc)
    w_opt = np.asarray(sol["x"]).ravel()
    T_val = float(w_opt[0])
    viol = _constraint_violation(np.asarray(sol["g"]).ravel(), zeros, zeros)
    if not success:
        return NlpResult(name, None, status, False, iters, elapsed,
                         _message(status, False, name), last_iterate_T=T_val,
                         max_constraint_violation=viol, discretization=disc)
    Xo = w_opt[1:1 + 2 * n * (N + 1)].reshape(N + 1, 2 * n)
    Vo = w_opt[1 + 2 * n * (N + 1):].reshape(N, n)
    U = mid + half * Vo
    t = np.linspace(0.0, T_val, N + 1)
    R_nodes = np.vstack([U, U[-1:]])  # piecewise constant, value on [t_k, t_k+1)
    traj = Trajectory(t, Xo[:, :n].copy(), Xo[:, n:].copy(), R_nodes)
    return NlpResult(name, T_val, status, success, iters, elapsed,
                     _message(status, success, name), trajectory=traj, controls=U,
                     max_constraint_violation=viol, last_iterate_T=T_val, discretization=disc)


def control_switches(model: ManipulatorModel, result: NlpResult,
                     bang_tol: float = 0.02) -> tuple[ControlSwitches, ...]:
    """Switching structure of the free optimum's piecewise-constant controls (see
    :class:`ControlSwitches`)."""
    if result.controls is None or result.T is None:
        return ()
    U = np.asarray(result.controls)
    N = U.shape[0]
    up = np.asarray(model.bounds.upper, float)
    lo = np.asarray(model.bounds.lower, float)
    mid = 0.5 * (up + lo)
    half = 0.5 * (up - lo)
    grid = np.linspace(0.0, result.T, N + 1)
    out = []
    for i in range(model.n):
        v = (U[:, i] - mid[i]) / half[i]
        label = np.where(v >= 1.0 - bang_tol, 1, np.where(v <= -1.0 + bang_tol, -1, 0))
        at = np.flatnonzero(label != 0)
        times = []
        for a, b in zip(at[:-1], at[1:]):
            if label[a] != label[b]:
                times.append(float(0.5 * (grid[a + 1] + grid[b])))
        arcs = []
        k = 0
        while k < N:
            if label[k] == 0:
                e = k
                while e < N and label[e] == 0:
                    e += 1
                if e - k >= 3:
                    arcs.append((float(grid[k]), float(grid[e])))
                k = e
            else:
                k += 1
        out.append(ControlSwitches(i, len(times), tuple(times), float(np.mean(label != 0)),
                                   not arcs, tuple(arcs)))
    return tuple(out)


# ---------------------------------------------------------------------------------------
# The cross-check
# ---------------------------------------------------------------------------------------

def crosscheck(model: ManipulatorModel, functions: ModelFunctions, p0: PControl | None,
               p0_result: SimulationResult | None, *,
               config: CrosscheckConfig = CrosscheckConfig()) -> CrosscheckReport:
    """Cross-check a P-control (normally the P0-control) by direct optimization.

    Solves the fixed-structure NLP from the events of ``p0_result`` (start and switching
    values free; also with the start values fixed when ``config.solve_fixed_start``) and
    the free time-optimal NLP, initialized from the P-control motion. Without a P-control
    (``p0`` None) or without a successful simulation of it, the fixed part is None with a
    reason and the free problem starts from a straight-line guess.
    """
    fixed = fixed_start = None
    reason = None
    T_sh = None
    if p0 is None:
        reason = "no P-control exists for the task"
    elif p0_result is None:
        reason = "no simulation of the P-control was given"
    elif not p0_result.success:
        reason = f"the P-control simulation failed: {p0_result.message}"
    else:
        T_sh = float(p0_result.T)
        try:
            structure = structure_from_events(model, p0_result.events, p0.order,
                                              config.event_time_tol)
        except CrosscheckError as exc:
            structure = None
            reason = f"no switching structure: {exc}"
        if structure is not None:
            fixed = solve_fixed_structure(model, functions, structure, config=config,
                                          name="fixed")
            if config.solve_fixed_start and len(p0.order) > 1:
                fixed_start = solve_fixed_structure(
                    model, functions, structure, start_values=p0.start_values,
                    config=config, name="fixed_start")
                if not fixed_start.success and fixed.success:
                    # again from the free-start optimum (the same order of events)
                    retry = solve_fixed_structure(
                        model, functions, structure, start_values=p0.start_values,
                        config=config, name="fixed_start", guess=fixed)
                    fixed_start = replace(retry, iterations=retry.iterations
                                          + fixed_start.iterations,
                                          solve_time=retry.solve_time + fixed_start.solve_time)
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
    rel = gap = rel_start = None
    if T_sh is not None and fixed is not None and fixed.T is not None:
        rel = (fixed.T - T_sh) / T_sh
    if T_sh is not None and fixed_start is not None and fixed_start.T is not None:
        rel_start = (fixed_start.T - T_sh) / T_sh
    if T_sh is not None and free is not None and free.T is not None:
        gap = 100.0 * (T_sh - free.T) / T_sh
    return CrosscheckReport(model.name, T_sh, fixed, free, reason, rel, gap, switches,
                            fixed_start, rel_start)


# ---------------------------------------------------------------------------------------
# Plot
# ---------------------------------------------------------------------------------------

def plot_crosscheck(report: CrosscheckReport, p0_result_trajectory: Trajectory | None,
                    path: str, units: Sequence[tuple[str, str, str]] | None = None) -> None:
    """Overlay the P-control, fixed-structure NLP and free NLP motions: q, qdot and R
    against t, one column per joint, written to ``path`` (any matplotlib format).
    ``units[i]`` = (q unit, qdot unit, R unit) of joint i; default "rad or m",
    "rad/s or m/s", "N m or N"."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves: list[tuple[str, Trajectory, dict[str, Any]]] = []
    if p0_result_trajectory is not None:
        curves.append(("P-control (simulation)", p0_result_trajectory,
                       {"color": "k", "lw": 2.0}))
    if report.fixed is not None and report.fixed.trajectory is not None:
        curves.append((f"fixed-structure NLP, T = {report.fixed.T:.4f} s",
                       report.fixed.trajectory, {"color": "tab:blue", "ls": "--"}))
    if report.free is not None and report.free.trajectory is not None:
        curves.append((f"free NLP, T = {report.free.T:.4f} s", report.free.trajectory,
                       {"color": "tab:red", "ls": "-", "lw": 1.0}))
    n = next((np.asarray(c[1].q).shape[1] for c in curves), 1)
    fig, axes = plt.subplots(3, n, figsize=(4.5 * n, 8), squeeze=False, sharex=True)
    for label, tr, style in curves:
        t = np.asarray(tr.t)
        for i in range(n):
            axes[0, i].plot(t, np.asarray(tr.q)[:, i], label=label, **style)
            axes[1, i].plot(t, np.asarray(tr.qdot)[:, i], **style)
            if "free" in label:
                axes[2, i].step(t, np.asarray(tr.R)[:, i], where="post", **style)
            else:
                axes[2, i].plot(t, np.asarray(tr.R)[:, i], **style)
    for i in range(n):
        uq, uv, uR = units[i] if units is not None else ("rad or m", "rad/s or m/s", "N m or N")
        axes[0, i].set_ylabel(f"q{i + 1} [{uq}]")
        axes[1, i].set_ylabel(f"q{i + 1}_dot [{uv}]")
        axes[2, i].set_ylabel(f"R{i + 1} [{uR}]")
        axes[2, i].set_xlabel("t [s]")
        for r in range(3):
            axes[r, i].grid(True, alpha=0.3)
    if curves:
        axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{report.model}: cross-check by direct optimization")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
