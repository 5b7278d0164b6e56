"""The compiled shooting solver: one whole shooting solve in one call into C.

``dyngen_shoot`` (``templates/c/dyngen_shoot.c``) runs the algorithms of
:mod:`dyngen.shoot` (Newton and the paper's bisection) on the compiled simulator of the same
library, one ``dyngen_simulate`` per evaluation of F, and ends with a simulation at the
solution. :class:`CompiledShooter` is the native shooter of
:class:`~dyngen.simulate.CompiledSimulator` (registered in
:data:`dyngen.pcontrol.backend.SHOOTERS`); :func:`dyngen.shoot.shoot` calls it when the
simulator has one. Joint indices are 0-based.
"""
from __future__ import annotations

import ctypes
from typing import NamedTuple

import numpy as np

from .errors import SimulationError
from .pcontrol.abi import SHOOT_METHODS, ShootIO
from .pcontrol.types import STATUS_CODES, FinalState, SimulationResult

_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)
_METHOD_CODES = {name: code for code, name in enumerate(SHOOT_METHODS)}


class NativeSolve(NamedTuple):
    """What one ``dyngen_shoot`` call returns.

    ``code``: the index of the :class:`~dyngen.shoot.ShootingStatus`; ``x`` (m,): the
    normalised solution over the moving joints; ``switch_values`` (n,): its q^s; ``state``:
    the final simulation at the solution (its buffers are overwritten by the next call).
    """

    code: int
    x: np.ndarray
    switch_values: np.ndarray
    iterations: int
    simulations: int
    state: FinalState


class CompiledShooter:
    """Shooting solves in the library of a :class:`~dyngen.simulate.CompiledSimulator`.

    Parameters
    ----------
    simulator : CompiledSimulator
        Its io (task, bounds, integrator settings, output buffers) is the one every
        simulation of the solve uses.
    """

    def __init__(self, simulator):
        self.sim = simulator
        n = simulator.n
        self._call = simulator._lib.dyngen_shoot
        self._call.argtypes = None  # the pre-built byref(io) is passed as it is
        self._call.restype = ctypes.c_int
        self.moving = np.zeros(n, dtype=np.intc)
        self.tol, self.guess, self.x, self.switch = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
        self._restarts = None
        self.io = ShootIO(sim=ctypes.pointer(simulator.io), moving=self.moving.ctypes.data_as(_I),
                          tol=self.tol.ctypes.data_as(_D), guess=self.guess.ctypes.data_as(_D),
                          x=self.x.ctypes.data_as(_D), switch_values=self.switch.ctypes.data_as(_D))
        self._io_ref = ctypes.byref(self.io)

    def solve(self, method: str, order, start_values, moving: np.ndarray, tol: np.ndarray,
              guess: np.ndarray, x0: np.ndarray, *, max_iterations: int, fd_step: float,
              max_backtracks: int, max_halvings: int, n_retreats: int,
              restarts: np.ndarray) -> NativeSolve:
        """One shooting solve (the arguments are those of :func:`dyngen.shoot._newton` and
        :func:`dyngen.shoot._bisection`; ``restarts`` (k, m) C-contiguous).

        Raises
        ------
        SimulationError
            The compiled simulator rejected the order (not a permutation of the moving joints).
        """
        sim, io = self.sim, self.io
        m = len(order)
        sim._order[:m] = order
        if m > 1:
            sim._start_values[:m - 1] = start_values
        sim.io.n_order = m
        self.moving[:m] = moving
        self.tol[:m] = tol
        self.guess[:m] = guess
        self.x[:m] = x0
        if restarts is not self._restarts:  # keep the array alive while io points to it
            self._restarts = restarts
            io.restarts = restarts.ctypes.data_as(_D)
        io.n_restarts = restarts.shape[0]
        io.method = _METHOD_CODES[method]
        io.m = m
        io.max_iterations, io.fd_step, io.max_backtracks = max_iterations, fd_step, max_backtracks
        io.max_halvings, io.n_retreats = max_halvings, n_retreats
        code = self._call(self._io_ref)
        if code < 0:
            raise SimulationError(f"the compiled shooting solver rejected the input (code {code}): `order` "
                                  f"{tuple(order)} is not a permutation of the moving joints")
        state = FinalState(STATUS_CODES[sim.io.status], sim.F, sim.io.T, sim.t_stop)
        return NativeSolve(code, self.x[:m].copy(), self.switch.copy(), io.iterations, io.simulations, state)

    def last_simulation(self) -> SimulationResult:
        """The full result (events, holding forces, counters) of the final simulation of the
        last solve, as :meth:`CompiledSimulator.run` gives it without samples."""
        return self.sim._result(STATUS_CODES[self.sim.io.status], None)
