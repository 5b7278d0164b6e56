"""The fixed-switching-structure NLP: the best P-control with a given event sequence.

The events of a P-control cut the motion into phases (:mod:`.structure`). Decision
variables are the phase durations (>= 0) and the states at the phase ends; each phase is
one segment of the transcription (:mod:`.transcription`) on the held dynamics (held
joints: qddot_i = 0 and R_i = the holding force). Constraints: continuity, qdot_i = 0 at
the stop of joint i, q = q^f at the end, holding forces inside the bounds at every node
of a held phase, position limits (if any) and sign_i qdot_i >= 0 (eq. 4) of the moving
joints at every node and phase boundary, zero duration between a stop and a start "at
that stop" (docs/DESIGN.md section 2). Start and switching values are free by default (a
start or a switch is only a change of mode), so the optimum is the best P-control with
this event sequence: the P0 time of the order. With the start values fixed the NLP is the
shooting equation F(q^s) = q^f; with start and switching values fixed it is a plain
simulation of the P-control (no terminal position constraint). The objective is the
total time T = sum of the durations.

The error of T is estimated by solving again with the refined transcription (2K RK4
substeps, warm started) and comparing (Richardson): the reported T is the fine solution,
``discretization_error`` is |T_2K - T_K| / (2^order - 1). Where two consecutive events
coincide at the optimum (the optimum of T = max t_i^f is typically where the last joints
stop together), their order is exchanged and the NLP solved again; the better event
order is kept.

Joints are 0-based in this module.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import casadi as ca
import numpy as np

from ..errors import CrosscheckError
from ..functions import ModelFunctions
from ..model import ManipulatorModel
from ..simulate import Trajectory
from .config import CrosscheckConfig
from .ipopt import Constraints, NlpResult, solve_nlp
from .structure import SwitchingStructure
from .transcription import AbstractTranscription, Dynamics, make_transcription

__all__ = ["held_rhs", "solve_fixed_structure"]


def held_rhs(functions: ModelFunctions, n: int) -> Dynamics:
    """x' = (qdot * mask, qddot) of the held dynamics with u = (R, moving), moving[i] =
    sign_i for a moving joint and 0 for a held one (mask = moving**2); aux: R_full."""
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("u", 2 * n)
    mv = u[n:]
    qdd, R_full, _ = functions.held_dynamics(x[:n], x[n:], u[:n], mv)
    return Dynamics(ca.Function("held_rhs", [x, u], [ca.vertcat(x[n:] * (mv * mv), qdd), R_full]))


@dataclass(frozen=True)
class _Fixed:
    """The fixed-structure problem without its solver settings."""

    model: ManipulatorModel
    functions: ModelFunctions
    start_values: Sequence[float] | None
    switch_values: Sequence[float] | None
    config: CrosscheckConfig
    name: str

    @property
    def fix_all(self) -> bool:
        return self.start_values is not None and self.switch_values is not None


def solve_fixed_structure(model: ManipulatorModel, functions: ModelFunctions,
                          structure: SwitchingStructure, *,
                          start_values: Sequence[float] | None = None,
                          switch_values: Sequence[float] | None = None,
                          config: CrosscheckConfig = CrosscheckConfig(),
                          name: str = "fixed",
                          guess: NlpResult | None = None) -> NlpResult:
    """Solve the fixed-switching-structure NLP (module docstring).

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
    With ``config.refine`` the final structure is solved again with the refined
    transcription.
    """
    problem = _Fixed(model, functions, start_values, switch_values, config, name)
    trans = make_transcription(config.transcription, int(config.substeps))
    if guess is not None and guess.success and guess.variables is not None:
        structure = _structure_from_result(structure, guess, model.n)
    best, best_s, iters, elapsed, swaps = _best_event_order(problem, structure, trans, guess)
    if config.refine and best.success:
        fine_t = trans.refined()
        fine = _solve_once(problem, best_s, fine_t, guess=best)
        iters += fine.iterations
        elapsed += fine.solve_time
        if fine.success:
            err = abs(fine.T - best.T) / (2 ** trans.order - 1)
            best = replace(fine, discretization_error=err, T_coarse=best.T,
                           discretization=f"{fine_t.describe()} per phase (error estimated "
                                          f"against {trans.describe()}, Richardson)")
        else:
            best = fine
    return replace(best, iterations=iters, solve_time=elapsed, swaps=swaps)


def _best_event_order(problem: _Fixed, structure: SwitchingStructure,
                      trans: AbstractTranscription, guess: NlpResult | None):
    """Solve, then exchange coinciding consecutive events while T improves."""
    config = problem.config
    best_s = structure
    best = _solve_once(problem, best_s, trans, guess=guess)
    iters, elapsed = best.iterations, best.solve_time
    tried = {structure.sequence}
    swaps = 0
    while swaps < config.max_swaps and not problem.fix_all:
        improved = False
        for a in _swap_candidates(best, best_s, config):
            cand = best_s.swapped(a)
            if cand is None or cand.sequence in tried:
                continue
            if problem.start_values is not None and best_s.zero_phases() != cand.zero_phases():
                continue
            tried.add(cand.sequence)
            res = _solve_once(problem, cand, trans, guess=best if best.success else None)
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
    return best, best_s, iters, elapsed, swaps


def _swap_candidates(best: NlpResult, structure: SwitchingStructure,
                     config: CrosscheckConfig) -> list[int]:
    """Events a whose successor a+1 coincides with it (zero phase at the optimum), or, after
    a failed solve, lies within ``swap_window`` * T in the guess."""
    if best.success:
        H = best.phase_durations
        return [a for a in range(len(H) - 1) if H[a + 1] <= 1e-7 * max(best.T, 1e-12)]
    t = np.asarray(structure.event_times)
    return [a for a in range(len(t) - 1)
            if t[a + 1] - t[a] <= config.swap_window * max(t[-1], 1e-12)]


def _structure_from_result(structure: SwitchingStructure, res: NlpResult,
                           n: int) -> SwitchingStructure:
    P = len(res.sequence)
    H = res.variables[:P]
    X = res.variables[P:P + 2 * n * P].reshape(P, 2 * n)
    return replace(structure, sequence=tuple(res.sequence),
                   event_times=tuple(np.cumsum(H).tolist()),
                   boundary_guess=tuple(X[j].copy() for j in range(P)))


def _x0(model: ManipulatorModel) -> np.ndarray:
    return np.concatenate([np.asarray(model.task.start, float), np.zeros(model.n)])


def _limits(model: ManipulatorModel) -> tuple[np.ndarray, np.ndarray] | None:
    if model.limits is None:
        return None
    return np.asarray(model.limits.lower, float), np.asarray(model.limits.upper, float)


def _phase_constraints(problem: _Fixed, structure: SwitchingStructure,
                       trans: AbstractTranscription, H: ca.MX, Xb: ca.MX,
                       con: Constraints) -> list:
    """Continuity, holding forces and the path constraints of every phase; returns the
    transcription's segments (their variables and defects)."""
    model = problem.model
    n = model.n
    signs = model.task.signs
    up = np.asarray(model.bounds.upper, float)
    lo = np.asarray(model.bounds.lower, float)
    limits = _limits(model)
    dyn = held_rhs(problem.functions, n)
    segments = []
    x_prev: ca.MX = ca.DM(_x0(model))
    for j, ph in enumerate(structure.phases):
        mv = ph.moving(model)
        u = ca.DM(np.concatenate([ph.forces(model), mv]))
        seg = trans.segment(dyn, x_prev, u, H[j])
        segments.append(seg)
        m = seg.states.shape[1]
        con.add(Xb[:, j] - seg.end, 0.0, 0.0)                    # continuity
        if problem.config.holding_constraints:
            for i in range(n):
                if mv[i] == 0.0:
                    con.add(seg.aux[i, :], lo[i], up[i])         # holding force at the nodes
        if m > 1:
            for i in range(n):
                if mv[i] != 0.0:  # eq. (4): sign_i qdot_i >= 0 at every node, not only at the ends
                    con.add(signs[i] * seg.states[n + i, : m - 1], 0.0, np.inf)
                    if limits is not None:
                        con.add(seg.states[i, : m - 1], limits[0][i], limits[1][i])
        x_prev = Xb[:, j]
    return segments


def _event_constraints(problem: _Fixed, structure: SwitchingStructure, Xb: ca.MX,
                       con: Constraints) -> None:
    """Stops (qdot_i = 0), the target, fixed start and switching values."""
    model = problem.model
    n = model.n
    moving_joints = [i for i in range(n) if model.task.signs[i] != 0]
    qf = np.asarray(model.task.target, float)
    order = list(structure.order)
    last = len(structure.sequence) - 1
    for i in moving_joints:
        jb = structure.index(i, "stop")
        if jb is None:
            raise CrosscheckError(f"joint {i + 1} has no stop event")
        con.add(Xb[n + i, jb], 0.0, 0.0)                         # stop: qdot_i = 0
    if not problem.fix_all:
        for i in moving_joints:
            con.add(Xb[i, last], qf[i], qf[i])                   # q = q^f at the end
    start_values = problem.start_values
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
            con.add(Xb[prev, jb], start_values[k], start_values[k])
    if problem.switch_values is not None:
        for i in moving_joints:
            jb = structure.index(i, "switch")
            if jb is not None:
                con.add(Xb[i, jb], problem.switch_values[i], problem.switch_values[i])


def _variable_bounds(model: ManipulatorModel, structure: SwitchingStructure):
    """Durations >= 0 (zero for a start at a stop), monotony (eq. 4) of the velocities at
    the phase boundaries, position limits."""
    n = model.n
    P = len(structure.sequence)
    signs = model.task.signs
    h_ub = np.full(P, np.inf)
    h_ub[structure.zero_phases()] = 0.0
    lbx_X = np.full((2 * n, P), -np.inf)
    ubx_X = np.full((2 * n, P), np.inf)
    for i in range(n):
        if signs[i] > 0:
            lbx_X[n + i, :] = 0.0
        elif signs[i] < 0:
            ubx_X[n + i, :] = 0.0
    limits = _limits(model)
    if limits is not None:
        lbx_X[:n, :] = limits[0][:, None]
        ubx_X[:n, :] = limits[1][:, None]
    return (np.concatenate([np.zeros(P), lbx_X.T.reshape(-1)]),
            np.concatenate([h_ub, ubx_X.T.reshape(-1)]))


def _solve_once(problem: _Fixed, structure: SwitchingStructure, trans: AbstractTranscription,
                *, guess: NlpResult | None) -> NlpResult:
    """One IPOPT solve of the fixed-structure NLP with the event order of ``structure``."""
    model = problem.model
    n = model.n
    phases = structure.phases
    P = len(phases)
    H = ca.MX.sym("H", P)                   # phase durations
    Xb = ca.MX.sym("X", 2 * n, P)           # states at the ends of the phases
    con = Constraints()
    segments = _phase_constraints(problem, structure, trans, H, Xb, con)
    _event_constraints(problem, structure, Xb, con)
    extra = ca.vertcat(*(s.variables for s in segments))
    for s in segments:
        if s.defects.numel():
            con.add(s.defects, 0.0, 0.0)
    w = ca.vertcat(H, ca.vec(Xb), extra)
    lbx, ubx = _variable_bounds(model, structure)
    if guess is not None and guess.variables is not None and guess.variables.size == lbx.size + extra.numel():
        w0 = np.asarray(guess.variables, float)
    else:
        Xg = np.column_stack(structure.boundary_guess)
        Hg = np.array([p.duration_guess for p in phases])
        starts = [_x0(model)] + [Xg[:, j] for j in range(P - 1)]
        w0 = np.concatenate([Hg, Xg.T.reshape(-1)]
                            + [trans.variables_guess(s, np.vstack([a, Xg[:, j]]))
                               for j, (s, a) in enumerate(zip(segments, starts))])
    lbx = np.concatenate([lbx, np.full(extra.numel(), -np.inf)])
    ubx = np.concatenate([ubx, np.full(extra.numel(), np.inf)])
    w0 = np.clip(w0, lbx, ubx)
    lbg, ubg = con.bounds
    out = solve_nlp(problem.name, w, ca.sum1(H), con.expr, x0=w0, lbx=lbx, ubx=ubx,
                    lbg=lbg, ubg=ubg, config=problem.config)
    common = {"discretization": f"{trans.describe()} per phase", "sequence": structure.sequence}
    fail = {"name": problem.name, "T": None, "status": out.status, "success": False,
            "iterations": out.iterations, "solve_time": out.seconds,
            "message": out.message(problem.name), **common}
    if out.x is None:
        return NlpResult(**fail)
    w_opt = np.clip(out.x, lbx, ubx)
    T_val = float(np.sum(w_opt[:P]))
    viol = out.violation(lbg, ubg)
    if not out.success:
        return NlpResult(**fail, last_iterate_T=T_val, max_constraint_violation=viol)
    H_opt = w_opt[:P]
    X_opt = w_opt[P:P + 2 * n * P].reshape(P, 2 * n).T
    return NlpResult(problem.name, T_val, out.status, True, out.iterations, out.seconds,
                     out.message(problem.name),
                     trajectory=_trajectory(problem, structure, trans, H_opt),
                     phase_durations=H_opt, event_values=_event_values(structure, X_opt),
                     max_constraint_violation=viol, last_iterate_T=T_val,
                     variables=w_opt, **common)


def _event_values(structure: SwitchingStructure, X_opt: np.ndarray) -> tuple[tuple[int, str, float], ...]:
    """(joint, kind, value) of every event: q of the joint (of the previous joint in the
    order for a start) at the event."""
    order = list(structure.order)
    values: list[tuple[int, str, float]] = []
    for j, (joint, kind) in enumerate(structure.sequence):
        if kind == "start":
            k = order.index(joint) if joint in order else 0
            if k > 0:
                values.append((joint, kind, float(X_opt[order[k - 1], j])))
        else:
            values.append((joint, kind, float(X_opt[joint, j])))
    return tuple(values)


def _trajectory(problem: _Fixed, structure: SwitchingStructure, trans: AbstractTranscription,
                H: np.ndarray) -> Trajectory:
    """Re-integrate the optimal phases (the NLP's own discretization) at its nodes."""
    model = problem.model
    n = model.n
    dyn = held_rhs(problem.functions, n)
    ts, xs, Rs = [], [], []
    x = _x0(model)
    t = 0.0
    for ph, h in zip(structure.phases, H):
        u = np.concatenate([ph.forces(model), ph.moving(model)])
        tt, X, A = trans.sample(dyn, x, u, float(h))
        ts.append(t + tt)
        xs.append(X)
        Rs.append(A)
        x = X[-1]
        t += h
    X = np.vstack(xs)
    return Trajectory(np.concatenate(ts), X[:, :n].copy(), X[:, n:].copy(), np.vstack(Rs))
