"""Derivation of the equations of motion M(q) qddot + N(q, qdot) = R (eq. 1) in sympy.

Energy models use Lagrange's equations directly:

.. code:: text

    M = d^2 T / dqdot^2
    N = (dM/dt) qdot - dT/dq + dV/dq - Q,     dM/dt qdot = d(M qdot)/dq qdot

Models given by their equations (``[equations]``, as the paper's eq. 10) are taken as they
are; serial arms use a recursive Newton-Euler formulation (:mod:`dyngen.serial`), which
grows linearly with the number of links.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import sympy as sp

from .budget import derive_budget
from .errors import DerivationError, ModelError
from .expressions import check_finite_equations
from .model import ManipulatorModel
from .dynamics import Dynamics
from .translate import postorder

SIMPLIFY_MAX_OPS = 120  # entries with more operations are left as derived (simplify is slow)


EquationsOfMotion = Dynamics  # the former name of the result


def _compact(expr: sp.Expr) -> sp.Expr:
    """Simplify small entries so the printed equations are readable."""
    if expr == 0 or sp.count_ops(expr) > SIMPLIFY_MAX_OPS:
        return expr
    candidate = sp.factor_terms(sp.simplify(expr))
    return candidate if sp.count_ops(candidate) <= sp.count_ops(expr) else expr


def _lagrange(model: ManipulatorModel) -> tuple[sp.Matrix, sp.Matrix]:
    q, u = sp.Matrix(model.q), sp.Matrix(model.u)
    T = sp.sympify(model.kinetic)
    V = sp.sympify(model.potential or 0)
    if T.free_symbols & set(model.u) == set():
        raise ModelError(f"{model.source}: [energy].kinetic: does not depend on any velocity <q>_dot")
    M = sp.hessian(T, u)
    Mu = M * u
    dM_dt_u = Mu.jacobian(q) * u
    dT_dq = sp.Matrix([sp.diff(T, qi) for qi in q])
    dV_dq = sp.Matrix([sp.diff(V, qi) for qi in q])
    Q = sp.Matrix(model.generalized_forces) if model.generalized_forces else sp.zeros(model.n, 1)
    N = dM_dt_u - dT_dq + dV_dq - Q
    # Terms of M qddot hidden in T (a velocity-quadratic T has M independent of u).
    if any(s in set(model.u) for s in M.free_symbols):
        raise ModelError(f"{model.source}: [energy].kinetic: must be quadratic in the velocities "
                         "(the mass matrix depends on a velocity)")
    return M.applyfunc(_compact), N.applyfunc(_compact)


@derive_budget()
def derive(model: ManipulatorModel) -> Dynamics:
    """Derive M(q) and N(q, qdot) of ``model`` and check M at the task's start.

    The one place where the model form is dispatched: ``[energy]`` by Lagrange's
    equations, ``[equations]`` as given, a DH table or URDF (a body tree) by recursive
    Newton-Euler (:func:`dyngen.serial.tree_equations`).

    Raises
    ------
    ModelError
        If the mass matrix is not symmetric positive definite at q^0, or the energy is not
        a valid kinetic energy.
    """
    t0 = time.perf_counter()
    kinetic, potential = model.kinetic, model.potential
    tree, friction = None, ()
    if model.kinetic is not None:
        M, N = _lagrange(model)
        method, field_name = "lagrange", "[energy].kinetic"
    elif model.mass_matrix is not None:
        M, N = sp.Matrix(model.mass_matrix), sp.Matrix(model.bias)
        method, field_name = "equations", "[equations].mass_matrix"
        bad = sorted(str(s) for s in M.free_symbols if s in set(model.u))
        if bad:
            raise ModelError(f"{model.source}: [equations].mass_matrix: depends on velocities {bad}")
    elif model.tree is not None:  # a DH table or a URDF
        from .serial import link_bodies, tree_equations

        if model.serial_arm is not None:
            link_bodies(model.serial_arm)  # validates the DH table
        tree = model.tree
        if model.serial_arm is not None:
            eqs = tree_equations(tree, model.q, model.u)
            M, N, kinetic, potential = eqs.mass_matrix, eqs.bias, eqs.kinetic, eqs.potential
        else:
            M, N, kinetic, potential = _tree_from_casadi(tree, model.q, model.u)
        if model.n <= 2:  # two links: readable closed forms (simplify costs seconds beyond)
            M, N = M.applyfunc(_compact), N.applyfunc(_compact)
        method = "recursive"
        field_name = "[serial_arm]" if model.serial_arm is not None else "[urdf]"
        friction = tuple(float(b.friction) for b in tree.bodies)
    else:  # pragma: no cover - validate_model rejects this
        raise DerivationError(f"{model.source}: no dynamics given")
    check_finite_equations(f"{model.source}: {field_name}", M, N)
    eom = Dynamics(model=model, q=model.q, u=model.u, mass_matrix=M, bias=N,
                   kinetic=kinetic, potential=potential, parameters=model.parameter_symbols,
                   method=method, seconds=time.perf_counter() - t0, name=model.name, tree=tree,
                   friction=friction)
    _check_mass_matrix(eom, field_name)
    return eom


def _tree_from_casadi(tree, q, u):
    """(M, N, T, V) of a body tree in sympy, translated from the recursive algorithms'
    CasADi graph (CRBA, RNEA, energy): linear in the number of bodies, with the generic
    floating-point geometry of a URDF, where sympy's own Newton-Euler pass is slow."""
    import casadi as ca

    from .featherstone import crba, energy, rnea
    from .translate import casadi_to_sympy

    n = tree.n
    qs, us = ca.SX.sym("q", n), ca.SX.sym("qdot", n)
    kinetic, potential = energy(tree, qs, us)
    f = ca.Function("tree", [qs, us], [ca.vec(crba(tree, qs)), rnea(tree, qs, us, ca.SX.zeros(n, 1)),
                                      kinetic, potential], {"cse": True})
    M, N, T, V = casadi_to_sympy(f, [list(q), list(u)])
    return sp.Matrix(n, n, M).T, sp.Matrix(N), T[0], V[0]


def _check_mass_matrix(eom: EquationsOfMotion, field_name: str) -> None:
    """M must be symmetric positive definite at the task's start (zero velocity)."""
    from .translate import sympy_to_casadi  # evaluates on the shared expression DAG

    model = eom.model
    n = eom.n
    values_at = dict(zip(eom.q, model.task.start))
    values_at.update(dict.fromkeys(eom.u, 0.0))
    values_at.update(eom.parameters)
    where = f"{model.source}: {field_name}: mass matrix at the task's start q = {list(model.task.start)}"
    try:
        import casadi as ca

        entries = sympy_to_casadi(list(eom.mass_matrix), values_at)
        values = np.array([float(ca.evalf(e)) for e in entries], dtype=float).reshape(n, n)
    except Exception:  # noqa: BLE001 - any failure here means M is not numeric at q^0
        raise ModelError(f"{where} cannot be evaluated (is every name a coordinate or a parameter?)") from None
    from .checks import check_mass_matrix

    check_mass_matrix(values, where)


def tree_size(exprs) -> int:
    """Number of nodes of the expressions written out as trees (what printing costs)."""
    size: dict = {}
    for node in postorder(exprs):
        size[node] = 1 + sum(size[a] for a in node.args)
    return sum(size[sp.sympify(e)] for e in exprs)


PRINT_MAX_TREE = 200_000  # larger equations are printed with shared subexpressions


def expression_strings(matrix: sp.Matrix) -> list:
    """sympy-parsable strings of a matrix (rows of strings) or column vector (strings)."""
    if matrix.shape[1] == 1:
        return [sp.sstr(e) for e in matrix]
    return [[sp.sstr(matrix[i, j]) for j in range(matrix.shape[1])] for i in range(matrix.shape[0])]


@dataclass(frozen=True)
class PrintedEquations:
    """M and N as sympy-parsable strings; ``subexpressions`` (name, string) pairs, in
    evaluation order, are used by the strings when the equations are too large to write
    out as trees (serial arms with many links)."""

    mass_matrix: list
    bias: list
    subexpressions: list


def printed_equations(eom: EquationsOfMotion, max_tree: int = PRINT_MAX_TREE) -> PrintedEquations:
    """Strings of M and N, written out in full when small, else with shared subexpressions."""
    n = eom.n
    exprs = list(eom.mass_matrix) + list(eom.bias)
    if tree_size(exprs) <= max_tree:
        return PrintedEquations(expression_strings(eom.mass_matrix), expression_strings(eom.bias), [])
    subs, reduced = _share_subexpressions(exprs)
    strings = [sp.sstr(e) for e in reduced]
    rows = [strings[i * n:(i + 1) * n] for i in range(n)]
    return PrintedEquations(rows, strings[n * n:], [(str(name), sp.sstr(e)) for name, e in subs])


def _share_subexpressions(exprs):
    """Name every non-atomic node with several parents: ([(symbol, expr)], reduced exprs)."""
    roots = [sp.sympify(e) for e in exprs]
    nodes = list(postorder(roots))
    parents: dict = {}
    for node in nodes:
        for a in node.args:
            parents[a] = parents.get(a, 0) + 1
    rebuilt: dict = {}
    subs = []
    for node in nodes:
        if not node.args:
            rebuilt[node] = node
            continue
        new = node.func(*[rebuilt[a] for a in node.args], evaluate=False)
        if parents.get(node, 0) > 1:
            name = sp.Symbol(f"s{len(subs)}", real=True)
            subs.append((name, new))
            new = name
        rebuilt[node] = new
    return subs, [rebuilt[r] for r in roots]
