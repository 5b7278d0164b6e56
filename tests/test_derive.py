"""Derivation: the paper's eq. (10), Lagrange with potential and friction, invariants."""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from dyngen.derive import derive, expression_strings
from dyngen.model import make_model
from dyngen.models import get_model

from helpers import BUILTIN_MODELS, lambdified, random_states


def _paper_eq10(q2, q1d, q2d, J, m2, M, a):
    """eq. (10) written out from the paper: M qddot + N = R."""
    inertia = J + m2 * q2**2 + M * (q2 + a) ** 2  # {[J1 + J2 + m2 q2^2 + M (q2 + a)^2] q1'}'
    mass = sp.Matrix([[inertia, 0], [0, m2 + M]])
    bias = sp.Matrix([sp.diff(inertia, q2) * q2d * q1d,  # d/dt of the inertia times q1'
                      -(m2 * q2 + M * (q2 + a)) * q1d**2])
    return mass, bias


def test_polar_equals_paper_eq10():
    eom = derive(get_model("polar"))
    q1, q2 = eom.q
    q1d, q2d = eom.u
    J, m2, M, a = (sp.Symbol(s, real=True) for s in ("J", "m2", "M", "a"))
    mass, bias = _paper_eq10(q2, q1d, q2d, J, m2, M, a)
    assert sp.simplify(eom.mass_matrix - mass) == sp.zeros(2, 2)
    assert sp.simplify(eom.bias - bias) == sp.zeros(2, 1)
    assert eom.method == "lagrange"


def test_equations_form_matches_energy_form():
    """The DESIGN.md [equations] example of polar derives to the same M and N."""
    energy = derive(get_model("polar"))
    eqs = make_model("polar", ["q1", "q2"], parameters={"J": 193.0, "m2": 97.0, "M": 100.0, "a": 1.0},
                     mass_matrix=[["J + m2*q2**2 + M*(q2 + a)**2", "0"], ["0", "m2 + M"]],
                     bias=["2*(m2*q2 + M*(q2 + a))*q2_dot*q1_dot", "-(m2*q2 + M*(q2 + a))*q1_dot**2"],
                     upper=[600, 500], lower=[-600, -500], start=[0, 0], target=[2, 1])
    other = derive(eqs)
    assert other.method == "equations"
    assert sp.simplify(other.mass_matrix - energy.mass_matrix) == sp.zeros(2, 2)
    assert sp.simplify(other.bias - energy.bias) == sp.zeros(2, 1)


def test_pendulum_with_gravity_and_viscous_friction():
    model = make_model("pendulum", ["th"], parameters={"m": 2.0, "l": 0.5, "g": 9.81, "b": 0.3},
                       kinetic="m*l**2*th_dot**2/2", potential="-m*g*l*cos(th)",
                       generalized_forces=["-b*th_dot"], upper=[50], lower=[-50], start=[0], target=[1])
    eom = derive(model)
    th, thd = eom.q[0], eom.u[0]
    m, l, g, b = (sp.Symbol(s, real=True) for s in "mlgb")
    assert sp.simplify(eom.mass_matrix[0, 0] - m * l**2) == 0
    assert sp.simplify(eom.bias[0] - (m * g * l * sp.sin(th) + b * thd)) == 0


def test_expression_strings_are_sympy_parsable():
    eom = derive(get_model("polar"))
    rows = expression_strings(eom.mass_matrix)
    names = {str(s): s for s in list(eom.q) + list(eom.u) + list(eom.parameters)}
    back = sp.Matrix([[sp.sympify(s, locals=names) for s in row] for row in rows])
    assert sp.simplify(back - eom.mass_matrix) == sp.zeros(2, 2)


@pytest.mark.parametrize("name", BUILTIN_MODELS)
def test_mass_matrix_symmetric_positive_definite(name, rng):
    eom = derive(get_model(name))
    fM, _ = lambdified(eom)
    q, qd, _ = random_states(eom.model, 200, rng)
    for k in range(len(q)):
        M = fM(q[k], qd[k])
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max(), err_msg=f"state {k}")
        assert np.linalg.eigvalsh(M).min() > 0, f"M not positive definite at state {k}: q = {q[k]}"


def test_large_equations_print_with_shared_subexpressions(rng):
    """planar10's equations are printed with named shared subexpressions; parsed back, they
    evaluate to the derived M and N."""
    from dyngen.derive import printed_equations
    from dyngen.codegen import sympy_to_casadi
    import casadi as ca

    eom = derive(get_model("planar10"))
    printed = printed_equations(eom)
    assert printed.subexpressions, "expected the shared-subexpression form for 10 links"
    q = rng.uniform(-1, 1, eom.n)
    qd = rng.uniform(-1, 1, eom.n)
    values = {str(s): v for s, v in zip(eom.q, q)} | {str(s): v for s, v in zip(eom.u, qd)}
    env = {name: sp.Symbol(name, real=True) for name in values}
    for name, text in printed.subexpressions:  # in evaluation order
        values[name] = float(sp.sympify(text, locals=env).xreplace({env[k]: v for k, v in values.items() if k in env}))
        env[name] = sp.Symbol(name, real=True)

    def evaluate(text):
        return float(sp.sympify(text, locals=env).xreplace({env[k]: v for k, v in values.items()}))

    numeric = {s: float(v) for s, v in zip(list(eom.q) + list(eom.u), list(q) + list(qd))}
    M_ref = np.array([float(ca.evalf(e)) for e in sympy_to_casadi(list(eom.mass_matrix), numeric)])
    N_ref = np.array([float(ca.evalf(e)) for e in sympy_to_casadi(list(eom.bias), numeric)])
    M_printed = np.array([evaluate(t) for row in printed.mass_matrix for t in row])
    N_printed = np.array([evaluate(t) for t in printed.bias])
    np.testing.assert_allclose(M_printed, M_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(N_printed, N_ref, rtol=1e-12, atol=1e-9)
