"""Energy conservation end to end: R = 0, compiled forward dynamics, long scipy integration."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from helpers import BUILTIN_MODELS


@pytest.mark.parametrize("name", BUILTIN_MODELS)
def test_energy_conserved_with_zero_force(name, compiled_models, rng):
    compiled = compiled_models(name)
    n = compiled.n
    fd = compiled.external("forward_dynamics")
    energy = compiled.functions.energy
    assert energy is not None
    zero = np.zeros(n)

    def rhs(_t, y):
        return np.concatenate([y[n:], np.array(fd(y[:n], y[n:], zero)).ravel()])

    y0 = np.concatenate([np.asarray(compiled.model.task.start) + rng.uniform(-0.3, 0.3, n),
                         rng.uniform(-1.0, 1.0, n)])
    sol = solve_ivp(rhs, (0.0, 5.0), y0, method="DOP853", rtol=1e-13, atol=1e-13, dense_output=False,
                    t_eval=np.linspace(0.0, 5.0, 101))
    assert sol.success
    kinetic, potential = (np.array(v).ravel() for v in energy.map(sol.y.shape[1])(sol.y[:n], sol.y[n:]))
    total = kinetic + potential
    scale = kinetic.max() + np.abs(potential - potential[0]).max()
    drift = np.abs(total - total[0]).max() / scale
    assert drift < 1e-9, f"relative energy drift {drift:.3g} over 5 s"
    assert kinetic.min() >= 0.0
