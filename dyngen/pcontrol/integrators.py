"""Integrators of the compiled simulator: each is a Butcher tableau plus a C header template.

An integrator is data here and a rendered header in C (``templates/c/README.md``): the
header template gets the tableau's nonzero coefficients as (stage, literal) lists, so no
coefficient is written by hand in C. :data:`INTEGRATORS` maps ``SimulateConfig.method`` to
an :class:`Integrator`; the tableau is built on first use (it imports scipy).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Tableau:
    """An explicit Runge-Kutta pair with dense output, in scipy's ``RungeKutta`` layout.

    ``A`` (s_ext, s_ext): stage coefficients, rows beyond ``n_stages`` are the extra stages
    of the dense output; ``B`` (n_stages,): the propagating weights; ``C`` (s_ext,): nodes;
    ``E`` maps an error-estimator name to weights over the n_stages + 1 stages (the last is
    f(y_new), FSAL); ``D`` (rows, s_ext): dense-output coefficients; ``order`` is that of
    the propagated solution and ``error_order`` that of the estimate used for step control.
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    E: dict[str, np.ndarray]
    D: np.ndarray
    order: int
    error_order: int
    n_stages: int

    @property
    def n_extended(self) -> int:
        return self.A.shape[0]


def nonzero_terms(row) -> list[tuple[int, str]]:
    """(stage, C literal) of the nonzero entries of a coefficient row, for templates.

    ``repr`` of a double round-trips exactly, so the C code uses the very same numbers."""
    return [(j, repr(float(v))) for j, v in enumerate(row) if v != 0.0]


def dop853() -> Tableau:
    """Dormand-Prince 8(5,3) (Hairer's DOP853), coefficients from scipy."""
    from scipy.integrate._ivp import dop853_coefficients as c

    s = c.N_STAGES
    A = np.array(c.A, dtype=float)
    return Tableau(name="dop853", A=A, B=np.array(c.B, dtype=float), C=np.array(c.C, dtype=float),
                   E={"e5": np.array(c.E5, dtype=float), "e3": np.array(c.E3, dtype=float)},
                   D=np.array(c.D, dtype=float), order=8, error_order=7, n_stages=s)


@dataclass(frozen=True)
class Integrator:
    """A registered integrator: its tableau (built lazily) and its C header template."""

    tableau: Callable[[], Tableau]
    template: str

    def context(self) -> dict:
        """Template context: the nonzero coefficients and sizes of the tableau."""
        t = self.tableau()
        return {
            "method": t.name,
            "order": t.order,
            "error_order": t.error_order,
            "n_stages": t.n_stages,
            "n_extended": t.n_extended,
            "n_dense": t.D.shape[0] + 3,
            "a": [nonzero_terms(row[:k]) for k, row in enumerate(t.A)],
            "b": nonzero_terms(t.B),
            "e": {name: nonzero_terms(w) for name, w in t.E.items()},
            "d": [nonzero_terms(row) for row in t.D],
        }


#: ``SimulateConfig.method`` -> integrator.
INTEGRATORS: dict[str, Integrator] = {
    "dop853": Integrator(tableau=functools.lru_cache(maxsize=None)(dop853),
                         template="c/dyngen_dop853.h.jinja"),
}
DEFAULT_METHOD = "dop853"
