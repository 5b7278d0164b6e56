"""The per-order search over start values: against exhaustive grids, an independent root
finder, closed forms (the lower bound) and the fixed-structure NLP (verification)."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import brentq

from dyngen.bounds import decoupled_joints, decoupled_solo_times, order_lower_bound
from dyngen.build import build_model
from dyngen.model import load_model
from dyngen.shoot import shoot
from dyngen.simulate import PControl, Simulator, simulate
from dyngen.synthesize import OrderStatus, SynthesisConfig, _OrderSearch, all_orders, optimize_order
from dyngen.verify import VerificationStatus, verify_best

WRIST3 = """
[model]
name = "polarwrist"
coordinates = ["q1", "q2", "q3"]
[parameters]
J = 193.0
m2 = 97.0
M = 100.0
a = 1.0
Jw = 4.0
c = 30.0
[energy]
kinetic = "(J + m2*q2**2 + M*(q2 + a)**2 + c*q2**2)*q1_dot**2/2 + (m2 + M)*q2_dot**2/2 + (Jw + c*q2**2)*q3_dot**2/2 + (Jw + c*q2**2)*q1_dot*q3_dot"
potential = "0"
[actuators]
upper = [600.0, 500.0, 60.0]
lower = [-600.0, -500.0, -60.0]
[task]
start = [0.0, 0.0, 0.0]
target = [2.0, 1.0, 1.5]
tolerance = [0.01, 0.01, 0.01]
"""


@pytest.fixture(scope="module")
def wrist3(tmp_path_factory):
    """A coupled 3-joint model: polar plus a wrist whose inertia grows with q2 and couples to q1."""
    path = tmp_path_factory.mktemp("models") / "wrist3.toml"
    path.write_text(WRIST3)
    return build_model(load_model(path))


def _grid(compiled, order, points):
    """T on a points x points grid of normalised start values (inf where infeasible)."""
    search = _OrderSearch(compiled, order, SynthesisConfig(), Simulator(compiled))
    xs = np.linspace(0.0, 1.0, points)
    return np.array([[search.T(np.array([x, y])) for y in xs] for x in xs]), search


def _check_against_grid(compiled, points):
    sim = Simulator(compiled)
    for order in all_orders(compiled.model):
        res = optimize_order(compiled, order, SynthesisConfig(), sim)
        grid, search = _grid(compiled, order, points)
        if not np.isfinite(grid).any():
            continue
        assert res.status is OrderStatus.OPTIMAL, (order, res.message, res.certificate)
        # no grid point is faster than the search's optimum (each grid point is a real P-control)
        assert res.T <= grid.min() + 1e-9, (order, res.T, grid.min())
        # the optimum is a real P-control: an independent simulation of it gives the same T and q^f
        run = simulate(compiled, PControl(tuple(order), res.start_values, tuple(res.switch_values)))
        assert run.success and abs(run.T - res.T) < 1e-12
        assert np.max(np.abs(run.final - np.asarray(compiled.model.task.target))) < 1e-9
        # and no point of a fine grid around it is faster (to the shooting noise)
        u = search.u_of(res.start_values)
        for dx in np.linspace(-1e-4, 1e-4, 5):
            for dy in np.linspace(-1e-4, 1e-4, 5):
                assert search.T(np.clip(u + [dx, dy], 0.0, 1.0)) >= res.T - 1e-9, (order, dx, dy)


def test_search_beats_a_grid_on_cylindrical(compiled_models):
    _check_against_grid(compiled_models("cylindrical"), 11)


@pytest.mark.slow
def test_search_beats_a_dense_grid_on_a_coupled_three_joint_model(wrist3):
    _check_against_grid(wrist3, 21)


def test_polar_optimum_is_the_equal_finish_root(compiled_models):
    """The kink t_1^f(p) = t_2^f(p) found by Brent's method on plain shooting solves."""
    compiled = compiled_models("polar")
    sim = Simulator(compiled)

    def gap(p):
        res = shoot(compiled, (0, 1), (p,), simulator=sim, full_result=False)
        assert res.feasible
        stops = sim.final((0, 1), (p,), res.switch_values).t_stop
        return stops[0] - stops[1]

    p_ref = brentq(gap, 0.9, 1.1, xtol=1e-13, rtol=1e-15)
    T_ref = shoot(compiled, (0, 1), (p_ref,), simulator=sim).T
    res = optimize_order(compiled, (0, 1), SynthesisConfig(), sim)
    assert res.status is OrderStatus.OPTIMAL
    assert abs(res.start_values[0] - p_ref) < 1e-9
    assert abs(res.T - T_ref) < 1e-9
    assert abs(res.T - 2.1147) < 5e-5 and abs(res.start_values[0] - 1.0005) < 5e-5
    checks = res.checks
    assert checks.active == (0, 1) and checks.equal_finish_residual < 1e-9
    assert checks.kkt and not checks.faster_neighbour and checks.neighbour_gain > 0
    doc = checks.to_dict()
    assert doc["active_joints"] == [1, 2] and doc["kkt"] and not doc["faster_neighbour"]


def test_status_follows_the_certificate(compiled_models):
    """Without local iterations the scan's best point is not the minimum: a neighbour is
    faster, and the result says so instead of "optimal"."""
    compiled = compiled_models("polar")
    res = optimize_order(compiled, (0, 1), SynthesisConfig(max_iterations=0, restarts=0))
    assert res.checks.faster_neighbour
    assert res.status is OrderStatus.UNCERTIFIED and not res.certified
    assert res.success  # still a real P-control, with a real T
    assert "faster" in res.message


def test_lower_bound_of_a_decoupled_joint_is_its_closed_form_time(compiled_models):
    """Cylindrical q3 (407 kg against gravity, +-6000 N) is decoupled: bang-bang over 0.5 m."""
    compiled = compiled_models("cylindrical")
    assert decoupled_joints(compiled) == (2,)
    assert decoupled_joints(compiled_models("polar")) == ()
    m, g, R, D = 407.0, 9.81, 6000.0, 0.5
    a1, a2 = (R - m * g) / m, (R + m * g) / m
    d = math.sqrt(2 * D * a2 / (a1 * (a1 + a2))) + math.sqrt(2 * D * a1 / (a2 * (a1 + a2)))
    bound = order_lower_bound(compiled, (0, 1, 2))
    assert bound.solo_times[0][0] == 2 and abs(bound.solo_times[0][1] - d) < 1e-9
    assert d * (1 - 2e-6) < bound.value < d
    assert order_lower_bound(compiled_models("polar"), (0, 1)).value == 0.0


def test_lower_bound_holds_on_exhaustive_grids_and_prunes_a_dominated_task(compiled_models):
    compiled = compiled_models("cylindrical")
    solo = decoupled_solo_times(compiled)
    for order in all_orders(compiled.model):
        grid, _ = _grid(compiled, order, 7)
        assert order_lower_bound(compiled, order, solo_times=solo).value <= grid.min()
    # q3 travels 0.9 m with bounds +-4060 N (67 N above its weight): it takes 3.3 s, longer
    # than joints 1 and 2 need even when they start together, so every order's optimum is
    # the bound: the first order's result prunes all others.
    model = compiled.model
    slow = replace(model, task=replace(model.task, target=(2.0, 1.0, 0.9)),
                   bounds=replace(model.bounds, upper=(600.0, 500.0, 4060.0), lower=(-600.0, -500.0, -4060.0)))
    dominated = build_model(slow)
    bound = order_lower_bound(dominated, (0, 1, 2))
    for order in all_orders(slow)[:3]:
        res = optimize_order(dominated, order, SynthesisConfig())
        assert res.status is OrderStatus.OPTIMAL
        assert bound.value <= res.T <= bound.value + 2e-8 * res.T
        assert bound.prunes(res.T)
    assert not order_lower_bound(compiled, (0, 1, 2)).prunes(2.1147)


@pytest.mark.parametrize("name", ["polar", "cylindrical"])
def test_verification_by_the_fixed_structure_nlp_agrees(name, compiled_models):
    compiled = compiled_models(name)
    best = min((optimize_order(compiled, o) for o in all_orders(compiled.model)), key=lambda r: r.T)
    v = verify_best(compiled, best)
    assert v.status is VerificationStatus.AGREES, v.message
    assert abs(v.T_nlp - best.T) <= 1e-6


def test_verification_refutes_a_non_optimal_start_value(compiled_models):
    compiled = compiled_models("polar")
    best = optimize_order(compiled, (0, 1))
    off = shoot(compiled, (0, 1), (0.8,))
    v = verify_best(compiled, replace(best, start_values=(0.8,), shooting=off, T=off.T))
    assert v.status is VerificationStatus.SEARCH_NOT_OPTIMAL, v.message
    assert v.T_nlp < off.T - 1e-3
    assert abs(v.T_nlp - best.T) <= 1e-6


def test_linear_minimax_matches_scipy_linprog():
    """The trust-region subproblem min_d max_i (t_i + G_i d) over a box, against HiGHS."""
    from scipy.optimize import linprog

    from dyngen.minimax import linear_minimax as _linear_minimax

    rng = np.random.default_rng(7)
    for trial in range(400):
        m, k = int(rng.integers(1, 6)), int(rng.integers(1, 8))
        t = rng.random(k) * rng.choice([1e-6, 1.0, 10.0])
        G = rng.standard_normal((k, m)) * rng.choice([1e-3, 1.0, 100.0])
        if trial % 5 == 0:
            G[:, rng.integers(m)] = 0.0
        r = rng.choice([1e-6, 1e-3, 0.25, 1.0])
        u = rng.choice([0.0, 0.5, 1.0], m) if trial % 3 == 0 else rng.random(m)
        lo, hi = np.maximum(-r, -u), np.minimum(r, 1.0 - u)
        d, value = _linear_minimax(t, G, lo, hi)
        assert np.all(d >= lo) and np.all(d <= hi)
        assert abs(value - np.max(t + G @ d)) < 1e-15 * max(1.0, abs(value))
        c = np.zeros(m + 1)
        c[-1] = 1.0
        ref = linprog(c, A_ub=np.hstack([G, -np.ones((k, 1))]), b_ub=-t,
                      bounds=list(zip(lo, hi)) + [(None, None)], method="highs")
        ref_value = float(np.max(t + G @ np.clip(ref.x[:m], lo, hi)))  # HiGHS's s is feasible to 1e-7 only
        assert value <= ref_value + 1e-12 * max(1.0, abs(ref_value)), (trial, value, ref_value)


def test_optimize_cli_verifies_the_best_order_unless_told_not_to():
    """`optimize --json` carries the NLP check of the best order (polar agrees to 1e-6 s);
    `--no-verify` leaves it out."""
    import json
    import subprocess
    import sys

    def run(*flags):
        proc = subprocess.run([sys.executable, "-m", "dyngen", "optimize", "polar", "--json", *flags],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout)

    doc = run()
    v = doc["verification"]
    assert v["status"] == "agrees" and abs(v["difference"]) <= 1e-6 and doc["status"] == "optimal"
    assert abs(v["T_search"] - doc["best"]["T"]) == 0.0
    assert run("--no-verify")["verification"] is None
