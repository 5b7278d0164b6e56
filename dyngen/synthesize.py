"""P0-control synthesis: minimise T over start orders and start values (section 2).

For each order (a permutation of the moving joints) the n-1 start values p are optimised;
each evaluation of T(p) is one shooting solve (eq. 8), warm-started from the nearest
solved neighbour. T = max_i t_i^f is not smooth: at the optimum two joints usually finish
together. The 1-D search is therefore

1. a scan of ``scan_points`` start values over the previous joint's travel (from a
   simultaneous start to a start at its stop);
2. around the best scan point, if the last-finishing joint changes across the bracket, the
   equal-finish condition t_a^f(p) = t_b^f(p) is solved by Brent's method (the kink);
   otherwise T is minimised by bounded Brent (a smooth interior or a boundary minimum);
3. a certificate: T at p +- delta is not lower than at the optimum.

With two or more start values the 1-D search runs cyclically on each coordinate until no
coordinate improves T (coordinate descent). Joint indices are 0-based here.
"""
from __future__ import annotations

import enum
import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from .shoot import ShootConfig, ShootingResult, shoot
from .simulate import SimulationStatus, Simulator

INFEASIBLE_T = 1e6  # stand-in for T = inf inside the bounded scalar minimiser (s)
CERTIFY_DELTA = 1e-6  # start-value offset (units of the previous joint) for the optimality check


@dataclass(frozen=True)
class SynthesisConfig:
    """Search settings: orders (None = all), scan density, start-value tolerance."""

    orders: tuple[tuple[int, ...], ...] | None = None
    scan_points: int = 21
    start_tol: float = 1e-9
    max_sweeps: int = 6
    shoot: ShootConfig = ShootConfig()
    workers: int = 1


class OrderStatus(enum.Enum):
    """Outcome of the search over one order; the value is the fix-it message, and
    :attr:`label` (``optimal``, ``infeasible``) the string of the JSON and the tables."""

    OPTIMAL = "minimum-time P-control for this order (see the certificate)"
    INFEASIBLE = ("no valid P-control found for this order (no shooting solution, or a holding "
                  "force outside its bounds); try another order, other bounds, or a looser tol")

    @property
    def label(self) -> str:
        return self.name.lower()

    def __str__(self) -> str:
        return self.label


@dataclass(frozen=True)
class OrderResult:
    """The best P-control of one start order."""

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

    @property
    def success(self) -> bool:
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


class _OrderSearch:
    """T(p) for one order, memoised, with warm starts and counters."""

    def __init__(self, compiled, order, config: SynthesisConfig, sim: Simulator):
        self.compiled, self.order, self.config, self.sim = compiled, tuple(order), config, sim
        q0, qf = np.asarray(compiled.model.task.start), np.asarray(compiled.model.task.target)
        self.ranges = [(float(q0[k]), float(qf[k])) for k in self.order[:-1]]  # p_i in travel of order[i]
        self.cache: dict[tuple[float, ...], ShootingResult] = {}
        self.shoots = 0
        self.simulations = 0

    def solve(self, p: tuple[float, ...]) -> ShootingResult:
        key = tuple(min(max(float(v), lo), hi) for v, (lo, hi) in zip(p, map(sorted, self.ranges)))
        if key not in self.cache:
            warm = self._nearest(key)
            res = shoot(self.compiled, self.order, key, config=self.config.shoot, simulator=self.sim,
                        initial=None if warm is None else warm.switch_values, full_result=False)
            if not res.success and warm is not None:  # a poor warm start: retry from the default guess
                res = shoot(self.compiled, self.order, key, config=self.config.shoot, simulator=self.sim,
                            full_result=False)
                self.simulations += res.simulations
            self.shoots += 1
            self.simulations += res.simulations
            self.cache[key] = res
        return self.cache[key]

    def _nearest(self, key) -> ShootingResult | None:
        good = [(k, r) for k, r in self.cache.items() if r.feasible]
        if not good:
            return None
        return min(good, key=lambda kr: sum((a - b) ** 2 for a, b in zip(kr[0], key)))[1]

    def T(self, p) -> float:
        """T(p) (s); inf where no valid P-control exists (no convergence, holding force out of bounds)."""
        res = self.solve(tuple(p))
        return res.T if res.feasible else math.inf

    def finish_times(self, p) -> np.ndarray:
        """t_i^f of every joint (s) at start values p (one extra simulation)."""
        res = self.solve(tuple(p))
        state = self.sim.final(self.order, tuple(p), res.switch_values)
        self.simulations += 1
        return state.t_stop.copy()


def _minimize_1d(search: _OrderSearch, p: list[float], i: int, tol: float) -> tuple[float, str]:
    """Minimise T over coordinate i of p; returns (best value, how it was certified)."""
    a, b = sorted(search.ranges[i])
    grid = np.linspace(a, b, search.config.scan_points)
    values = []
    for v in grid:
        trial = list(p)
        trial[i] = float(v)
        values.append(search.T(trial))
    values = np.asarray(values)
    if not np.isfinite(values).any():
        return p[i], "no feasible start value"
    j = int(np.argmin(values))
    lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]

    def with_value(v):
        trial = list(p)
        trial[i] = float(v)
        return trial

    # The kink: the last joint to finish changes inside [lo, hi].
    if np.isfinite(values[max(j - 1, 0)]) and np.isfinite(values[min(j + 1, len(grid) - 1)]) and lo < hi:
        t_lo, t_hi = search.finish_times(with_value(lo)), search.finish_times(with_value(hi))
        last_lo, last_hi = int(np.argmax(t_lo)), int(np.argmax(t_hi))
        if last_lo != last_hi:
            def gap(v):
                t = search.finish_times(with_value(v))
                return t[last_lo] - t[last_hi]
            try:
                v = brentq(gap, lo, hi, xtol=tol, rtol=4 * np.finfo(float).eps)
                t = search.finish_times(with_value(v))
                return v, (f"equal finish of joints {last_lo + 1} and {last_hi + 1} "
                           f"(|t_{last_lo + 1}^f - t_{last_hi + 1}^f| = {abs(t[last_lo] - t[last_hi]):.1e} s)")
            except ValueError:
                pass
    res = minimize_scalar(lambda v: min(search.T(with_value(v)), INFEASIBLE_T), bounds=(lo, hi),
                          method="bounded", options={"xatol": tol})
    v = float(res.x)
    start_end, stop_end = search.ranges[i]  # q^0 and q^f of the previous joint in the order
    for end, how in ((start_end, "simultaneous start"), (stop_end, "start at the previous joint's stop")):
        if search.T(with_value(end)) <= search.T(with_value(v)):
            return end, f"boundary minimum ({how})"
    return v, "smooth minimum (bounded Brent)"


def optimize_order(compiled, order, config: SynthesisConfig = SynthesisConfig(),
                   sim: Simulator | None = None) -> OrderResult:
    """The best start values and switching values for one order."""
    t0 = time.perf_counter()
    sim = sim or Simulator(compiled, config.shoot.simulate)
    search = _OrderSearch(compiled, order, config, sim)
    p = [0.5 * (lo + hi) for lo, hi in search.ranges]
    certificates = ["single joint: no start values"] if not p else []
    for _sweep in range(config.max_sweeps if p else 0):
        before = list(p)
        certificates = []
        for i in range(len(p)):
            p[i], how = _minimize_1d(search, p, i, config.start_tol)
            certificates.append(how)
        if max(abs(x - y) for x, y in zip(p, before)) < 10 * config.start_tol or len(p) == 1:
            break
    best = search.solve(tuple(p))
    scan = tuple(sorted((k, r.T if r.feasible else math.inf) for k, r in search.cache.items()))
    if not best.feasible:
        return OrderResult(order=tuple(order), start_values=tuple(p), shooting=best, T=math.inf,
                           status=OrderStatus.INFEASIBLE, message=f"no P-control found for this order: {best.message}",
                           certificate="", scan=scan, shoots=search.shoots, simulations=search.simulations,
                           seconds=time.perf_counter() - t0)
    full = shoot(compiled, order, tuple(p), config=config.shoot, simulator=sim, initial=best.switch_values)
    search.simulations += full.simulations
    certificate = "; ".join(certificates) + _certify(search, p, full.T)
    optimal = full.success and full.simulation.status is SimulationStatus.SUCCESS
    status = OrderStatus.OPTIMAL if optimal else OrderStatus.INFEASIBLE
    message = "minimum-time P-control for this order" if optimal else full.message
    return OrderResult(order=tuple(order), start_values=tuple(float(v) for v in p), shooting=full, T=full.T,
                       status=status, message=message, certificate=certificate, scan=scan,
                       shoots=search.shoots, simulations=search.simulations, seconds=time.perf_counter() - t0)


def _certify(search: _OrderSearch, p: list[float], T: float) -> str:
    """Check T(p +- delta) >= T(p) on every coordinate inside the range."""
    if not p:
        return ""
    worst, blocked = math.inf, 0
    for i in range(len(p)):
        lo, hi = sorted(search.ranges[i])
        for d in (-CERTIFY_DELTA, CERTIFY_DELTA):
            if lo <= p[i] + d <= hi:
                trial = list(p)
                trial[i] += d
                value = search.T(trial)
                blocked += value == math.inf
                worst = min(worst, value - T)
    if worst == math.inf:
        return "; no feasible neighbour: the optimum lies on the boundary of the feasible start values"
    verdict = "no neighbour is faster" if worst >= -1e-9 else f"a neighbour is faster by {-worst:.2e} s"
    text = f"; T(p +- {CERTIFY_DELTA:g}) - T(p) >= {worst:.2e} s: {verdict}"
    if blocked:
        text += (f" ({blocked} neighbour(s) infeasible: the optimum lies on the boundary of the feasible "
                 "start values, e.g. a holding force at its bound)")
    return text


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
