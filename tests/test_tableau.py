"""The integrators' tableaus (dyngen.pcontrol.integrators) and the headers rendered from them.

Coefficient identities as scipy's tests/test_rk.py::test_coefficient_properties_dop853, and
convergence orders measured as diffrax's test_ode_order (slope of log error against log h),
for the propagated solution, the embedded error estimate and the dense output that the C
driver's event location uses.
"""
from __future__ import annotations

import re

import numpy as np
import pytest

from dyngen.codegen import runtime_sources
from dyngen.pcontrol.integrators import INTEGRATORS, nonzero_terms


@pytest.fixture(params=sorted(INTEGRATORS))
def tableau(request):
    return INTEGRATORS[request.param].tableau()


def test_coefficient_properties(tableau):
    t = tableau
    s = t.n_stages
    np.testing.assert_allclose(np.sum(t.B), 1.0, rtol=1e-15)
    np.testing.assert_allclose(np.sum(t.A, axis=1), t.C, rtol=1e-14)
    assert np.all(np.triu(t.A) == 0.0)  # explicit
    np.testing.assert_array_equal(t.A[s, :s], t.B)  # FSAL: stage s is f(y_new)
    for e in t.E.values():  # differences of two consistent weight vectors
        np.testing.assert_allclose(np.sum(e), 0.0, atol=1e-14)
    np.testing.assert_allclose(t.B @ t.C[:s], 0.5, rtol=1e-14)  # order-2 condition
    np.testing.assert_allclose(t.B @ t.C[:s] ** 2, 1.0 / 3, rtol=1e-14)  # order-3 condition


def _rk_step(t, f, y, h):
    K = np.zeros((t.n_extended, len(y)))
    K[0] = f(y)
    for i in range(1, t.n_stages + 1):
        K[i] = f(y + h * (t.A[i, :i] @ K[:i]))
    y_new = y + h * (t.B @ K[:t.n_stages])
    return y_new, K


def _dense(t, f, y, y_new, K, h):
    """The C driver's dense output (integ_build_dense / integ_dense), in numpy."""
    for i in range(t.n_stages + 1, t.n_extended):
        K[i] = f(y + h * (t.A[i, :i] @ K[:i]))
    dy = y_new - y
    F = [dy, h * K[0] - dy, 2 * dy - h * (K[t.n_stages] + K[0])] + [h * (d @ K) for d in t.D]

    def at(x):
        r = np.zeros_like(y)
        for k in range(len(F) - 1, -1, -1):
            r = (r + F[k]) * (x if (len(F) - 1 - k) % 2 == 0 else 1 - x)
        return r + y
    return at


# y' = y^2, y(0) = 1: y(t) = 1 / (1 - t), a nonlinear autonomous problem
f = lambda y: y * y  # noqa: E731
exact = lambda t: np.array([1.0 / (1.0 - t)])  # noqa: E731


def _slope(hs, errors):
    return np.polyfit(np.log(hs), np.log(errors), 1)[0]


def test_convergence_order(tableau):
    t = tableau
    hs, errs = [], []
    for n in (6, 8, 11, 16):
        h, y = 0.6 / n, np.array([1.0])
        for _ in range(n):
            y, _K = _rk_step(t, f, y, h)
        hs.append(h)
        errs.append(abs(y[0] - exact(0.6)[0]))
    assert abs(_slope(hs, errs) - t.order) < 0.9, errs


def test_error_estimate_and_dense_output_orders(tableau):
    """One step from t = 0.2: the e5 estimate is O(h^6) and the dense output at x = 0.3, 0.7
    O(h^8) (local errors of a 5th- and 7th-order method)."""
    t = tableau
    hs, est, dense = [], [], []
    for h in (0.2, 0.14, 0.1, 0.07):
        y0 = exact(0.2)
        y_new, K = _rk_step(t, f, y0, h)
        est.append(abs(h * (t.E["e5"] @ K[:t.n_stages + 1])[0]))
        at = _dense(t, f, y0, y_new, K, h)
        dense.append(max(abs(at(x)[0] - exact(0.2 + x * h)[0]) for x in (0.3, 0.7)))
        hs.append(h)
    assert abs(_slope(hs, est) - 6) < 0.9, est
    assert abs(_slope(hs, dense) - 8) < 0.9, dense


def test_header_uses_the_tableau_literally():
    """Every coefficient of the rendered integrator header is a repr() of the tableau's."""
    integrator = INTEGRATORS["dop853"]
    t = integrator.tableau()
    header = runtime_sources("dop853")["dyngen_integrator.h"]
    literals = set(re.findall(r"(-?\d+\.\d+(?:e-?\d+)?) \* g->K\[", header))
    expected = {v for row in [*t.A, t.B, *t.E.values(), *t.D] for _, v in nonzero_terms(row)}
    assert literals == expected
