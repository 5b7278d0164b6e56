"""Canonical problems and numeric helpers for the tests."""
from __future__ import annotations

import numpy as np
import sympy as sp

BUILTIN_MODELS = ["polar", "cylindrical", "planar2r", "planar3", "puma560"]
GOLDEN_MODELS = ["polar", "cylindrical", "planar2r", "puma560"]

# Closed forms of DESIGN.md section 2 (polar with constant inertia).
POLAR_I1 = 193.0 + 100.0 * 1.0 ** 2  # J + M a^2 with q2 = 0, kg m^2
POLAR_T1 = 2 * np.sqrt(2 * POLAR_I1 / 600.0)  # joint 1 alone, s
POLAR_T2 = 2 * np.sqrt(197.0 / 500.0)  # joint 2 alone, s


def random_states(model, count: int, rng: np.random.Generator):
    """Seeded (q, qdot, R) samples around the task box, shape (count, n) each."""
    lo = np.minimum(model.task.start, model.task.target) - 0.5
    hi = np.maximum(model.task.start, model.task.target) + 0.5
    q = rng.uniform(lo, hi, size=(count, model.n))
    qd = rng.uniform(-2.0, 2.0, size=(count, model.n))
    R = rng.uniform(model.bounds.lower, model.bounds.upper, size=(count, model.n))
    return q, qd, R


def lambdified(eom):
    """Independent numeric M(q) and N(q, qdot) from sympy (numpy backend)."""
    M, N = eom.numeric()
    args = list(eom.q) + list(eom.u)
    fM = sp.lambdify(args, M, modules="numpy", cse=True)
    fN = sp.lambdify(args, N, modules="numpy", cse=True)
    return (lambda q, qd: np.array(fM(*q, *qd), dtype=float),
            lambda q, qd: np.array(fN(*q, *qd), dtype=float).reshape(-1))


def rel_err(a, b) -> float:
    """Norm-wise relative error of a against b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))
