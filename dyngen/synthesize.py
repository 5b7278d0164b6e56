"""P0-control synthesis: minimise T over start orders and start values (section 2).

For each order (a permutation of the moving joints) the n-1 start values are optimised in
normalised form u in [0, 1]^(n-1) (0: simultaneous start, 1: start at the previous joint's
stop); each evaluation of T(u) is one shooting solve (eq. 8), warm-started from a
first-order prediction. T = max_i t_i^f is not smooth (at the optimum joints usually
finish together), so the search solves the epigraph form min s s.t. t_i^f(u) <= s:

1. start points: a scan of ``scan_points`` values (one start value), or the best of the
   box middle and corners followed by one sweep of coordinate scans (several);
2. trust-region sequential linear programming with finish-time gradients from the
   implicit function theorem on the shooting equation (n_moving + m simulations each);
   at a kink this is Newton's method on the equal-finish conditions;
3. a certificate (:class:`SearchCertificate`): KKT residual, equal-finish residual,
   bounds, and probes at p +- delta and along the linearised descent direction; a faster
   probe restarts the search, and the status is ``optimal`` only if no probe is faster.

See docs/DESIGN.md section 6. Joint indices are 0-based here.
"""
from __future__ import annotations

import enum
import itertools
import math
import time
from dataclasses import dataclass, replace

import numpy as np


from .minimax import linear_minimax as _linear_minimax
from .shoot import ShootConfig, ShootingResult, shoot
from .simulate import SimulationStatus, Simulator

INFEASIBLE_T = math.inf  # T where no valid P-control exists (s)
CERTIFY_DELTA = 1e-6  # start-value offset (units of the previous joint) of the neighbour probes
NEIGHBOUR_TOL = 1e-9  # a neighbour faster by more than this times max(1, T/s) refutes a minimum (s)
ACTIVE_TOL = 1e-6  # joints finishing within this of T (s) count as finishing last
STATIONARITY_TOL = 1e-6  # KKT: largest linearised descent (s per unit normalised start value)
STATIONARITY_RADIUS = 1e-3  # trust radius (normalised) of the stationarity LP
NEAR_WARM_START = 0.02  # max-norm distance in u of a first-order warm start counted as close
SCAN_TOL = 1e-5  # Newton tolerance (rad or m) of the scans that only choose start points
NEAR_ITERATIONS = 12  # Newton iterations allowed from a close warm start


@dataclass(frozen=True)
class SynthesisConfig:
    """Search settings.

    ``scan_points``: start values of the coarse scan of a single start value (and of each
    coordinate's scan when ``coordinate_scans``); ``start_tol``: stopping tolerance of the
    local search on the normalised start values u in [0, 1]; ``max_iterations``: trust-region
    iterations per local search; ``fd_step``: finite-difference step (normalised switching
    and start values) of the finish-time gradients; ``restarts``: local searches restarted
    from a faster neighbour found by the certificate. ``max_sweeps`` is kept for
    compatibility (no longer used).
    """

    orders: tuple[tuple[int, ...], ...] | None = None
    scan_points: int = 7
    start_tol: float = 1e-10
    max_sweeps: int = 6
    max_iterations: int = 60
    fd_step: float = 1e-6
    restarts: int = 3
    coordinate_scans: bool = True
    shoot: ShootConfig = ShootConfig()
    workers: int = 1

    def __post_init__(self):
        problems = []
        if not (isinstance(self.scan_points, int) and self.scan_points >= 2):
            problems.append(f"`scan_points` must be an integer >= 2, got {self.scan_points!r}")
        if not (0 < self.start_tol < 1e-2):
            problems.append(f"`start_tol` must be in (0, 0.01), got {self.start_tol!r}")
        if not (0 < self.fd_step < 1e-2):
            problems.append(f"`fd_step` must be in (0, 0.01), got {self.fd_step!r}")
        for key in ("max_iterations", "restarts"):
            if not (isinstance(getattr(self, key), int) and getattr(self, key) >= 0):
                problems.append(f"`{key}` must be an integer >= 0, got {getattr(self, key)!r}")
        if problems:
            raise ValueError("; ".join(problems))


@dataclass(frozen=True)
class SearchCertificate:
    """What was checked at an order's best start values.

    ``stationarity``: the largest decrease of the linearised T = max_i t_i^f over the box of
    start values within a normalised radius r, divided by r (s per unit normalised start
    value; 0 at a KKT point of the epigraph problem min s s.t. t_i^f(p) <= s); None without
    gradients. ``active``: the joints (0-based) finishing within ``ACTIVE_TOL`` of T;
    ``equal_finish_residual``: max |t_i^f - T| over them (s). ``at_bounds``: start values at
    an end of their range. ``neighbour_gain``: min over the probes p +- delta e_k (and along
    the linearised descent direction) of T(probe) - T(p) (s; inf if no probe was feasible);
    ``infeasible_neighbours``: probes without a valid P-control. ``faster_neighbour``: a
    probe was faster by more than ``NEIGHBOUR_TOL`` max(1, T): the point is not a minimum.
    """

    method: str
    stationarity: float | None
    active: tuple[int, ...]
    equal_finish_residual: float
    at_bounds: tuple[str, ...]
    neighbour_gain: float
    infeasible_neighbours: int
    faster_neighbour: bool
    restarts: int
    iterations: int

    @property
    def kkt(self) -> bool:
        return self.stationarity is not None and self.stationarity <= STATIONARITY_TOL

    def to_dict(self) -> dict:
        """JSON form (joints numbered from 1; inf as None)."""
        finite = lambda x: None if x is None or not math.isfinite(x) else float(x)  # noqa: E731
        return {"method": self.method, "kkt_residual": finite(self.stationarity), "kkt": self.kkt,
                "active_joints": [j + 1 for j in self.active],
                "equal_finish_residual": finite(self.equal_finish_residual), "at_bounds": list(self.at_bounds),
                "neighbour_gain": finite(self.neighbour_gain), "infeasible_neighbours": self.infeasible_neighbours,
                "faster_neighbour": self.faster_neighbour, "restarts": self.restarts,
                "iterations": self.iterations}

    def text(self) -> str:
        if not self.iterations and not self.active and self.stationarity is None and self.neighbour_gain == 0.0:
            return self.method
        parts = [self.method]
        if len(self.active) > 1:
            joints = " and ".join(str(j + 1) for j in self.active)
            parts.append(f"equal finish of joints {joints} (|t_i^f - T| <= {self.equal_finish_residual:.1e} s)")
        parts.extend(f"boundary minimum ({b})" for b in self.at_bounds)
        if self.stationarity is not None:
            parts.append(f"KKT residual {self.stationarity:.1e} s" + ("" if self.kkt else " (not stationary)"))
        if self.neighbour_gain == math.inf:
            parts.append("no feasible neighbour: the optimum lies on the boundary of the feasible start values")
        elif self.faster_neighbour:
            parts.append(f"a neighbour is faster by {-self.neighbour_gain:.2e} s")
        else:
            parts.append(f"T(neighbours) - T(p) >= {self.neighbour_gain:.2e} s: no neighbour is faster")
        if self.infeasible_neighbours and self.neighbour_gain != math.inf:
            parts.append(f"{self.infeasible_neighbours} neighbour(s) infeasible: the optimum lies on the "
                         "boundary of the feasible start values, e.g. a holding force at its bound")
        return "; ".join(parts)


class OrderStatus(enum.Enum):
    """Outcome of the search over one order; the value is the fix-it message, and
    :attr:`label` (``optimal``, ``uncertified``, ``infeasible``) the string of the JSON and
    the tables."""

    OPTIMAL = "minimum-time P-control for this order (see the certificate)"
    UNCERTIFIED = ("a valid P-control, but a certificate probe found a faster neighbour: not a "
                   "certified minimum; raise SynthesisConfig.restarts or max_iterations")
    INFEASIBLE = ("no valid P-control found for this order (no shooting solution, or a holding "
                  "force outside its bounds); try another order, other bounds, or a looser tol")

    @property
    def label(self) -> str:
        return self.name.lower()

    def __str__(self) -> str:
        return self.label


@dataclass(frozen=True)
class OrderResult:
    """The best P-control of one start order.

    ``certificate`` is the human-readable summary of ``checks`` (what was verified at the
    best start values); ``status`` is ``optimal`` only when no probe refuted the minimum,
    ``uncertified`` for a valid P-control whose minimum a probe refuted (its T is still
    that of a real P-control, so it competes for the P0-control), ``infeasible`` without one.
    """

    order: tuple[int, ...]
    start_values: tuple[float, ...]
    shooting: ShootingResult | None
    T: float
    status: OrderStatus
    message: str
    certificate: str
    scan: tuple[tuple[tuple[float, ...], float], ...]
    shoots: int
    simulations: int
    seconds: float
    checks: SearchCertificate | None = None

    @property
    def success(self) -> bool:
        """A valid P-control was found (``optimal`` or ``uncertified``): its T is real."""
        return self.status in (OrderStatus.OPTIMAL, OrderStatus.UNCERTIFIED)

    @property
    def certified(self) -> bool:
        """No certificate check refuted the minimum."""
        return self.status is OrderStatus.OPTIMAL

    @property
    def switch_values(self) -> np.ndarray | None:
        return None if self.shooting is None else self.shooting.switch_values

    @property
    def final(self) -> np.ndarray | None:
        return None if self.shooting is None else self.shooting.final


@dataclass(frozen=True)
class SynthesisResult:
    """P0-control: the best order (``best``, None if no P-control exists) and every order."""

    best: OrderResult | None
    orders: tuple[OrderResult, ...]
    simulations: int
    seconds: float


def moving_joints(model) -> tuple[int, ...]:
    return tuple(int(i) for i in np.flatnonzero(np.asarray(model.task.target) != np.asarray(model.task.start)))


def all_orders(model) -> tuple[tuple[int, ...], ...]:
    """Every order as a tuple (small searches only; the search itself generates them lazily,
    :func:`dyngen.campaign.iter_orders`)."""
    return tuple(itertools.permutations(moving_joints(model)))


@dataclass
class _Point:
    """One solved start value: the shooting result, the finish times of the moving joints
    (s) and, once computed, their gradient and the switching values' sensitivity in u."""

    result: ShootingResult
    t: np.ndarray | None
    grad: np.ndarray | None = None  # dt/du, (moving, m)
    sens: np.ndarray | None = None  # dq^s/du on the moving joints, (moving, m)


class _OrderSearch:
    """T(u) for one order in normalised start values u in [0, 1]^m, memoised, with
    predicted warm starts, finish-time gradients by the implicit function theorem, and
    counters. u_k = 0 is a simultaneous start, u_k = 1 a start at the previous joint's stop;
    p_k = q^0 + u_k (q^f - q^0) of joint order[k]."""

    def __init__(self, compiled, order, config: SynthesisConfig, sim: Simulator):
        self.compiled, self.order, self.config = compiled, tuple(order), config
        self.sim = sim
        self.q0 = np.asarray(compiled.model.task.start, float)
        self.qf = np.asarray(compiled.model.task.target, float)
        self.ranges = [(float(self.q0[k]), float(self.qf[k])) for k in self.order[:-1]]  # (q^0, q^f) of order[k]
        self.moving = np.array(sorted(self.order), dtype=int)
        self.travel = (self.qf - self.q0)[self.moving]
        self.m = len(self.ranges)
        self.cache: dict[tuple[float, ...], _Point] = {}
        self.coarse: dict[tuple[float, ...], ShootingResult] = {}  # scans, solved to SCAN_TOL
        self.shoots = 0
        self.simulations = 0

    def p_of(self, u) -> tuple[float, ...]:
        u = np.clip(np.asarray(u, float), 0.0, 1.0)
        return tuple(a if x == 0.0 else (b if x == 1.0 else a + x * (b - a))
                     for x, (a, b) in zip(u, self.ranges))

    def u_of(self, p) -> np.ndarray:
        return np.array([(v - a) / (b - a) for v, (a, b) in zip(p, self.ranges)])

    def point(self, u, guess: np.ndarray | None = None) -> _Point:
        """The solved point at u; ``guess``: switching values to start Newton from (else
        the prediction from the nearest solved point)."""
        key = self.p_of(u)
        if key not in self.cache:
            warm, distance = self._predict(self.u_of(key))
            if guess is not None:
                warm, distance = guess, math.inf
            if key in self.coarse and self.coarse[key].feasible:  # solved to SCAN_TOL already
                warm, distance = self.coarse[key].switch_values, 0.0
            near = warm is not None and distance <= NEAR_WARM_START
            # From a close predicted warm start Newton converges in one or two iterations;
            # a solve that needs many more is beyond the feasible set's edge (no P-control).
            config = replace(self.config.shoot, max_iterations=min(self.config.shoot.max_iterations,
                                                                   NEAR_ITERATIONS)) if near else self.config.shoot
            res = shoot(self.compiled, self.order, key, config=config, simulator=self.sim,
                        initial=warm, full_result=False)
            t = res.t_stop[self.moving]  # finish times of the solution's simulation
            if not res.success and warm is not None and not near:  # a poor warm start: retry from the default guess
                self.simulations += res.simulations
                res = shoot(self.compiled, self.order, key, config=self.config.shoot, simulator=self.sim,
                            full_result=False)
                t = res.t_stop[self.moving]
            self.shoots += 1
            self.simulations += res.simulations
            self.cache[key] = _Point(res, t if res.feasible else None)
        return self.cache[key]

    def coarse_T(self, u, guess: np.ndarray | None = None) -> tuple[float, np.ndarray | None]:
        """T(u) (s) from a shooting solve to ``SCAN_TOL`` only (for choosing start points):
        (T, switching values), (inf, None) where infeasible. A precise solve at u, if any,
        is used instead; a coarse solve warm-starts a later precise one."""
        key = self.p_of(u)
        if key in self.cache:
            pt = self.cache[key]
            return (pt.result.T, pt.result.switch_values) if pt.t is not None else (INFEASIBLE_T, None)
        if key not in self.coarse:
            if guess is None:
                guess, _ = self._predict(self.u_of(key))
            config = self.config.shoot
            if config.method == "newton" and config.tol is not None:
                config = replace(config, tol=max(config.tol, SCAN_TOL))
            res = shoot(self.compiled, self.order, key, config=config, simulator=self.sim, initial=guess,
                        full_result=False)
            self.shoots += 1
            self.simulations += res.simulations
            self.coarse[key] = res
        res = self.coarse[key]
        return (res.T, res.switch_values) if res.feasible else (INFEASIBLE_T, None)

    def _predict(self, u: np.ndarray) -> tuple[np.ndarray | None, float]:
        """Switching values predicted from the nearest solved point (first order if its
        sensitivity is known) and the distance (max norm in u) to it."""
        good = [(self.u_of(k), pt) for k, pt in self.cache.items() if pt.result.feasible]
        if not good:
            return None, math.inf
        uk, pt = min(good, key=lambda item: float(np.sum((item[0] - u) ** 2)))
        s = pt.result.switch_values.copy()
        if pt.sens is not None:
            lo, hi = np.minimum(self.q0, self.qf)[self.moving], np.maximum(self.q0, self.qf)[self.moving]
            s[self.moving] = np.clip(s[self.moving] + pt.sens @ (u - uk), lo, hi)
        return s, (float(np.max(np.abs(u - uk))) if pt.sens is not None else math.inf)

    def T(self, u) -> float:
        """T(u) (s); inf where no valid P-control exists (no convergence, holding force out of bounds)."""
        pt = self.point(u)
        return pt.result.T if pt.t is not None else INFEASIBLE_T

    def gradient(self, u) -> _Point | None:
        """The point at u with dt^f/du, by the implicit function theorem on F(q^s, p) = q^f.

        Forward differences of n_moving + m simulations at the shooting solution give
        A = dF/dx, B = dF/du, C = dt/dx and D = dt/du (x: normalised switching values);
        then dx/du = -A^-1 B and dt/du = D + C dx/du. None if a simulation fails or A is
        singular.
        """
        pt = self.point(u)
        if pt.t is None:
            return None
        if pt.grad is not None:
            return pt
        h = self.config.fd_step
        key = self.p_of(u)
        uu = self.u_of(key)
        s0 = pt.result.switch_values
        x0 = (s0[self.moving] - self.q0[self.moving]) / self.travel
        F0 = (pt.result.final[self.moving] - self.qf[self.moving]) / self.travel
        k = len(self.moving)
        A, C = np.empty((k, k)), np.empty((k, k))
        B, D = np.empty((k, self.m)), np.empty((k, self.m))
        for j in range(k):
            col = None
            for step in ((h, -h) if x0[j] + h <= 1.0 else (-h, h)):
                s = s0.copy()
                s[self.moving[j]] = self.q0[self.moving[j]] + (x0[j] + step) * self.travel[j]
                col = self._difference(key, s, step, F0, pt.t)
                if col is not None:
                    break
            if col is None:
                return None
            A[:, j], C[:, j] = col
        for j in range(self.m):
            col = None
            for step in ((h, -h) if uu[j] + h <= 1.0 else (-h, h)):
                if not 0.0 <= uu[j] + step <= 1.0:
                    continue
                trial = uu.copy()
                trial[j] += step
                col = self._difference(self.p_of(trial), s0, step, F0, pt.t)
                if col is not None:
                    break
            if col is None:
                return None
            B[:, j], D[:, j] = col
        try:
            dxdu = -np.linalg.solve(A, B)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(dxdu)):
            return None
        pt.grad = D + C @ dxdu
        pt.sens = self.travel[:, None] * dxdu
        return pt

    def _difference(self, p, s, step, F0, t0):
        self.simulations += 1
        state = self.sim.final(self.order, p, s)
        F = state.F
        if state.status is not SimulationStatus.SUCCESS:
            return None
        dF = ((F[self.moving] - self.qf[self.moving]) / self.travel - F0) / step
        dt = (state.t_stop[self.moving] - t0) / step
        return (dF, dt) if np.all(np.isfinite(dF)) and np.all(np.isfinite(dt)) else None

    def finish_times(self, u) -> np.ndarray | None:
        """t_i^f of the moving joints (s) at u; None where infeasible."""
        return self.point(u).t


def _local_search(search: _OrderSearch, u: np.ndarray, tol: float) -> tuple[np.ndarray, int]:
    """Trust-region sequential linear programming on the epigraph form min s s.t. t_i^f(u) <= s.

    Each iteration linearises every finish time at u (gradients from the implicit function
    theorem), minimises the linear model of max_i t_i^f over the box intersected with the
    trust region, and accepts the step if the true T decreases by at least a tenth of the
    predicted decrease. At a kink with m + 1 joints finishing together the step is Newton's
    on the equal-finish conditions (quadratic convergence); on a smooth or boundary arc the
    trust region shrinks onto the minimum. Returns (u, iterations).
    """
    T = search.T(u)
    radius = 0.25
    iterations = 0
    for iterations in range(1, search.config.max_iterations + 1):
        pt = search.gradient(u)
        if pt is None:
            break
        lo, hi = np.maximum(-radius, -u), np.minimum(radius, 1.0 - u)
        d, model = _linear_minimax(pt.t, pt.grad, lo, hi)
        predicted = T - model
        if predicted <= 1e-13 * max(T, 1.0) or float(np.max(np.abs(d))) <= tol:
            break
        trial = np.clip(u + d, 0.0, 1.0)
        T_new = search.T(trial)
        rho = (T - T_new) / predicted
        step = float(np.max(np.abs(d)))
        if rho >= 0.1:
            u, T = trial, T_new
            if rho >= 0.5 and step >= 0.9 * radius:
                radius = min(2.0 * radius, 1.0)
        else:
            if predicted <= 1e-10 * max(T, 1.0) and T_new >= T - 1e-12:
                break  # the model's decrease is at the noise level of the shooting solves
            radius = (0.25 if T_new < math.inf else 0.1) * step
            if radius <= tol:
                break
    return u, iterations


def _scan(search: _OrderSearch, u: np.ndarray, k: int, points: int) -> np.ndarray:
    """The best of ``points`` values of coordinate k on [0, 1] (others kept), or u, by
    coarse solves (:meth:`_OrderSearch.coarse_T`). Each solve starts from the switching
    values extrapolated linearly from the two previous scan points (secant predictor)."""
    best, (T_best, _) = u, search.coarse_T(u)
    previous: list[np.ndarray] = []
    lo, hi = np.minimum(search.q0, search.qf), np.maximum(search.q0, search.qf)
    for x in np.linspace(0.0, 1.0, points):
        trial = u.copy()
        trial[k] = x
        guess = np.clip(2.0 * previous[-1] - previous[-2], lo, hi) if len(previous) >= 2 else None
        T, switch = search.coarse_T(trial, guess)
        previous = previous + [switch] if switch is not None else []
        if T < T_best:
            best, T_best = trial, T
    return best


def _minimize_1d(search: _OrderSearch, tol: float) -> tuple[np.ndarray, int]:
    """One start value: a coarse scan of ``scan_points`` values over the previous joint's
    travel, then the trust-region search from the best scan point (at a kink it is
    Newton's method on t_a^f = t_b^f). Returns (u, iterations)."""
    u = _scan(search, np.array([0.5]), 0, search.config.scan_points)
    return _local_search(search, u, tol)


def _start_point(search: _OrderSearch) -> np.ndarray:
    """Several start values: the best of the middle of the box, a simultaneous start and a
    start of each joint at the previous joint's stop; optionally refined by one sweep of
    coordinate scans."""
    m = search.m
    cands = [np.full(m, 0.5), np.zeros(m), np.ones(m)]
    u = min(cands, key=lambda c: search.coarse_T(c)[0])
    if search.config.coordinate_scans:
        for k in range(m):
            u = _scan(search, u, k, search.config.scan_points)
    return u


def _certify(search: _OrderSearch, u: np.ndarray, T: float, restarts: int,
             iterations: int) -> tuple[SearchCertificate, np.ndarray | None]:
    """Check u: stationarity of the epigraph problem, the equal-finish residual, the
    boundary, and probes at p +- delta on every coordinate and along the linearised descent
    direction. Returns the certificate and the fastest refuting probe (None if none)."""
    method = ("scan + trust-region SLP on the epigraph form" if search.m else
              "single joint: no start values" if len(search.moving) else "no joint moves: nothing to search")
    t = search.finish_times(u)
    residual = math.inf if len(search.moving) else 0.0  # no joint moves: T = 0, nothing finishes
    if t is not None and t.size == 0:
        t = None
    active = tuple(int(search.moving[i]) for i in np.flatnonzero(t >= T - ACTIVE_TOL)) if t is not None else ()
    if t is not None:
        residual = float(np.max(T - t[t >= T - ACTIVE_TOL]))
    at_bounds = tuple(f"start {k + 1}: " + ("simultaneous start" if u[k] == 0.0 else "start at the previous joint's stop")
                      for k in range(search.m) if u[k] in (0.0, 1.0))
    stationarity, probes = None, []
    pt = search.gradient(u) if search.m else None
    if pt is not None:
        r = STATIONARITY_RADIUS
        d, model = _linear_minimax(pt.t, pt.grad, np.maximum(-r, -u), np.minimum(r, 1.0 - u))
        stationarity = max(T - model, 0.0) / r
        if stationarity > STATIONARITY_TOL and np.max(np.abs(d)) > 0:
            delta = CERTIFY_DELTA / min(abs(b - a) for a, b in search.ranges)
            probes.append(np.clip(u + d * (delta / np.max(np.abs(d))), 0.0, 1.0))
    for k, (a, b) in enumerate(search.ranges):
        for sign in (-1.0, 1.0):
            x = u[k] + sign * CERTIFY_DELTA / abs(b - a)
            if 0.0 <= x <= 1.0:
                trial = u.copy()
                trial[k] = x
                probes.append(trial)
    gain, blocked, faster = math.inf, 0, None
    for trial in probes:
        value = search.T(trial)
        blocked += value == math.inf
        if value - T < gain:
            gain = value - T
            if gain < -NEIGHBOUR_TOL * max(1.0, T):
                faster = trial
    if not probes:
        gain = 0.0
    cert = SearchCertificate(method=method, stationarity=stationarity, active=active,
                             equal_finish_residual=residual, at_bounds=at_bounds, neighbour_gain=gain,
                             infeasible_neighbours=blocked, faster_neighbour=faster is not None,
                             restarts=restarts, iterations=iterations)
    return cert, faster


def optimize_order(compiled, order, config: SynthesisConfig = SynthesisConfig(),
                   sim: Simulator | None = None) -> OrderResult:
    """The best start values and switching values for one order.

    One start value: a coarse scan then the trust-region search (:func:`_minimize_1d`);
    several: the trust-region search on the epigraph form from the best of a few corner
    points (:func:`_start_point`). The result is certified (:class:`SearchCertificate`); a
    probe that refutes the minimum restarts the search from it (``config.restarts`` times),
    and the status is ``uncertified`` if the last one is still refuted.
    """
    t0 = time.perf_counter()
    sim = sim or Simulator(compiled, config.shoot.simulate)
    search = _OrderSearch(compiled, order, config, sim)
    tol = config.start_tol
    if search.m == 0:
        u, iterations = np.zeros(0), 0
    elif search.m == 1:
        u, iterations = _minimize_1d(search, tol)
    else:
        u, iterations = _local_search(search, _start_point(search), tol)
    restarts = 0
    while True:
        T_u = search.T(u)
        if T_u == math.inf:
            break
        cert, faster = _certify(search, u, T_u, restarts, iterations)
        if faster is None or restarts >= config.restarts:
            break
        restarts += 1
        u, more = _local_search(search, faster, tol)
        iterations += more
    p = search.p_of(u)
    best = search.point(u).result
    scan = {k: (r.T if r.feasible else math.inf) for k, r in search.coarse.items()}
    scan.update({k: (pt.result.T if pt.t is not None else math.inf) for k, pt in search.cache.items()})
    scan = tuple(sorted(scan.items()))
    common = dict(order=tuple(order), start_values=tuple(float(v) for v in p), scan=scan)
    if search.T(u) == math.inf:
        return OrderResult(**common, shooting=best, T=math.inf, status=OrderStatus.INFEASIBLE,
                           message=f"no P-control found for this order: {best.message}",
                           certificate=f"no valid P-control at any of the {search.shoots} start values tried",
                           shoots=search.shoots, simulations=search.simulations,
                           seconds=time.perf_counter() - t0)
    full = shoot(compiled, order, p, config=config.shoot, simulator=sim, initial=best.switch_values)
    search.simulations += full.simulations
    if not (full.success and full.simulation.status is SimulationStatus.SUCCESS):
        status, message = OrderStatus.INFEASIBLE, full.message
    elif cert.faster_neighbour:
        status = OrderStatus.UNCERTIFIED
        message = (f"not certified: a neighbouring start value is faster by {-cert.neighbour_gain:.2e} s "
                   f"after {restarts} restart(s); raise SynthesisConfig.restarts or max_iterations")
    else:
        status, message = OrderStatus.OPTIMAL, "minimum-time P-control for this order"
    return OrderResult(**common, shooting=full, T=full.T, status=status, message=message,
                       certificate=cert.text(), shoots=search.shoots, simulations=search.simulations,
                       seconds=time.perf_counter() - t0, checks=cert)


def synthesize(compiled, *, config: SynthesisConfig = SynthesisConfig(), progress=None, campaign=None):
    """The P0-control: the minimum-time P-control over orders and start values.

    ``progress(done, total, order_result)`` is called after each order. With
    ``config.workers > 1`` orders run in parallel processes. ``campaign``
    (:class:`dyngen.campaign.CampaignConfig`) sets limits, output streams, resume and Dask;
    the search itself is :func:`dyngen.campaign.run_search`, which returns a
    :class:`dyngen.campaign.CampaignResult` (a :class:`SynthesisResult` with ``status``,
    ``orders_done`` and ``orders_total``).
    """
    from .campaign import CampaignConfig, run_search

    return run_search(compiled, config, campaign or CampaignConfig(), progress)
