"""The free time-optimal NLP, a lower bound for every P-control, and its control analysis.

Controls anywhere inside the bounds, piecewise constant on N uniform intervals of a free
final time T, all joints free to move from t = 0; each interval is one segment of the
transcription (:mod:`.transcription`) on the forward dynamics. Variables: T, the states
at the N+1 grid points and the N scaled controls. Position limits are bounds on the grid
states. The initial guess is the P-control motion (the fixed-structure NLP's trajectory,
or the simulation's) when available, else a smooth straight-line motion. The error of T
is dominated by the piecewise-constant control (about first order in 1/N; about 4e-6
relative on polar with N = 200); it is estimated as |T_{N/2} - T_N| by a second solve
with N/2 intervals.

Joints are 0-based in this module.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from ..errors import CrosscheckError
from ..functions import ModelFunctions
from ..model import ManipulatorModel
from ..simulate import Trajectory
from .config import CrosscheckConfig
from .ipopt import Constraints, NlpResult, solve_nlp
from .transcription import Dynamics, make_transcription

__all__ = ["ControlSwitches", "forward_rhs", "solve_free", "control_switches"]


def forward_rhs(functions: ModelFunctions, mid: np.ndarray, half: np.ndarray) -> Dynamics:
    """x' = (qdot, qddot) of the forward dynamics with the scaled control u = v in [-1, 1]
    (R = mid + half * v); no aux output."""
    n = int(np.size(mid))
    x = ca.SX.sym("x", 2 * n)
    v = ca.SX.sym("v", n)
    R = ca.DM(mid) + ca.DM(half) * v
    xdot = ca.vertcat(x[n:], functions.forward_dynamics(x[:n], x[n:], R))
    return Dynamics(ca.Function("forward_rhs", [x, v], [xdot, ca.SX(0, 1)]))


def _bounds(model: ManipulatorModel) -> tuple[np.ndarray, np.ndarray]:
    up = np.asarray(model.bounds.upper, float)
    lo = np.asarray(model.bounds.lower, float)
    return 0.5 * (up + lo), 0.5 * (up - lo)


def _straight_line_guess(model: ManipulatorModel, functions: ModelFunctions) -> Trajectory:
    """A smooth straight-line motion (cubic in time, rest to rest) of a rough duration."""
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
    """(T, states at the N+1 grid points, controls on the N intervals) of a motion."""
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
    """Solve the free time-optimal NLP (module docstring).

    The error of T is dominated by the control parametrization (about first order in
    1/N; RK4 with 2 substeps contributes ~1e-10 relative on polar). With
    ``config.free_refine`` the problem is also solved with N/2 intervals and
    ``discretization_error`` = |T_{N/2} - T_N|, a conservative estimate. A task with no
    moving joint (start == target) gives T = 0 with the status ``NO_MOTION``, unsolved.
    """
    N = int(config.intervals)
    if not np.any(np.asarray(model.task.signs) != 0):
        return NlpResult.no_motion(name, _describe(config, N))
    res = _solve_free_once(model, functions, guess, config, name, N)
    if not (config.free_refine and res.success and N >= 8):
        return res
    coarse = _solve_free_once(model, functions, guess if guess is not None else res.trajectory,
                              config, name, N // 2)
    if not coarse.success:
        return replace(res, message=res.message + f"; the error estimate with N/2 intervals "
                                                  f"failed ({coarse.status})")
    return replace(res, discretization_error=abs(coarse.T - res.T), T_coarse=coarse.T,
                   iterations=res.iterations + coarse.iterations,
                   solve_time=res.solve_time + coarse.solve_time,
                   discretization=res.discretization + f" (error estimated against "
                                                       f"{N // 2} intervals)")


def _describe(config: CrosscheckConfig, N: int) -> str:
    trans = make_transcription(config.transcription, int(config.free_substeps))
    return f"{trans.name}, {N} piecewise-constant control intervals, {trans.describe()}"


def _solve_free_once(model: ManipulatorModel, functions: ModelFunctions,
                     guess: Trajectory | None, config: CrosscheckConfig, name: str,
                     N: int) -> NlpResult:
    n = model.n
    trans = make_transcription(config.transcription, int(config.free_substeps))
    mid, half = _bounds(model)
    if np.any(half <= 0):
        raise CrosscheckError("actuator bounds must satisfy lower < upper")
    T = ca.MX.sym("T")
    X = ca.MX.sym("X", 2 * n, N + 1)
    V = ca.MX.sym("V", n, N)
    nodes = trans.segments(forward_rhs(functions, mid, half), X[:, :N], V,
                           ca.repmat(T / N, 1, N))
    con = Constraints()
    con.add(ca.vec(X[:, 1:] - nodes.end), 0.0, 0.0)
    if nodes.defects.numel():
        con.add(nodes.defects, 0.0, 0.0)
    w = ca.vertcat(T, ca.vec(X), ca.vec(V), nodes.variables)

    T0, Xg, Ug = _sample(guess if guess is not None else _straight_line_guess(model, functions), N)
    Vg = np.clip((Ug - mid) / half, -1.0, 1.0)
    lbX = np.full((2 * n, N + 1), -np.inf)
    ubX = np.full((2 * n, N + 1), np.inf)
    if model.limits is not None:
        lbX[:n, :] = np.asarray(model.limits.lower, float)[:, None]
        ubX[:n, :] = np.asarray(model.limits.upper, float)[:, None]
    xs0 = np.concatenate([np.asarray(model.task.start, float), np.zeros(n)])
    xsf = np.concatenate([np.asarray(model.task.target, float), np.zeros(n)])
    lbX[:, 0] = ubX[:, 0] = xs0
    lbX[:, N] = ubX[:, N] = xsf
    Xg[0], Xg[-1] = xs0, xsf
    k = nodes.variables.numel()
    T_ub = max(100.0 * T0, 1.0)
    lbx = np.concatenate([[1e-6 * T0], lbX.T.reshape(-1), -np.ones(n * N), np.full(k, -np.inf)])
    ubx = np.concatenate([[T_ub], ubX.T.reshape(-1), np.ones(n * N), np.full(k, np.inf)])
    w0 = np.clip(np.concatenate([[T0], Xg.reshape(-1), Vg.reshape(-1),
                                 trans.variables_guess(nodes, Xg)]), lbx, ubx)
    lbg, ubg = con.bounds
    out = solve_nlp(name, w, T, con.expr, x0=w0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg,
                    config=config)
    disc = f"{trans.name}, {N} piecewise-constant control intervals, {trans.describe()}"
    fail = {"name": name, "T": None, "status": out.status, "success": False,
            "iterations": out.iterations, "solve_time": out.seconds,
            "message": out.message(name), "discretization": disc}
    if out.x is None:
        return NlpResult(**fail)
    T_val = float(out.x[0])
    viol = out.violation(lbg, ubg)
    if not out.success:
        return NlpResult(**fail, last_iterate_T=T_val, max_constraint_violation=viol)
    Xo = out.x[1:1 + 2 * n * (N + 1)].reshape(N + 1, 2 * n)
    Vo = out.x[1 + 2 * n * (N + 1):1 + 2 * n * (N + 1) + n * N].reshape(N, n)
    U = mid + half * Vo
    t = np.linspace(0.0, T_val, N + 1)
    R_nodes = np.vstack([U, U[-1:]])  # piecewise constant, value on [t_k, t_k+1)
    traj = Trajectory(t, Xo[:, :n].copy(), Xo[:, n:].copy(), R_nodes)
    return NlpResult(name, T_val, out.status, True, out.iterations, out.seconds,
                     out.message(name), trajectory=traj, controls=U,
                     max_constraint_violation=viol, last_iterate_T=T_val, discretization=disc)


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


def control_switches(model: ManipulatorModel, result: NlpResult,
                     bang_tol: float = 0.02) -> tuple[ControlSwitches, ...]:
    """Switching structure of the free optimum's piecewise-constant controls (see
    :class:`ControlSwitches`); empty without controls."""
    if result.controls is None or result.T is None:
        return ()
    U = np.asarray(result.controls)
    N = U.shape[0]
    mid, half = _bounds(model)
    grid = np.linspace(0.0, result.T, N + 1)
    out = []
    for i in range(model.n):
        v = (U[:, i] - mid[i]) / half[i]
        label = np.where(v >= 1.0 - bang_tol, 1, np.where(v <= -1.0 + bang_tol, -1, 0))
        at = np.flatnonzero(label != 0)
        times = [float(0.5 * (grid[a + 1] + grid[b]))
                 for a, b in zip(at[:-1], at[1:]) if label[a] != label[b]]
        arcs = _interior_arcs(label, grid)
        out.append(ControlSwitches(i, len(times), tuple(times), float(np.mean(label != 0)),
                                   not arcs, tuple(arcs)))
    return tuple(out)


def _interior_arcs(label: np.ndarray, grid: np.ndarray) -> list[tuple[float, float]]:
    """Time spans of runs of at least 3 intervals labelled interior (0)."""
    arcs = []
    N = label.size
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
    return arcs
