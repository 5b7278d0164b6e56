"""Every simulator backend (compiled C and scipy reference) against closed forms, the
paper's Table 1 and the statuses' causes, through the one protocol (Simulator.final/run).

As diffrax runs its tests over all solvers, each test here runs over every backend of
dyngen.pcontrol.BACKENDS; the reference evaluates the same CasADi functions in-process.
"""
from __future__ import annotations

import math
import shutil
import types
import warnings
from dataclasses import replace

import numpy as np
import pytest

from dyngen.build import CompileConfig, build_model
from dyngen.model import ActuatorBounds, make_model
from dyngen.pcontrol import BACKENDS, FinalState, Mode, SimulationStatus, relay_force
from dyngen.simulate import PControl, SimulateConfig, Simulator

from helpers import POLAR_I1, POLAR_T1, POLAR_T2

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")


@pytest.fixture(params=sorted(BACKENDS))
def backend(request):
    return request.param


def simulator(compiled, backend, **config):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Simulator(compiled, SimulateConfig(backend=backend, **config))


def with_task(compiled, start, target, upper=None, lower=None):
    """The compiled model with another task (and bounds): both backends read them at run time."""
    model = compiled.model
    model = replace(model, task=replace(model.task, start=start, target=target))
    if upper is not None:
        model = replace(model, bounds=ActuatorBounds(upper=upper, lower=lower))
    return types.SimpleNamespace(model=model, library=compiled.library, functions=compiled.functions,
                                 eom=compiled.eom)


def test_registry_selects_and_falls_back(compiled_models):
    compiled = compiled_models("polar")
    assert type(Simulator(compiled)).__name__ == "CompiledSimulator"
    no_lib = types.SimpleNamespace(model=compiled.model, library=None, functions=compiled.functions)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert type(Simulator(no_lib)).__name__ == "ReferenceSimulator"
    with pytest.raises(ValueError, match="backend"):
        SimulateConfig(backend="euler")
    with pytest.raises(ValueError, match="method"):
        SimulateConfig(method="rk4")


@pytest.mark.parametrize("start, target", [((0.0, 0.0), (2.0, 0.0)), ((2.0, 0.0), (0.0, 0.0))])
def test_single_joint_closed_form(compiled_models, backend, start, target):
    """Joint 1 alone, both directions (moving = +1 and -1): T = 2 sqrt(2 I d / R)."""
    c = with_task(compiled_models("polar"), start, target)
    sim = simulator(c, backend)
    r = sim.run(PControl((0,), (), (1.0, 0.0)))
    assert r.status is SimulationStatus.SUCCESS
    assert abs(r.T - POLAR_T1) < 1e-9
    assert abs(r.final[0] - target[0]) < 1e-9 and r.final[1] == 0.0


def test_asymmetric_bounds_in_negative_direction(compiled_models, backend):
    """sign = -1 with R^a = 600, R^d = -300: regime I pushes with R^d (the bound in the
    direction of motion), regime II with R^a (DESIGN.md section 2)."""
    c = with_task(compiled_models("polar"), (2.0, 0.0), (0.0, 0.0), upper=(600.0, 500.0), lower=(-300.0, -500.0))
    a1, a2 = 300.0 / POLAR_I1, 600.0 / POLAR_I1  # |accelerations| in regime I and II
    d1 = 2.0 * a2 / (a1 + a2)  # a1 d1 = a2 d2, d1 + d2 = 2
    T = math.sqrt(2 * d1 / a1) + math.sqrt(2 * (2.0 - d1) / a2)
    assert relay_force(Mode.REGIME_I, -1.0, 600.0, -300.0) == -300.0
    r = simulator(c, backend).run(PControl((0,), (), (2.0 - d1, 0.0)))
    assert r.status is SimulationStatus.SUCCESS
    assert abs(r.T - T) < 1e-9
    assert abs(r.final[0]) < 1e-9


def test_table1_row3(compiled_models, backend):
    """Row 3: joint 2 starts at joint 1's stop (p = q^f); T = T1 + T2 = 3.2319 s."""
    sim = simulator(compiled_models("polar"), backend)
    control = PControl((0, 1), (2.0,), (1.0, 0.5))
    r = sim.run(control)
    assert r.status is SimulationStatus.SUCCESS
    assert abs(r.T - (POLAR_T1 + POLAR_T2)) < 1e-9
    assert abs(r.T - 3.2319) < 1e-4
    state = sim.final(control.order, control.start_values, control.switch_values)
    assert isinstance(state, FinalState) and state.status is r.status and state.complete
    np.testing.assert_allclose(state.F, r.final, atol=1e-15)
    assert abs(state.T - r.T) < 1e-15
    assert abs(state.t_stop[0] - POLAR_T1) < 1e-9 and abs(state.t_stop[1] - r.T) < 1e-15


def test_backends_agree_on_row7(compiled_models):
    control = PControl((0, 1), (1.011,), (1.151, 0.326))
    results = {b: simulator(compiled_models("polar"), b).run(control) for b in BACKENDS}
    ref, comp = results["reference"], results["compiled"]
    assert ref.status is comp.status is SimulationStatus.SUCCESS
    assert abs(ref.T - comp.T) < 1e-8
    np.testing.assert_allclose(ref.final, comp.final, atol=1e-8)


# -- statuses name the cause (issue: numerical statuses) ------------------------------------

def _model(name, M, N, n, tmp_path):
    coords = [f"q{i + 1}" for i in range(n)]
    model = make_model(name, coords, mass_matrix=M, bias=N, upper=[10.0] * n, lower=[-10.0] * n,
                       start=[0.0] * n, target=[1.0] * n)
    return build_model(model, CompileConfig(cache_dir=tmp_path))


@pytest.fixture(scope="module")
def status_models(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("status-models")
    return {
        # log(q1 - 1) is NaN at q1 = 0: before, the NaN acceleration read as a stall
        "nan_at_start": (_model("nanstart", [["1"]], ["log(q1 - 1)"], 1, tmp), PControl((0,), (), (0.5,))),
        # sqrt(0.6 - q1) is NaN past q1 = 0.6, which the motion must cross
        "nan_on_the_way": (_model("nanway", [["1"]], ["sqrt(0.6 - q1)/10"], 1, tmp), PControl((0,), (), (0.5,))),
        # M22 = exp(-40 q1) is 1.3e-14 when joint 2 starts at q1 = 0.8: PD, ill-conditioned
        "ill": (_model("ill", [["1", "0"], ["0", "exp(-40*q1)"]], ["0", "0"], 2, tmp),
                PControl((0, 1), (0.8,), (0.5, 0.5))),
        "well": (_model("ill", [["1", "0"], ["0", "exp(-40*q1)"]], ["0", "0"], 2, tmp),
                 PControl((0, 1), (0.5,), (0.5, 0.5))),
        # det M = 1 - 4 q1^2 < 0 at q1 = 0.8: not positive definite
        "not_pd": (_model("notpd", [["1", "2*q1"], ["2*q1", "1"]], ["0", "0"], 2, tmp),
                   PControl((0, 1), (0.8,), (0.5, 0.5))),
    }


@pytest.mark.parametrize("case, status", [
    ("nan_at_start", SimulationStatus.NON_FINITE_DYNAMICS),
    ("nan_on_the_way", SimulationStatus.NON_FINITE_DYNAMICS),
    ("ill", SimulationStatus.ILL_CONDITIONED_MASS_MATRIX),
    ("well", SimulationStatus.SUCCESS),
    ("not_pd", SimulationStatus.SINGULAR_MASS_MATRIX),
])
def test_status_names_the_cause(status_models, backend, case, status):
    compiled, control = status_models[case]
    r = simulator(compiled, backend).run(control)
    assert r.status is status, (case, r.status)
    if case in ("ill", "not_pd"):
        # joint 2 starts at q1 = 0.8, t = sqrt(2 * 0.8 / 10) = 0.4 s: the joints that did not
        # stop report the last state reached, not q^0 and t = 0
        assert r.T >= 0.4 - 1e-9 and r.final[0] >= 0.8 - 1e-9, (r.T, r.final)
    if status is SimulationStatus.SUCCESS:
        # M11 = 1, N = 0, R = +-10: joint 1 takes 2 sqrt(2 * 0.5 / 10) s and (light) joint 2,
        # started at q1 = 0.5, is done before it
        assert abs(r.T - 2 * math.sqrt(0.1)) < 1e-9
        assert abs(r.final[0] - 1.0) < 1e-9


def test_unreachable_tolerance_is_step_underflow(compiled_models, backend):
    """atol = 1e-300 cannot be met from q = 0: before, this read as 'non-finite state'."""
    sim = simulator(compiled_models("polar"), backend, rtol=1e-15, atol=1e-300)
    r = sim.run(PControl((0, 1), (1.011,), (1.151, 0.326)))
    assert r.status is SimulationStatus.STEP_UNDERFLOW
    assert "atol" in r.message


def test_every_status_has_distinct_fix_it_text():
    texts = [s.value for s in SimulationStatus]
    assert len(set(texts)) == len(texts)
    assert "stall" not in SimulationStatus.NON_FINITE_DYNAMICS.value
    assert "not positive definite" not in SimulationStatus.ILL_CONDITIONED_MASS_MATRIX.value
