"""CasADi functions of a model built from its mass matrix M(q) and bias N(q, qdot) (SX).

Every model, whatever its description, ends up as the same set of functions:

- ``mass_matrix(q) -> M``
- ``bias(q, qdot) -> N``                       (M qddot + N = R, eq. 1)
- ``forward_dynamics(q, qdot, R) -> qddot``    (Cholesky solve, no symbolic inverse)
- ``inverse_dynamics(q, qdot, qddot) -> R``
- ``held_dynamics(q, qdot, R, moving) -> (qddot, R_full, pivot)``: ``moving[i]`` is sign_i
  (+1.0 or -1.0, the direction of motion) for a moving joint and 0.0 for a held one
  (qddot_i = 0); moving_i^2 is the mask. ``R_full`` equals R on moving joints and, on held
  joints, the force the actuator must supply to hold; ``pivot`` is the smallest Cholesky
  pivot of the masked mass matrix (<= 0: singular).

Coulomb friction (``friction_i``, N m or N; docs/DESIGN.md "Joint friction"): ``bias``,
``forward_dynamics`` and ``inverse_dynamics`` use friction_i * sign(qdot_i) (0 at
qdot_i = 0); ``held_dynamics`` uses friction_i * moving_i on a moving joint (the known
direction of motion, so nothing switches at qdot = 0) and, on a held joint with holding
force h_i, returns h_i - clip(h_i, -friction_i, friction_i): static friction takes up to
friction_i of it and the actuator supplies the rest.
- ``energy(q, qdot) -> (kinetic, potential)`` when the model has a potential energy.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca


@dataclass(frozen=True)
class ModelFunctions:
    """The CasADi Functions of one model (see module docstring)."""

    mass_matrix: ca.Function
    bias: ca.Function
    forward_dynamics: ca.Function
    inverse_dynamics: ca.Function
    held_dynamics: ca.Function
    energy: ca.Function | None = None
    form: str = "closed-form"  # or "articulated-body" (recursive algorithms, serial arms)

    def all(self) -> list[ca.Function]:
        """The functions in code-generation order."""
        fs = [self.mass_matrix, self.bias, self.forward_dynamics, self.inverse_dynamics,
              self.held_dynamics]
        return fs + ([self.energy] if self.energy is not None else [])


def cholesky_solve(A: ca.SX, b: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Solve A x = b for symmetric positive definite A by an unrolled LDL^T factorization.

    Returns (x, smallest pivot). Straight-line code of O(n^3) operations; zeros in A
    (structurally known) are skipped by CasADi's simplification.
    """
    n = A.shape[0]
    L = [[ca.SX(0) for _ in range(n)] for _ in range(n)]
    d = [ca.SX(0)] * n
    for j in range(n):
        dj = A[j, j] - sum((L[j][k] * L[j][k] * d[k] for k in range(j)), ca.SX(0))
        d[j] = dj
        for i in range(j + 1, n):
            lij = A[i, j] - sum((L[i][k] * L[j][k] * d[k] for k in range(j)), ca.SX(0))
            L[i][j] = lij / dj
    y = [ca.SX(0)] * n
    for i in range(n):
        y[i] = b[i] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))
    x = [ca.SX(0)] * n
    for i in reversed(range(n)):
        x[i] = y[i] / d[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))
    pivot = d[0]
    for k in range(1, n):
        pivot = ca.fmin(pivot, d[k])
    return ca.vertcat(*x), pivot


def build_functions(name: str, q: ca.SX, qdot: ca.SX, M: ca.SX, N: ca.SX,
                    kinetic: ca.SX | None = None, potential: ca.SX | None = None,
                    friction=None) -> ModelFunctions:
    """Build the model's CasADi functions, named ``<name>_<function>``.

    ``N`` is the bias without Coulomb friction; ``friction`` (n floats, or None for none)
    the Coulomb friction per joint (module docstring).
    """
    n = q.shape[0]
    R = ca.SX.sym("R", n)
    qddot = ca.SX.sym("qddot", n)
    moving = ca.SX.sym("moving", n)
    opts = {"cse": True}
    N_smooth = N
    if friction is not None:
        N = N + ca.vertcat(*[f * ca.sign(qdot[i]) if f else ca.SX(0) for i, f in enumerate(friction)])
    mass_matrix = ca.Function(f"{name}_mass_matrix", [q], [M], ["q"], ["M"], opts)
    bias = ca.Function(f"{name}_bias", [q, qdot], [N], ["q", "qdot"], ["N"], opts)
    qdd_free, _ = cholesky_solve(M, R - N)
    forward = ca.Function(f"{name}_forward_dynamics", [q, qdot, R], [qdd_free],
                          ["q", "qdot", "R"], ["qddot"], opts)
    inverse = ca.Function(f"{name}_inverse_dynamics", [q, qdot, qddot], [ca.mtimes(M, qddot) + N],
                          ["q", "qdot", "qddot"], ["R"], opts)
    mask = moving * moving
    held = 1 - mask
    N_held = N_smooth
    if friction is not None:  # the known direction of motion, not sign(qdot)
        N_held = N_smooth + ca.vertcat(*[f * moving[i] if f else ca.SX(0) for i, f in enumerate(friction)])
    A = ca.diag(mask) @ M @ ca.diag(mask) + ca.diag(held)
    qdd_held, pivot = cholesky_solve(A, mask * (R - N_held))
    hold = ca.mtimes(M, qdd_held) + N_smooth
    if friction is not None:  # static friction takes up to friction_i of the holding force
        hold = ca.vertcat(*[hold[i] - ca.fmin(ca.fmax(hold[i], -f), f) if f else hold[i]
                            for i, f in enumerate(friction)])
    R_full = mask * R + held * hold
    held_dynamics = ca.Function(f"{name}_held_dynamics", [q, qdot, R, moving],
                                [qdd_held, R_full, pivot],
                                ["q", "qdot", "R", "moving"], ["qddot", "R_full", "pivot"], opts)
    energy = None
    if kinetic is not None and potential is not None:
        energy = ca.Function(f"{name}_energy", [q, qdot], [kinetic, potential],
                             ["q", "qdot"], ["kinetic", "potential"], opts)
    return ModelFunctions(mass_matrix, bias, forward, inverse, held_dynamics, energy)
