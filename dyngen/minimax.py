"""The trust-region subproblem of the order search: min over a box of max_i (t_i + G_i d).

Exact in one dimension (the breakpoints of the upper envelope); a small dense simplex
otherwise (an LP library call costs milliseconds, this microseconds).
"""
from __future__ import annotations

import numpy as np


def linear_minimax(t: np.ndarray, G: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, float]:
    """min over d in [lo, hi] of max_i (t_i + G_i d): (d, value). Exact in 1-D; a simplex LP otherwise."""
    if G.shape[1] == 1:
        cands = {float(lo[0]), float(hi[0])}
        g = G[:, 0]
        for a in range(len(t)):
            for b in range(a + 1, len(t)):
                if g[a] != g[b]:
                    d = (t[b] - t[a]) / (g[a] - g[b])
                    if lo[0] <= d <= hi[0]:
                        cands.add(float(d))
        best = min(cands, key=lambda d: (float(np.max(t + g * d)), abs(d)))
        return np.array([best]), float(np.max(t + g * best))
    d = simplex_minimax(t, G, lo, hi)
    return d, float(np.max(t + G @ d))


def simplex_minimax(t: np.ndarray, G: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The LP min s s.t. t_i + G_i d <= s, lo <= d <= hi by the dense simplex method.

    With y = d - lo in [0, w] and s = S0 - z, where S0 bounds max_i (t_i + G_i d) over the
    box, the LP is max z s.t. G y + z <= S0 - t - G lo, y <= w, y, z >= 0: the origin is
    feasible (no phase 1) and z is bounded. Bland's rule (smallest index) prevents cycling.
    A few pivots on an (k + m) x (2m + k + 1) tableau: microseconds, where an LP library
    call costs milliseconds.
    """
    k, m = G.shape
    w = np.maximum(hi - lo, 0.0)
    S0 = float(np.max(t + G @ lo)) + float(np.sum(np.maximum(G, 0.0) * w, axis=1).max())
    rows, cols = k + m, m + 1
    A = np.zeros((rows, cols))
    A[:k, :m], A[:k, m] = G, 1.0
    A[k:, :m] = np.eye(m)
    b = np.concatenate([S0 - t - G @ lo, w])
    T = np.zeros((rows + 1, cols + rows + 1))
    T[:rows, :cols], T[:rows, cols:cols + rows], T[:rows, -1] = A, np.eye(rows), np.maximum(b, 0.0)
    T[rows, m] = -1.0  # minimise -z
    basis = list(range(cols, cols + rows))
    eps = 1e-12 * max(1.0, float(np.max(np.abs(A))))
    for _ in range(50 * rows):
        negative = np.flatnonzero(T[rows, :-1] < -eps)
        if negative.size == 0:
            break
        entering = int(negative[0])
        column = T[:rows, entering]
        candidates = np.flatnonzero(column > eps)
        if candidates.size == 0:
            break  # unbounded: impossible here (z <= b_i)
        ratios = T[candidates, -1] / column[candidates]
        tied = candidates[ratios <= ratios.min() * (1 + 1e-12) + 1e-300]
        leave = int(min(tied, key=lambda r: basis[r]))
        T[leave] /= T[leave, entering]
        factors = T[:, entering].copy()
        factors[leave] = 0.0
        T -= np.outer(factors, T[leave])
        basis[leave] = entering
    x = np.zeros(cols + rows)
    for r, j in enumerate(basis):
        x[j] = T[r, -1]
    return np.clip(lo + x[:m], lo, hi)
