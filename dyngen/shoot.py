"""Shooting: solve F(q^s) = q^f (eq. 8) for the switching values of one P-control.

Two methods, both making one compiled simulation per evaluation of F:

- ``bisection``: the paper's CORRECTION loop (Fig. 2). The switching values are corrected
  one joint at a time, in the start order: joint i's value is bisected inside its travel
  [q_i^0, q_i^f], one simulation (MOVEMENT) per halving, with the other values kept, until
  F_i is inside (q_i^f - eps_i, q_i^f + eps_i); an overshoot (F_i past q_i^f) moves the
  upper end down, a shortfall moves the lower end up. Because the joints are coupled,
  correcting one joint moves the others' F; the sweeps repeat until condition (9) holds
  for every joint at once (a Gauss-Seidel iteration of one-dimensional bisections).
- ``newton``: damped Newton on the normalised switching values x_i = (q_i^s - q_i^0) /
  (q_i^f - q_i^0) in [0, 1] with a forward-difference Jacobian of the compiled simulator,
  a backtracking line search on max|F - q^f|, projection onto [0, 1], and a bisection step
  on any joint whose Newton step would leave its travel. Converges to ``tol`` (1e-10 by
  default).

Both run in one call into C (``dyngen_shoot``, :mod:`dyngen.cshoot`) when the simulator has a
native shooter (the compiled backend), and as the Python loops below over
:meth:`Simulator.final` otherwise; the two give the same statuses, iterates and counts.

Joint indices are 0-based here.
"""
from __future__ import annotations

import enum
import functools
import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from . import cshoot  # noqa: F401  (the compiled backend's native shooter, loaded with this module)
from .errors import ShootingError
from .pcontrol import COMPLETE, ControlNames, validate_control
from .simulate import PControl, SimulateConfig, SimulationResult, SimulationStatus, Simulator

FD_STEP = 1e-7  # forward-difference step in normalised switching values
MAX_BACKTRACKS = 30
MAX_HALVINGS = 60  # bisection halvings of one switching value (2^-60 of its travel)
N_RETREATS = 2  # Newton: failed starts answered by x = (x + guess) / 2 ...
N_RESTARTS = 18  # ... and then by fixed pseudo-random points (_restarts)
#: Where the shooting runs: ``auto`` (native if the simulator has a shooter, else Python).
ENGINES = ("auto", "native", "python")

#: How shooting's messages name the control's fields (1-based, as the CLI's).
SHOOT_NAMES = ControlNames(order="`order`", start_values="`start`", switch_values="`switch`", base=1)


class ShootingStatus(enum.Enum):
    """Outcome of a shooting solve; the value is the fix-it message."""

    CONVERGED = "F(q^s) = q^f solved to the tolerance"
    NO_CONVERGENCE = "no convergence within max_iterations; raise max_iterations or loosen tol"
    SIMULATION_FAILED = "the simulation fails at every trial point (see simulation status)"
    STALLED = "the residual stopped decreasing before reaching the tolerance (no P-control with this order and start values?)"
    NOT_CONFIRMED = ("the final simulation of the solution misses q^f by more than the tolerance; "
                     "loosen tol or tighten the integrator tolerances")


#: Status codes of the C shooting solver: the index of a status in this tuple.
SHOOTING_CODES: tuple[ShootingStatus, ...] = tuple(ShootingStatus)


@dataclass(frozen=True)
class ShootConfig:
    """Shooting settings.

    ``tol``: tolerance on max|F_i - q_i^f| (rad or m) of either method; ``None`` means the
    task's eps (eq. 9). A ``tol`` looser than a joint's eps is tightened to that eps, so a
    converged solution always satisfies eq. (9). ``max_iterations`` bounds Newton iterations
    or bisection sweeps. ``simulate`` is the integrator configuration. Ranges:
    :data:`dyngen.settings.SETTINGS`.
    ``engine``: where the solve runs, one of :data:`ENGINES` (``native``: in one C call, an
    error if the simulator has no native shooter; ``python``: the Python loop over
    ``Simulator.final``; ``auto``: native where available).
    """

    method: str = "newton"
    tol: float | None = 1e-10
    max_iterations: int = 60
    simulate: SimulateConfig = SimulateConfig()
    engine: str = "auto"

    def __post_init__(self):
        from .settings import check_setting

        if self.engine not in ENGINES:
            raise ShootingError(f"`engine` {self.engine!r} is unknown (choose from {', '.join(ENGINES)})")
        if self.method not in METHODS:
            raise ShootingError(f"`method` {self.method!r} is unknown (choose from {', '.join(METHODS)})")
        if self.tol is not None:
            check_setting("tol", self.tol, ShootingError)
        check_setting("max_iterations", self.max_iterations, ShootingError)
        if not isinstance(self.simulate, SimulateConfig):
            raise ShootingError(f"`simulate` must be a SimulateConfig, got {type(self.simulate).__name__}")
        for name in ("rtol", "atol", "t_max"):  # the ranges the solvers are trusted in
            check_setting(name, getattr(self.simulate, name), ShootingError, label=f"`simulate.{name}`")


@dataclass(frozen=True)
class ShootingResult:
    """Switching values q^s that solve eq. (8) for a fixed order and start values."""

    status: ShootingStatus
    message: str
    method: str
    order: tuple[int, ...]
    start_values: tuple[float, ...]
    switch_values: np.ndarray
    final: np.ndarray
    residual: np.ndarray
    T: float
    iterations: int
    simulations: int
    seconds: float
    simulation: SimulationResult | None
    simulation_status: SimulationStatus = SimulationStatus.SUCCESS
    #: t_i^f of each joint in the simulation at the solution (s), as FinalState.t_stop: 0
    #: for zero-travel joints, the end of the simulation for a joint that did not stop.
    t_stop: np.ndarray | None = None

    @property
    def success(self) -> bool:
        return self.status is ShootingStatus.CONVERGED

    @property
    def feasible(self) -> bool:
        """Converged and the motion is valid (no holding force outside its bounds)."""
        return self.success and self.simulation_status is SimulationStatus.SUCCESS

    @property
    def max_residual(self) -> float:
        return float(np.max(np.abs(self.residual))) if self.residual.size else 0.0

    @property
    def control(self) -> PControl:
        return PControl(self.order, self.start_values, tuple(float(v) for v in self.switch_values))


class _Problem:
    """F(x) - q^f in normalised coordinates over the moving joints; counts simulations."""

    def __init__(self, sim: Simulator, order, start_values):
        model = sim.model
        self.sim, self.order, self.start_values = sim, tuple(order), tuple(start_values)
        try:
            layout = _layout(model.task, model.bounds, self.order)
        except TypeError:  # a task or bounds holding lists: not hashable, not cached
            layout = _layout.__wrapped__(model.task, model.bounds, self.order)
        self.q0, self.qf, self.moving, self.travel, self.guess = layout
        self.simulations = 0
        self.last_status = SimulationStatus.SUCCESS

    def switch_values(self, x: np.ndarray) -> np.ndarray:
        s = self.q0.copy()
        s[self.moving] = self.q0[self.moving] + x * self.travel
        s[self.moving] = np.where(x >= 1.0, self.qf[self.moving], s[self.moving])
        return s

    def residual(self, x: np.ndarray) -> np.ndarray | None:
        """(F - q^f)/travel on the moving joints, or None if the simulation failed."""
        self.simulations += 1
        state = self.sim.final(self.order, self.start_values, self.switch_values(x))
        self.last_status = state.status
        if state.status not in COMPLETE or not np.all(np.isfinite(state.F)):
            return None
        return (state.F[self.moving] - self.qf[self.moving]) / self.travel


@functools.lru_cache(maxsize=4096)
def _layout(task, bounds, order: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    """q^0, q^f, the moving joints (increasing), their travel and initial_switch_fraction, for
    one task, bounds and order (read-only arrays; a shooting solve's per-call set-up)."""
    q0, qf = np.asarray(task.start, float), np.asarray(task.target, float)
    moving = np.array(sorted(order), dtype=int)
    guess = initial_switch_fraction(SimpleNamespace(task=task, bounds=bounds), moving)
    arrays = (q0, qf, moving, (qf - q0)[moving], guess)
    for a in arrays:
        a.flags.writeable = False
    return arrays


def initial_switch_fraction(model, moving: np.ndarray) -> np.ndarray:
    """Constant-inertia guess: the fraction of the travel spent accelerating, |R^d|/(|R^a|+|R^d|)."""
    signs = np.sign(np.asarray(model.task.target) - np.asarray(model.task.start))[moving]
    up, lo = np.asarray(model.bounds.upper)[moving], np.asarray(model.bounds.lower)[moving]
    accel = np.where(signs > 0, np.abs(up), np.abs(lo))
    decel = np.where(signs > 0, np.abs(lo), np.abs(up))
    return decel / (accel + decel)


def _restart_table(m: int) -> np.ndarray:
    rows = np.ascontiguousarray([np.random.default_rng(N_RETREATS + 1 + k).uniform(0.05, 0.95, m)
                                 for k in range(N_RESTARTS)], dtype=float).reshape(N_RESTARTS, m)
    rows.flags.writeable = False
    return rows


#: The restart points of up to 16 moving joints, drawn once at import (a solve must not pay
#: the generators' set-up): the first m draws of a generator do not depend on how many follow.
_RESTART_TABLE = _restart_table(16)


@functools.lru_cache(maxsize=None)
def _restarts(m: int) -> np.ndarray:
    """Newton's restart points after failed starts, (N_RESTARTS, m): row k uniform in
    [0.05, 0.95) from the generator seeded N_RETREATS + 1 + k (read-only, C-contiguous)."""
    if m > _RESTART_TABLE.shape[1]:
        return _restart_table(m)
    rows = np.ascontiguousarray(_RESTART_TABLE[:, :m])
    rows.flags.writeable = False
    return rows


def _solve(J: np.ndarray, r: np.ndarray) -> np.ndarray | None:
    """y with J y = r by Gaussian elimination with partial pivoting (the first largest
    |pivot|), or None if a pivot is exactly zero (LAPACK's singular case).

    The operations, in their order, of ``solve()`` in ``templates/c/dyngen_shoot.c``: the
    Python and C shootings take bit-identical Newton steps (a near-singular J near a stall
    would otherwise amplify two libraries' different roundings into different iterates).
    """
    A, b = J.tolist(), r.tolist()
    m = len(b)
    for c in range(m):
        piv = c
        for i in range(c + 1, m):
            if abs(A[i][c]) > abs(A[piv][c]):
                piv = i
        if A[piv][c] == 0.0:
            return None
        if piv != c:
            A[c], A[piv] = A[piv], A[c]
            b[c], b[piv] = b[piv], b[c]
        row = A[c]
        for i in range(c + 1, m):
            other = A[i]
            factor = other[c] / row[c]
            for k in range(c + 1, m):
                other[k] -= factor * row[k]
            b[i] -= factor * b[c]
    for c in range(m - 1, -1, -1):
        v = b[c]
        for k in range(c + 1, m):
            v -= A[c][k] * b[k]
        b[c] = v / A[c][c]
    return np.array(b)


def _newton(p: _Problem, x: np.ndarray, tol: np.ndarray, max_iterations: int):
    """Damped, projected Newton; returns (x, r, iterations, status)."""
    r = p.residual(x)
    trials = 0
    while r is None and trials < N_RETREATS + N_RESTARTS:  # find a point where the simulation succeeds
        trials += 1
        x = (0.5 * (x + p.guess) if trials <= N_RETREATS
             else _restarts(x.size)[trials - N_RETREATS - 1].copy())
        r = p.residual(x)
    if r is None:
        return x, None, 0, ShootingStatus.SIMULATION_FAILED
    for iteration in range(1, max_iterations + 1):
        if np.all(np.abs(r) <= tol):
            return x, r, iteration - 1, ShootingStatus.CONVERGED
        J = np.empty((x.size, x.size))
        for j in range(x.size):
            h = FD_STEP if x[j] + FD_STEP <= 1.0 else -FD_STEP
            xh = x.copy()
            xh[j] += h
            rh = p.residual(xh)
            if rh is None:
                h, xh = -h, x.copy()
                xh[j] += h
                rh = p.residual(xh)
            J[:, j] = (rh - r) / h if rh is not None else 0.0
        y = _solve(J, r)
        dx = -r if y is None else -y  # singular: F_i increases with q_i^s, a diagonal step
        if not np.all(np.isfinite(dx)):
            dx = -r
        norm = np.max(np.abs(r) / tol)
        alpha = 1.0
        for _ in range(MAX_BACKTRACKS):
            x_new = np.clip(x + alpha * dx, 0.0, 1.0)
            r_new = p.residual(x_new)
            if r_new is not None and np.max(np.abs(r_new) / tol) < norm:
                break
            alpha *= 0.5
        else:
            return x, r, iteration, ShootingStatus.STALLED
        x, r = x_new, r_new
    if np.all(np.abs(r) <= tol):
        return x, r, max_iterations, ShootingStatus.CONVERGED
    return x, r, max_iterations, ShootingStatus.NO_CONVERGENCE


def _bisection(p: _Problem, tol: np.ndarray, max_iterations: int):
    """The paper's CORRECTION loop (module docstring); returns (x, r, iterations, status).

    ``max_iterations`` bounds the sweeps over the joints.
    """
    m = p.moving.size
    x = p.guess.copy()
    position = {int(j): k for k, j in enumerate(p.moving)}
    sequence = [position[int(j)] for j in p.order]
    r = p.residual(x)
    if r is None and p.last_status is SimulationStatus.STALL:
        return x, None, 0, ShootingStatus.SIMULATION_FAILED
    for sweep in range(1, max_iterations + 1):
        if r is not None and np.all(np.abs(r) <= tol):
            return x, r, sweep - 1, ShootingStatus.CONVERGED
        for i in sequence:
            if r is not None and abs(r[i]) <= tol[i]:
                continue
            lo, hi = 0.0, 1.0
            for _ in range(MAX_HALVINGS):
                x[i] = 0.5 * (lo + hi)
                r = p.residual(x)
                if r is None:  # no stop or a failed motion: treat as an overshoot
                    if p.last_status is SimulationStatus.STALL:
                        return x, None, sweep, ShootingStatus.SIMULATION_FAILED
                    hi = x[i]
                    continue
                if abs(r[i]) <= tol[i]:
                    break
                if r[i] > 0:
                    hi = x[i]
                else:
                    lo = x[i]
    if r is not None and np.all(np.abs(r) <= tol):
        return x, r, max_iterations, ShootingStatus.CONVERGED
    return x, r, max_iterations, ShootingStatus.NO_CONVERGENCE


METHODS = {"newton": _newton, "bisection": _bisection}


def shoot(compiled, order, start_values, *, config: ShootConfig = ShootConfig(),
          simulator: Simulator | None = None, initial: np.ndarray | None = None,
          full_result: bool = True) -> ShootingResult:
    """Solve eq. (8) for the switching values of the P-control (``order``, ``start_values``).

    Parameters
    ----------
    compiled : CompiledModel
        The model (its task gives q^0, q^f and eps).
    order : sequence of int
        0-based start order of the moving joints.
    start_values : sequence of float
        p, ``len(order) - 1`` values (units of the previous joint in the order).
    config : ShootConfig
        Method (``newton`` | ``bisection``), tolerance, iteration limit, integrator settings.
    simulator : Simulator, optional
        Reuse an existing simulator (hot loops).
    initial : ndarray, shape (n,), optional
        Starting switching values (warm start, Newton only).
    full_result : bool
        Also simulate the solution once more with events (``simulation`` field).

    Raises
    ------
    ShootingError
        Bad order or start values (one-line message).
    """
    if config.method not in METHODS:
        raise ShootingError(f"`method` {config.method!r} is unknown (choose from {', '.join(METHODS)})")
    t0 = time.perf_counter()
    sim = simulator or Simulator(compiled, config.simulate)
    model = sim.model
    _validate(model, order, start_values)
    p = _Problem(sim, order, start_values)
    tol_abs = np.asarray(model.task.tolerance, float)[p.moving]  # eps of eq. (9)
    if config.tol is not None:
        tol_abs = np.minimum(tol_abs, config.tol)
    tol = tol_abs / np.abs(p.travel)
    shooter = None if config.engine == "python" or p.moving.size == 0 else sim.shooter()
    if config.engine == "native" and shooter is None and p.moving.size:
        raise ShootingError(f"`engine` 'native': the {type(sim).__name__} backend has no native "
                            "shooting solver (use engine 'auto' or 'python')")
    guess = p.guess
    x0 = guess
    if config.method == "newton" and initial is not None:
        x0 = np.clip((np.asarray(initial, float)[p.moving] - p.q0[p.moving]) / p.travel, 0.0, 1.0)
    if shooter is not None:
        return _native(shooter, p, config, tol, tol_abs, guess, x0, full_result, t0)
    if p.moving.size == 0:
        x, r, iterations, status = np.zeros(0), np.zeros(0), 0, ShootingStatus.CONVERGED
    elif config.method == "bisection":
        x, r, iterations, status = _bisection(p, tol, config.max_iterations)
    else:
        x, r, iterations, status = _newton(p, x0.copy(), tol, config.max_iterations)
    switch = p.switch_values(x)
    simulation = None
    if full_result:
        simulation = sim.run(PControl(tuple(order), tuple(start_values), tuple(float(v) for v in switch)))
        p.simulations += 1
        final, T, sim_status = simulation.final, simulation.T, simulation.status
        t_stop = _finish_times(simulation, p.moving, p.q0.size)
    else:
        state = sim.final(order, start_values, switch)
        p.simulations += 1
        final, T, sim_status, t_stop = state.F.copy(), state.T, state.status, state.t_stop.copy()
    return _result(p, config, status, switch, final, T, iterations, p.simulations, simulation, sim_status,
                   t_stop, t0, tol_abs)


def _finish_times(simulation: SimulationResult, moving: np.ndarray, n: int) -> np.ndarray:
    """FinalState.t_stop of a full result: each moving joint's stop event, else the end of the
    simulation (T, the latest time reached); 0 for zero-travel joints."""
    t = np.zeros(n)
    t[moving] = simulation.T
    for event in simulation.events:
        if event.kind == "stop":
            t[event.joint] = event.t
    return t


def _native(shooter, p: _Problem, config: ShootConfig, tol: np.ndarray, tol_abs: np.ndarray,
            guess: np.ndarray, x0: np.ndarray, full_result: bool, t0: float) -> ShootingResult:
    """The whole solve in one call of the simulator's native shooter, then the same result."""
    out = shooter.solve(config.method, p.order, p.start_values, p.moving, tol, guess, x0,
                        max_iterations=config.max_iterations, fd_step=FD_STEP, max_backtracks=MAX_BACKTRACKS,
                        max_halvings=MAX_HALVINGS, n_retreats=N_RETREATS, restarts=_restarts(p.moving.size))
    simulation = shooter.last_simulation() if full_result else None
    state = out.state
    final = simulation.final if full_result else state.F.copy()
    return _result(p, config, SHOOTING_CODES[out.code], out.switch_values, final, state.T, out.iterations,
                   out.simulations, simulation, state.status, state.t_stop.copy(), t0, tol_abs)


def _result(p: _Problem, config: ShootConfig, status: ShootingStatus, switch: np.ndarray, final: np.ndarray,
            T: float, iterations: int, simulations: int, simulation: SimulationResult | None,
            sim_status: SimulationStatus, t_stop: np.ndarray, t0: float, tol_abs: np.ndarray) -> ShootingResult:
    """The result, with the status following the final residual against ``tol_abs`` (rad or m)."""
    residual = final - p.qf
    if status is ShootingStatus.CONVERGED and not _confirmed(residual[p.moving], tol_abs):
        status = ShootingStatus.NOT_CONFIRMED  # the status follows the reported residual
    message = status.value
    if status is ShootingStatus.CONVERGED and p.moving.size:
        message += f" (tol = {np.max(tol_abs):.1e})"
    if status is ShootingStatus.NOT_CONFIRMED:
        message += f" (max|F - q^f| = {np.max(np.abs(residual[p.moving])):.2e} > tol = {np.min(tol_abs):.2e})"
    if sim_status is not SimulationStatus.SUCCESS:
        message += f"; simulation: {sim_status.name}: {sim_status.value}"
    return ShootingResult(status=status, message=message, method=config.method, order=p.order,
                          start_values=tuple(float(v) for v in p.start_values), switch_values=switch,
                          final=final, residual=residual, T=float(T), iterations=iterations,
                          simulations=simulations, seconds=time.perf_counter() - t0, simulation=simulation,
                          simulation_status=sim_status, t_stop=t_stop)


def _confirmed(residual: np.ndarray, tol_abs: np.ndarray) -> bool:
    """|F_i - q_i^f| <= tol_i on every moving joint, with finite values (rounding slack 1e-12 relative)."""
    return bool(np.all(np.isfinite(residual)) and np.all(np.abs(residual) <= tol_abs * (1 + 1e-12)))


def _validate(model, order, start_values) -> None:
    validate_control(model, PControl(tuple(order), tuple(start_values), ()), names=SHOOT_NAMES,
                     error=ShootingError, check_switch=False)
