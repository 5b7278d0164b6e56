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
