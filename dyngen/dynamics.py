"""The one result every model form produces: :class:`Dynamics` (M, N and the CasADi functions).

Model forms (``[energy]``, ``[equations]``, a DH table, a URDF) differ only in how
:func:`dyngen.derive.derive` obtains the symbolic M and N; downstream stages read a
:class:`Dynamics` and never the model form. The vocabulary follows sympy's mechanics
methods (``q``, ``u``, ``mass_matrix``, ``forcing``, ``rhs``):

.. code:: text

    mass_matrix(q) u' = forcing(q, u) + R,     forcing = -N   (eq. 1: M qddot + N = R)

The CasADi functions (:attr:`Dynamics.functions`) are built on first use by
:func:`casadi_functions`, from the Dynamics alone: the body tree when there is one (O(n)
recursive algorithms) or the closed form of M and N.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import sympy as sp

if TYPE_CHECKING:
    from .bodytree import BodyTree
    from .functions import ModelFunctions
    from .model import ManipulatorModel


@dataclass(frozen=True)
class Dynamics:
    """M(q) qddot + N(q, qdot) = R for one model.

    ``mass_matrix`` (n x n) and ``bias`` N (n x 1) are sympy matrices in the coordinate
    symbols ``q``, velocity symbols ``u`` and the parameter symbols (values in
    ``parameters``); N includes viscous damping and Coulomb friction
    ``friction_i * sign(u_i)`` (``friction``, one value per coordinate). ``kinetic`` /
    ``potential`` are None for ``[equations]`` models. ``method`` is ``lagrange``,
    ``equations`` or ``recursive``; ``tree`` the body tree of a DH or URDF model (the
    recursive algorithms' input), else None. ``model`` is kept for reports (name, task,
    bounds); the functions do not read it.
    """

    model: "ManipulatorModel"
    q: tuple[sp.Symbol, ...]
    u: tuple[sp.Symbol, ...]
    mass_matrix: sp.Matrix
    bias: sp.Matrix
    kinetic: sp.Expr | None
    potential: sp.Expr | None
    parameters: dict[sp.Symbol, float]
    method: str
    seconds: float = 0.0
    name: str = ""
    tree: "BodyTree | None" = None
    friction: tuple[float, ...] = ()

    @property
    def n(self) -> int:
        return len(self.q)

    @property
    def forcing(self) -> sp.Matrix:
        """-N: the right-hand side of M u' = forcing + R (sympy's ``forcing``, without R)."""
        return -self.bias

    def rhs(self, R=None) -> sp.Matrix:
        """qddot = M^-1 (R - N) in sympy (LU solve; for small models and checks)."""
        R = sp.zeros(self.n, 1) if R is None else sp.Matrix(R)
        return self.mass_matrix.LUsolve(R - self.bias)

    def numeric(self) -> tuple[sp.Matrix, sp.Matrix]:
        """(M, N) with the parameter values substituted."""
        subs = self.parameters
        return self.mass_matrix.xreplace(subs), self.bias.xreplace(subs)

    def operation_count(self) -> int:
        """sympy operation count of M and N (shared subexpressions counted once)."""
        exprs = list(self.mass_matrix) + list(self.bias)
        replacements, reduced = sp.cse(exprs, optimizations=None)
        return int(sum(sp.count_ops(e) for _, e in replacements) + sum(sp.count_ops(e) for e in reduced))

    @cached_property
    def functions(self) -> "ModelFunctions":
        """The CasADi functions (:func:`casadi_functions`), built once."""
        return casadi_functions(self)


def casadi_functions(dyn: Dynamics) -> "ModelFunctions":
    """The model's CasADi functions (parameters substituted by their values).

    Models with a body tree get the cheaper (fewer held-dynamics instructions, the
    simulator's hot function) of two equivalent forms: the closed form from sympy's M and N
    with a Cholesky solve, O(n^3), cheaper for two links; or the recursive articulated-body
    algorithms of :mod:`dyngen.featherstone`, O(n). Both agree to 1e-12
    (tests/test_featherstone.py). Beyond :data:`CLOSED_FORM_MAX` joints only the recursive
    form is built.
    """
    if dyn.tree is None:
        return closed_form_functions(dyn)
    from .featherstone import tree_functions

    recursive = tree_functions(dyn.name, dyn.tree)
    if dyn.n > CLOSED_FORM_MAX:
        return recursive
    closed_form = closed_form_functions(dyn)
    if recursive.held_dynamics.n_instructions() < closed_form.held_dynamics.n_instructions():
        return recursive
    return closed_form


CLOSED_FORM_MAX = 3  # joints; beyond, the closed form is never the cheaper one (planar3 ties)


def closed_form_functions(dyn: Dynamics) -> "ModelFunctions":
    """Functions from the sympy M and N (the closed form; the reference for body trees)."""
    import casadi as ca

    from .functions import build_functions
    from .translate import sympy_to_casadi

    n = dyn.n
    q, qdot = ca.SX.sym("q", n), ca.SX.sym("qdot", n)
    symbols: dict = {s: q[i] for i, s in enumerate(dyn.q)}
    symbols.update({s: qdot[i] for i, s in enumerate(dyn.u)})
    symbols.update(dyn.parameters)
    friction = tuple(dyn.friction) or (0.0,) * n
    # N without Coulomb friction (sympy cancels the sign terms exactly); it is added back
    # as friction * sign(qdot), or as friction * moving in the held dynamics.
    smooth = [N_i - f * sp.sign(u) if f else N_i for N_i, f, u in zip(dyn.bias, friction, dyn.u)]
    exprs = list(dyn.mass_matrix) + smooth
    has_energy = dyn.kinetic is not None and dyn.potential is not None
    if has_energy:
        exprs += [dyn.kinetic, dyn.potential]
    values = sympy_to_casadi(exprs, symbols)
    M = ca.reshape(ca.vertcat(*values[: n * n]), n, n).T  # sympy iterates row-major
    N = ca.vertcat(*values[n * n: n * n + n])
    kinetic, potential = (values[-2], values[-1]) if has_energy else (None, None)
    return build_functions(dyn.name, q, qdot, M, N, kinetic, potential,
                           friction=friction if any(friction) else None)
