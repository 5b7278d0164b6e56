"""P0 synthesis: the paper's Table 1, the optimum, and other models end to end."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from dyngen.paper import PAPER_BEST_T, TABLE1, recompute_table1
from dyngen.shoot import ShootConfig, shoot
from dyngen.synthesize import SynthesisConfig, all_orders, synthesize


@pytest.fixture(scope="module")
def table1(compiled_models):
    return recompute_table1(compiled_models("polar"))


def test_table1_rows_within_one_percent(table1):
    for row in table1.rows:
        assert row.ours.success, f"row {row.paper.no}: {row.ours.message}"
        assert row.ours.max_residual <= 1e-9, f"row {row.paper.no}: F misses q^f"
        assert abs(row.ours.T - row.paper.T) / row.paper.T < 0.01, (
            f"row {row.paper.no}: T = {row.ours.T:.4f}, paper {row.paper.T}")


def test_table1_closed_form_rows(table1):
    """Row 3 is fully sequential with constant inertias: T = T1 + T2 exactly."""
    row3 = table1.rows[2]
    assert abs(row3.ours.T - 3.2319173) < 1e-6


def test_p0_optimum_beats_paper_and_bisection_agrees(table1, compiled_models):
    best = table1.optimum.best
    assert best is not None and best.order == (0, 1)
    assert best.T <= PAPER_BEST_T
    assert np.all(np.abs(best.final - np.array([2.0, 1.0])) <= 1e-10)
    # The optimum is a kink of T(p): both joints finish together there.
    stops = {e.joint: e.t for e in best.shooting.simulation.events if e.kind == "stop"}
    assert abs(stops[0] - stops[1]) < 1e-8
    compiled = compiled_models("polar")
    eps = np.asarray(compiled.model.task.tolerance)
    bis = shoot(compiled, best.order, best.start_values, config=ShootConfig(method="bisection", tol=None))
    assert bis.success
    assert np.all(np.abs(bis.switch_values - best.switch_values) < eps)
    assert abs(bis.T - best.T) < 0.01 * best.T


def test_optimum_not_beaten_by_a_fine_scan(table1, compiled_models):
    compiled = compiled_models("polar")
    best = table1.optimum.best
    Ts = [shoot(compiled, (0, 1), (p,), full_result=False).T for p in np.linspace(0.8, 1.2, 41)]
    assert min(Ts) >= best.T - 1e-9


@pytest.mark.parametrize("name", ["cylindrical", "planar2r"])
def test_other_models_optimize_end_to_end(name, compiled_models):
    compiled = compiled_models(name)
    result = synthesize(compiled, config=SynthesisConfig(scan_points=11))
    assert len(result.orders) == len(all_orders(compiled.model))
    assert result.best is not None, [o.message for o in result.orders]
    best = result.best
    assert best.shooting.max_residual <= 1e-10
    assert best.T == min(o.T for o in result.orders if o.success)


def test_cli_table1_json():
    proc = subprocess.run([sys.executable, "-m", "dyngen", "table1", "--json"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert [r["no"] for r in doc["rows"]] == [r.no for r in TABLE1]
    assert set(doc["rows"][0]) >= {"no", "order", "start", "paper", "ours"}
    assert doc["optimum"]["T"] <= PAPER_BEST_T


def test_parallel_orders_give_the_same_optimum(compiled_models):
    compiled = compiled_models("polar")
    serial = synthesize(compiled, config=SynthesisConfig(scan_points=11))
    seen = []
    parallel = synthesize(compiled, config=SynthesisConfig(scan_points=11, workers=2),
                          progress=lambda done, total, res: seen.append((done, total)))
    assert seen == [(1, 2), (2, 2)]
    assert [o.order for o in parallel.orders] == [o.order for o in serial.orders]
    for a, b in zip(serial.orders, parallel.orders):
        assert abs(a.T - b.T) < 1e-12 and a.start_values == b.start_values


def test_table1_row2_needs_more_holding_force_than_the_bound(table1):
    """Row 2, order (2,1), p = 1: joint 2 is held at q2 = 1 m while joint 1 turns with
    I = J + m2 + 4 M = 690 kg m^2; the centrifugal load (m2 q2 + M (q2 + a)) q1dot^2 peaks at
    297 * 2 * (600/690) * 1 rad = 516.5 N > 500 N: the row is flagged, not hidden."""
    row2 = table1.rows[1]
    expected = 297.0 * 2 * (600.0 / 690.0) * 1.0
    assert abs(row2.ours.simulation.holding_max[1] - expected) < 1e-6 * expected
    assert not row2.ours.simulation.holding_within_bounds
    assert "leaves its bounds" in row2.note
