"""Cross-check of the built-in models' P0-controls by direct optimization (IPOPT)."""
from __future__ import annotations

import numpy as np
import pytest

from dyngen.crosscheck import CrosscheckConfig, crosscheck
from dyngen.synthesize import SynthesisConfig, synthesize


@pytest.mark.slow
@pytest.mark.ipopt
@pytest.mark.parametrize("name", ["polar", "cylindrical"])
def test_fixed_structure_nlp_reproduces_synthesis(name, compiled_models):
    compiled = compiled_models(name)
    synthesis = synthesize(compiled, config=SynthesisConfig(scan_points=11))
    best = synthesis.best
    assert best is not None
    report = crosscheck(compiled.model, compiled.functions, best.shooting.control, best.shooting.simulation,
                        config=CrosscheckConfig(solve_fixed_start=False))
    assert report.fixed is not None and report.fixed.success, report.fixed_reason or report.fixed.message
    assert abs(report.fixed.T - best.T) / best.T < 1e-6, f"NLP {report.fixed.T} vs synthesis {best.T}"
    signs = np.asarray(compiled.model.task.signs)
    fixed_qdot = report.fixed.trajectory.qdot
    assert np.all(signs * fixed_qdot >= -1e-9), "the fixed-structure motion breaks eq. (4) (velocity signs)"
    free = report.free
    assert free is not None and free.success, free.message
    # within the discretization error of the free NLP (estimated from N and N/2 intervals)
    assert free.T <= best.T + max(1e-6, 2 * free.discretization_error), (free.T, free.discretization_error)
    traj = free.trajectory
    model = compiled.model
    np.testing.assert_allclose(traj.q[-1], model.task.target, atol=1e-6)
    np.testing.assert_allclose(traj.qdot[-1], 0.0, atol=1e-6)
    assert np.all(traj.R <= np.asarray(model.bounds.upper) + 1e-6)
    assert np.all(traj.R >= np.asarray(model.bounds.lower) - 1e-6)


@pytest.mark.slow
@pytest.mark.ipopt
def test_single_joint_shooting_nlps_and_closed_form_agree():
    """I qddot = R, |R| <= 600, 0 -> 2 rad, I = 293: T = 2 sqrt(2 I / 600) by all three routes."""
    from dyngen.build import build_model
    from dyngen.model import make_model
    from dyngen.shoot import shoot

    compiled = build_model(make_model("single", ["q1"], parameters={"I": 293.0}, kinetic="I*q1_dot**2/2",
                                      upper=[600.0], lower=[-600.0], start=[0.0], target=[2.0]))
    T_exact = 2 * np.sqrt(2 * 293.0 / 600.0)
    res = shoot(compiled, (0,), ())
    assert abs(res.T - T_exact) < 1e-9
    report = crosscheck(compiled.model, compiled.functions, res.control, res.simulation)
    assert abs(report.fixed.T - T_exact) < 1e-6 * T_exact
    assert abs(report.free.T - T_exact) < 1e-6 * T_exact
