"""Property-based: the compiled simulator and the scipy reference agree on any valid
P-control of the paper's polar model (hypothesis draws order, start and switch values)."""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from dyngen.reference import lambdify_held_dynamics, reference_simulate
from dyngen.simulate import PControl, SimulationStatus, Simulator

# start values up to 99 % of the travel: closer to the previous joint's stop the start time
# is a near-tangent root (q ~ q^f - c (t_f - t)^2), defined only to sqrt(tolerance) in time
fractions = st.floats(min_value=0.0, max_value=0.99, allow_nan=False)


def assert_same_motion(ours, ref, tol: float = 1e-8) -> None:
    """Same status; where the motion completes, F, T and every event time within tol."""
    assert ours.status is ref.status
    if ours.status in (SimulationStatus.SUCCESS, SimulationStatus.HOLDING_INFEASIBLE):
        np.testing.assert_allclose(ours.final, ref.final, atol=tol)
        assert abs(ours.T - ref.T) < tol
        times = {(e.joint, e.kind): e.t for e in ours.events}
        ref_times = {(e.joint, e.kind): e.t for e in ref.events}
        assert times.keys() == ref_times.keys()
        for key, t in times.items():
            assert abs(t - ref_times[key]) < tol, key


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(order=st.permutations([0, 1]), start=fractions, s1=st.floats(0.05, 0.95), s2=st.floats(0.05, 0.95))
# found by hypothesis: p = 1.75 passed just before joint 1 stops, inside one step of the
# reference's solve_ivp (the event function changes sign twice there)
@example(order=[0, 1], start=0.875, s1=0.46875, s2=0.5)
def test_compiled_equals_reference_on_polar(compiled_models, order, start, s1, s2):
    compiled = compiled_models("polar")
    model = compiled.model
    q0, qf = np.asarray(model.task.start), np.asarray(model.task.target)
    first = order[0]
    control = PControl(tuple(order), (float(q0[first] + start * (qf[first] - q0[first])),),
                       (float(q0[0] + s1 * (qf[0] - q0[0])), float(q0[1] + s2 * (qf[1] - q0[1]))))
    ours = Simulator(compiled).run(control)
    M, N = compiled.eom.numeric()  # the sympy equations (independent of the CasADi/C path)
    ref = reference_simulate(lambdify_held_dynamics(M, N, model.q, model.u), model, control)
    assert_same_motion(ours, ref)


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(["planar2r", "cylindrical"]), perm=st.permutations([0, 1, 2]),
       a=fractions, b=fractions, s=st.lists(st.floats(0.05, 0.95), min_size=3, max_size=3))
# found by hypothesis: a start value equal to a switch value (both events at one instant);
# and a position limit passed just before a stop (cylindrical, q1 beyond pi)
@example(name="planar2r", perm=[1, 0, 2], a=0.1328125, b=0.0, s=[0.5, 0.1328125, 0.5])
@example(name="cylindrical", perm=[0, 1, 2], a=0.0, b=0.0, s=[0.8125, 0.125, 0.5])
def test_compiled_equals_reference_with_gravity_and_limits(compiled_models, name, perm, a, b, s):
    compiled = compiled_models(name)
    model = compiled.model
    q0, qf = np.asarray(model.task.start), np.asarray(model.task.target)
    order = tuple(j for j in perm if j < model.n and q0[j] != qf[j])
    starts = tuple(float(q0[j] + f * (qf[j] - q0[j])) for f, j in zip((a, b), order[:-1]))
    switch = tuple(float(q0[i] + s[i] * (qf[i] - q0[i])) for i in range(model.n))
    control = PControl(order, starts, switch)
    ours = Simulator(compiled).run(control)
    M, N = compiled.eom.numeric()  # the sympy equations (independent of the CasADi/C path)
    ref = reference_simulate(lambdify_held_dynamics(M, N, model.q, model.u), model, control)
    assert_same_motion(ours, ref)
