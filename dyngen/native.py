"""Compiled model functions called from Python without CasADi's call layer.

A CasADi Function (or ``casadi.external``) costs microseconds per call from Python. dyngen
calls the generated C functions of a model's library directly, on one of two paths:

- **extension** (default): a small generic CPython extension (``csrc/fastcall.c``),
  compiled once per Python, numpy and source version into the build cache
  (``<cache>/fastcall-<hash>/``), calls the generated function through its address in the
  loaded library, with the vectorcall protocol and no per-call numpy conversion (lists,
  tuples and float64 arrays are read in place). A few hundred nanoseconds per call on top
  of the function's own time (the PUMA 560's forward dynamics: about 0.45 us per call, C
  function included, on a quiet 2-core Xeon), and a batched variant that loops over K
  states in C.
- **ctypes** (fallback): preallocated argument, result and work arrays passed through
  ``ctypes``, about 3-4 us per call. Used when the extension cannot be built (no compiler,
  no Python headers; a ``RuntimeWarning`` says why, once per process) or when
  ``DYNGEN_FASTCALL=0`` is set. Batched calls then loop in Python.

Both paths take the inputs in the CasADi function's order (1-D, one value per element;
``(n,)``, ``(n, 1)`` and ``(1, n)`` are accepted) and return fresh arrays: a column-vector
output as a 1-D array, a matrix output with its shape. Each input is checked before the
call: a wrong length or a non-finite value raises a one-line ``ValueError``, a wrong number
of inputs a ``TypeError``. Batched functions take ``(K, n_i)`` arrays (or ``(n_i,)`` for an
input shared by all K states) and return ``(K, ...)`` arrays.

Functions are not pickled by value: pickling one records the library path and the CasADi
function, and unpickling loads the library again (never a handle).
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import importlib.machinery
import importlib.util
import os
import subprocess
import sys
import sysconfig
import tempfile
import warnings
from pathlib import Path

import numpy as np

_DP = ctypes.POINTER(ctypes.c_double)
SOURCE = Path(__file__).resolve().with_name("csrc") / "fastcall.c"
ENV_SWITCH = "DYNGEN_FASTCALL"  # "0" forces the ctypes path
EXTENSION_FLAGS = ("-O2", "-fPIC", "-shared", "-fno-math-errno")
MAX_IO = 16  # inputs/outputs per function the extension handles (csrc/fastcall.c)


# ----------------------------------------------------------------------------- the library

def _load(library: str) -> ctypes.CDLL:
    """The loaded library (one handle per path and process, memoized by the loader), verified before it is loaded
    (:func:`dyngen.build.load_library`: recorded digest and compiled-in model key)."""
    from .build import load_library

    return load_library(library)


class _Layout:
    """Input sizes, output shapes and work sizes of a dense CasADi function."""

    def __init__(self, f):
        self.name = f.name()
        self.n_in, self.n_out = f.n_in(), f.n_out()
        self.in_names = tuple(f.name_in(i) for i in range(self.n_in))
        self.in_sizes = tuple(int(f.nnz_in(i)) for i in range(self.n_in))
        self.out_shapes = tuple(tuple(int(v) for v in f.size_out(i)) for i in range(self.n_out))
        self.work = (int(f.sz_arg()), int(f.sz_res()), int(f.sz_iw()), int(f.sz_w()))
        self.dense = (all(f.sparsity_in(i).is_dense() for i in range(self.n_in))
                      and all(f.sparsity_out(i).is_dense() for i in range(self.n_out)))

    def shape(self, j: int) -> tuple[int, ...]:
        rows, cols = self.out_shapes[j]
        return (rows,) if cols == 1 else (rows, cols)


# --------------------------------------------------------------------------- the extension

def extension_disabled() -> bool:
    """True when ``DYNGEN_FASTCALL=0`` (or ``off``/``false``/``no``) forces the ctypes path."""
    return os.environ.get(ENV_SWITCH, "").strip().lower() in ("0", "off", "false", "no")


def _extension_key(compiler: str) -> str:
    parts = [SOURCE.read_text(), sys.implementation.cache_tag or "", sysconfig.get_config_var("EXT_SUFFIX") or "",
             np.__version__, os.path.basename(compiler), *EXTENSION_FLAGS]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:20]


def _build_extension() -> Path:
    """Compile ``csrc/fastcall.c`` into the cache (once); returns the module path."""
    from .build import cache_dir, find_compiler

    compiler = find_compiler()
    if compiler is None:
        raise RuntimeError("no C compiler found (install gcc or clang, or set CC)")
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").exists():
        raise RuntimeError(f"no Python headers (Python.h not in {include}; install the python3-dev package)")
    directory = cache_dir() / f"fastcall-{_extension_key(compiler)}"
    target = directory / f"_dyngen_fastcall{sysconfig.get_config_var('EXT_SUFFIX') or '.so'}"
    if target.exists():
        return target
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory, prefix=".build-") as tmp:
        out = Path(tmp) / target.name
        cmd = [compiler, *EXTENSION_FLAGS, "-I", str(include), "-I", np.get_include(), str(SOURCE), "-o", str(out)]
        if sys.platform == "darwin":
            cmd += ["-undefined", "dynamic_lookup"]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if proc.returncode != 0:
            tail = [ln for ln in proc.stderr.splitlines() if "error" in ln][:1] or proc.stderr.splitlines()[-1:]
            raise RuntimeError(f"compiling {SOURCE.name} failed: {(tail or ['no output'])[0][:300]}")
        os.replace(out, target)  # atomic: concurrent builders all leave a complete module
    return target


@functools.lru_cache(maxsize=None)
def _extension_module():
    """The loaded extension module, or None (warned once) when it cannot be built or loaded."""
    try:
        path = _build_extension()
        loader = importlib.machinery.ExtensionFileLoader("_dyngen_fastcall", str(path))
        spec = importlib.util.spec_from_file_location("_dyngen_fastcall", str(path), loader=loader)
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
        return module
    except (OSError, ImportError, RuntimeError, subprocess.SubprocessError) as exc:
        warnings.warn(f"dyngen's fast call path is unavailable ({exc}); compiled functions are called through "
                      "ctypes (about 4 us per call) and batched calls loop in Python", RuntimeWarning, stacklevel=3)
        return None


def extension():
    """The fast-path extension module, or None (disabled, or it cannot be built here)."""
    return None if extension_disabled() else _extension_module()


# ------------------------------------------------------------------------------ factories

def native_function(library: Path, casadi_function, batched: bool = False):
    """A callable for one generated function of ``library`` (see the module docstring).

    Parameters
    ----------
    library : Path
        The model's shared library (:attr:`dyngen.build.CompiledModel.library`).
    casadi_function : casadi.Function
        The function it was generated from (name, input and output layout).
    batched : bool
        True: inputs of shape (K, n_i) (or (n_i,) shared) in one C loop, outputs (K, ...).

    Returns
    -------
    callable
        The extension's ``Function`` when available, else a :class:`NativeFunction`
        (ctypes) or, batched, a :class:`LoopBatch` over it. ``call_path`` says which
        (``"extension"`` or ``"ctypes"``).
    """
    layout = _Layout(casadi_function)
    ext = extension() if layout.dense and layout.n_in <= MAX_IO and layout.n_out <= MAX_IO else None
    if ext is not None:
        lib = _load(str(library))
        address = ctypes.cast(getattr(lib, layout.name), ctypes.c_void_p).value
        rows = tuple(r for r, _ in layout.out_shapes)
        cols = tuple(c for _, c in layout.out_shapes)
        reduce = (native_function, (Path(library), casadi_function, batched))
        return ext.Function(address, layout.name, layout.in_names, layout.in_sizes, rows, cols, layout.work, lib,
                            reduce, batched)
    point = NativeFunction(library, casadi_function)
    return LoopBatch(point, layout) if batched else point


class NativeFunction:
    """One generated function of a compiled library (``<model>_<function>``), through ctypes.

    The fallback call path (see the module docstring); same calls and results as the
    extension's functions.
    """

    call_path = "ctypes"
    batched = False

    def __init__(self, library: Path, casadi_function):
        f = casadi_function
        self._library, self._casadi = Path(library), f
        self._layout = layout = _Layout(f)
        if not layout.dense:
            raise ValueError(f"{layout.name}: sparse inputs or outputs are not supported; use the CasADi Function")
        self.name, self.n_in, self.n_out = layout.name, layout.n_in, layout.n_out
        self._lib = _load(str(library))
        self._fn = getattr(self._lib, self.name)
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.POINTER(_DP), ctypes.POINTER(_DP), ctypes.POINTER(ctypes.c_longlong),
                             _DP, ctypes.c_int]
        self._in = [np.zeros(size) for size in layout.in_sizes]
        self._out = [np.zeros(r * c) for r, c in layout.out_shapes]
        sz_arg, sz_res, sz_iw, sz_w = layout.work
        self._arg = (_DP * max(sz_arg, self.n_in, 1))(*[a.ctypes.data_as(_DP) for a in self._in])
        self._res = (_DP * max(sz_res, self.n_out, 1))(*[r.ctypes.data_as(_DP) for r in self._out])
        self._iw = (ctypes.c_longlong * max(sz_iw, 1))()
        self._w = (ctypes.c_double * max(sz_w, 1))()

    def __reduce__(self):
        return (NativeFunction, (self._library, self._casadi))

    def __repr__(self) -> str:
        return f"<dyngen native function {self.name} (compiled, ctypes call path)>"

    def __call__(self, *inputs):
        layout = self._layout
        if len(inputs) != self.n_in:
            raise TypeError(f"{self.name} takes {self.n_in} inputs ({', '.join(layout.in_names)}), got {len(inputs)}")
        for i, (buf, value) in enumerate(zip(self._in, inputs)):
            buf[:] = check_input(layout, i, value)
        if self._fn(self._arg, self._res, self._iw, self._w, 0) != 0:
            raise RuntimeError(f"{self.name} failed (the generated function returned an error)")
        outs = [r.reshape((s[0], s[1]), order="F").copy() if s[1] > 1 else r.copy()
                for r, s in zip(self._out, layout.out_shapes)]
        return outs[0] if len(outs) == 1 else tuple(outs)


def _as_float(layout: _Layout, i: int, value) -> np.ndarray:
    try:  # safe casts only, like the extension: no complex, no long double, no strings
        a = np.asarray(value)
        return a if a.dtype == np.float64 else a.astype(np.float64, casting="safe")
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{layout.name}: input {layout.in_names[i]}: {exc}") from None


def _check_finite(layout: _Layout, i: int, a: np.ndarray) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        index = tuple(int(v) for v in np.argwhere(bad)[0])
        where = index[0] if len(index) == 1 else ", ".join(map(str, index))
        raise ValueError(f"{layout.name}: input {layout.in_names[i]}[{where}] is {float(a[index])!r} "
                         "(inputs must be finite)")


def check_input(layout: _Layout, i: int, value) -> np.ndarray:
    """Input ``i`` as a flat float64 array of its size; one-line errors for bad values."""
    a = _as_float(layout, i, value)
    n = layout.in_sizes[i]
    if a.size != n or sum(d > 1 for d in a.shape) > 1:
        raise ValueError(f"{layout.name}: input {layout.in_names[i]} must have {n} values (shape ({n},)), "
                         f"got shape {a.shape}")
    a = a.reshape(n)
    _check_finite(layout, i, a)
    return a


class LoopBatch:
    """A batched function that loops in Python over a pointwise one (the fallback path).

    Same inputs, outputs and errors as the extension's batched functions.
    """

    batched = True

    def __init__(self, point, layout: _Layout):
        self._point, self._layout = point, layout
        self.name, self.n_in, self.n_out = layout.name, layout.n_in, layout.n_out
        self.call_path = getattr(point, "call_path", "casadi")

    def __reduce__(self):
        return (LoopBatch, (self._point, self._layout))

    def __repr__(self) -> str:
        return f"<dyngen batched function {self.name} ({self.call_path} call path, Python loop)>"

    def __call__(self, *inputs):
        layout = self._layout
        if len(inputs) != self.n_in:
            raise TypeError(f"{self.name} takes {self.n_in} inputs ({', '.join(layout.in_names)}), got {len(inputs)}")
        arrays, K, K_from = [], None, None
        for i, value in enumerate(inputs):
            a, n = _as_float(layout, i, value), layout.in_sizes[i]
            if a.ndim == 2 and a.shape[1] == n:
                if K is not None and a.shape[0] != K:
                    raise ValueError(f"{self.name}: input {layout.in_names[i]} has {a.shape[0]} states (rows) but "
                                     f"input {layout.in_names[K_from]} has {K}")
                K, K_from = a.shape[0], i
            elif not (a.ndim == 1 and a.shape[0] == n):
                raise ValueError(f"{self.name}: input {layout.in_names[i]} must have shape (K, {n}) or ({n},), "
                                 f"got shape {a.shape}")
            _check_finite(layout, i, a)
            arrays.append(a)
        if K is None:
            raise ValueError(f"{self.name}: a batched call needs at least one input of shape (K, n) "
                             "(got only shared inputs)")
        outs = [np.empty((K, *layout.shape(j))) for j in range(self.n_out)]
        for k in range(K):
            res = self._point(*[a[k] if a.ndim == 2 else a for a in arrays])
            res = res if isinstance(res, tuple) else (res,)
            for j, r in enumerate(res):
                outs[j][k] = np.asarray(r.full() if hasattr(r, "full") else r, dtype=float).reshape(layout.shape(j))
        return outs[0] if len(outs) == 1 else tuple(outs)
