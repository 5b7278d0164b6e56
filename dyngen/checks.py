"""Numeric checks shared by the derivation and the cache's warm path (numpy only, so that a
warm build does not import sympy)."""
from __future__ import annotations

import numpy as np

from .errors import ModelError


def check_mass_matrix(values: np.ndarray, where: str) -> None:
    """M (n x n) must be finite, symmetric and positive definite; ``where`` starts the message.

    Raises
    ------
    ModelError
        Naming the problem (the smallest eigenvalue when M is not positive definite).
    """
    if not np.all(np.isfinite(values)):
        raise ModelError(f"{where} is not finite")
    if not np.allclose(values, values.T, rtol=1e-12, atol=1e-12 * np.abs(values).max()):
        raise ModelError(f"{where} is not symmetric")
    eig = np.linalg.eigvalsh(values)
    if eig.min() <= 1e-12 * max(1.0, eig.max()):
        raise ModelError(f"{where} is not positive definite (smallest eigenvalue {eig.min():.6g})")
