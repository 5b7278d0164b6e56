"""Compiled model functions called from Python through ctypes, without CasADi's call layer.

A CasADi Function (or ``casadi.external``) costs tens of microseconds per call from
Python; this path preallocates the argument, result and work arrays once and costs about a
microsecond, for users who evaluate the dynamics point by point from Python.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

_DP = ctypes.POINTER(ctypes.c_double)


class NativeFunction:
    """One generated function of a compiled library (``<model>_<function>``).

    Call with the inputs (array_like, in the CasADi function's order); returns one ndarray
    per output (a matrix output with its shape, column vectors flattened). The returned
    arrays are fresh copies.
    """

    def __init__(self, library: Path, casadi_function):
        f = casadi_function
        self.name = f.name()
        self._lib = ctypes.CDLL(str(library), mode=getattr(ctypes, "RTLD_LOCAL", 0))
        self._fn = getattr(self._lib, self.name)
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.POINTER(_DP), ctypes.POINTER(_DP), ctypes.POINTER(ctypes.c_longlong),
                             _DP, ctypes.c_int]
        self._in = [np.zeros(f.size_in(i)).ravel(order="F") for i in range(f.n_in())]
        self._out_shapes = [f.size_out(i) for i in range(f.n_out())]
        self._out = [np.zeros(int(np.prod(s))) for s in self._out_shapes]
        self._arg = (_DP * max(f.sz_arg(), 1))(*[a.ctypes.data_as(_DP) for a in self._in])
        self._res = (_DP * max(f.sz_res(), 1))(*[r.ctypes.data_as(_DP) for r in self._out])
        self._iw = (ctypes.c_longlong * max(f.sz_iw(), 1))()
        self._w = (ctypes.c_double * max(f.sz_w(), 1))()
        self._n_in = f.n_in()

    def __call__(self, *inputs):
        if len(inputs) != self._n_in:
            raise TypeError(f"{self.name} takes {self._n_in} inputs, got {len(inputs)}")
        for buf, value in zip(self._in, inputs):
            buf[:] = np.asarray(value, dtype=float).ravel(order="F")
        if self._fn(self._arg, self._res, self._iw, self._w, 0) != 0:
            raise RuntimeError(f"{self.name} failed")
        outs = [r.reshape(s, order="F").copy() if s[1] > 1 else r.copy()
                for r, s in zip(self._out, self._out_shapes)]
        return outs[0] if len(outs) == 1 else tuple(outs)
