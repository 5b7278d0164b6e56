"""Compile a model's generated C into a shared library, cached by content hash.

The cache directory is ``$DYNGEN_CACHE_DIR`` or ``~/.cache/dyngen``. A library is keyed by
the sha256 of its sources, the compiler command and the generator version; an unchanged
model is never rebuilt. Builds go to a temporary file in the cache directory and are moved
into place with an atomic rename, so concurrent builds of one model all end with a correct
library. Without a C compiler, :func:`compile_model` returns a model whose ``library`` is
None and callers fall back to CasADi's in-process evaluation.
"""
from __future__ import annotations

import hashlib
import logging
import os
import shlex
import shutil
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from .codegen import GENERATOR_VERSION, GeneratedSources, casadi_functions, generate
from .derive import EquationsOfMotion, derive
from .errors import CompileError
from .functions import ModelFunctions
from .model import ManipulatorModel

logger = logging.getLogger(__name__)

CFLAGS = ("-O3", "-march=x86-64-v2", "-fPIC", "-shared", "-fno-math-errno")


@dataclass(frozen=True)
class CompileConfig:
    """C compiler settings; ``compiler`` None means ``$CC`` or ``cc``."""

    compiler: str | None = None
    cflags: tuple[str, ...] = CFLAGS
    cache_dir: Path | None = None


@dataclass(frozen=True)
class StageTimings:
    """Seconds spent in each stage of :func:`build_model`."""

    derive: float = 0.0
    functions: float = 0.0
    generate: float = 0.0
    compile: float = 0.0
    cached: bool = False

    def as_dict(self) -> dict:
        return {"derive": self.derive, "functions": self.functions, "generate": self.generate,
                "compile": self.compile, "cached": self.cached}


@dataclass(frozen=True)
class CompiledModel:
    """A model ready to simulate: equations, CasADi functions, generated sources, library.

    ``library`` is the path of the shared library, or None when no C compiler was found
    (``fallback_reason`` says why).
    """

    model: ManipulatorModel
    eom: EquationsOfMotion
    functions: ModelFunctions
    sources: GeneratedSources
    library: Path | None
    timings: StageTimings = field(default_factory=StageTimings)
    fallback_reason: str = ""

    @property
    def n(self) -> int:
        return self.model.n

    def native(self, function: str):
        """A compiled function (``mass_matrix``, ``forward_dynamics``, ...) called from Python
        without CasADi's call layer (:mod:`dyngen.native`: a few hundred nanoseconds per
        call on top of the function's own time on the extension path); the CasADi Function
        when there is no library.

        Takes the inputs in order (lists, tuples or float64 arrays of n values), returns fresh
        ndarrays (a tuple for several outputs); bad lengths or non-finite inputs raise a
        one-line ValueError.
        """
        from .native import native_function

        casadi_function = getattr(self.functions, function)
        if self.library is None:
            return casadi_function
        return native_function(self.library, casadi_function)

    def batch(self, function: str):
        """A compiled function evaluated at K states in one C call (:mod:`dyngen.native`).

        Inputs of shape (K, n_i), or (n_i,) for an input shared by every state; outputs of
        shape (K, n) for vectors and (K, n, n) for matrices. Without a library (or without the
        extension) the states are looped over in Python, with the same results.
        """
        from .native import LoopBatch, _Layout, native_function

        casadi_function = getattr(self.functions, function)
        if self.library is None:
            return LoopBatch(casadi_function, _Layout(casadi_function))
        return native_function(self.library, casadi_function, batched=True)

    def external(self, function: str):
        """A compiled function (``mass_matrix``, ``bias``, ``forward_dynamics``, ...) as a
        CasADi Function evaluated from the shared library; the CasADi Function itself when
        there is no library."""
        import casadi as ca

        if self.library is None:
            return getattr(self.functions, function)
        return ca.external(f"{self.model.name}_{function}", str(self.library))


def cache_dir(config: CompileConfig = CompileConfig()) -> Path:
    if config.cache_dir is not None:
        return Path(config.cache_dir)
    env = os.environ.get("DYNGEN_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "dyngen"


def find_compiler(config: CompileConfig = CompileConfig()) -> str | None:
    """Path of the C compiler, or None."""
    name = config.compiler or os.environ.get("CC") or "cc"
    return shutil.which(shlex.split(name)[0]) if name else None


def compile_sources(sources: GeneratedSources, config: CompileConfig = CompileConfig()) -> tuple[Path, bool]:
    """Compile (or reuse) the library of ``sources``; returns (path, was_cached).

    Raises :class:`CompileError` when there is no compiler or the compiler fails.
    """
    compiler = find_compiler(config)
    if compiler is None:
        raise CompileError(f"no C compiler found (looked for {config.compiler or os.environ.get('CC') or 'cc'}); "
                           "install gcc or clang, or set CC")
    key = hashlib.sha256("\0".join([sources.content_hash, GENERATOR_VERSION, os.path.basename(compiler),
                                    *config.cflags]).encode()).hexdigest()[:20]
    directory = cache_dir(config) / f"{sources.name}-{key}"
    library = directory / f"lib{sources.name}.so"
    if library.exists():
        return library, True
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory, prefix=".build-") as tmp:
        src_dir = Path(tmp)
        sources.write(src_dir)
        out = src_dir / library.name
        cmd = [compiler, *config.cflags, "-o", str(out), *[str(src_dir / f) for f in sources.c_files], "-lm"]
        logger.debug("compiling: %s", " ".join(cmd))
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=src_dir)
        if proc.returncode != 0:
            tail = proc.stderr.strip().splitlines()[-1:] or ["(no output)"]
            raise CompileError(f"compiling {sources.name} failed: {tail[0]}", cmd, proc.stderr[-4000:])
        src_keep = directory / "src"
        if not src_keep.exists():
            try:
                shutil.copytree(src_dir, src_keep, ignore=shutil.ignore_patterns("*.so"))
            except OSError:
                pass
        os.replace(out, library)  # atomic: concurrent builders all leave a complete library
    return library, False


def build_model(model: ManipulatorModel, config: CompileConfig = CompileConfig()) -> CompiledModel:
    """derive -> CasADi functions -> C sources -> shared library, with timings."""
    t0 = time.perf_counter()
    eom = derive(model)
    t1 = time.perf_counter()
    functions = casadi_functions(eom)
    t2 = time.perf_counter()
    sources = generate(eom, functions)
    t3 = time.perf_counter()
    library, cached, reason = None, False, ""
    try:
        library, cached = compile_sources(sources, config)
    except CompileError as exc:
        if find_compiler(config) is not None:
            raise
        reason = str(exc)
        warnings.warn(f"{reason}; falling back to CasADi's in-process evaluation (slow)", RuntimeWarning,
                      stacklevel=2)
    t4 = time.perf_counter()
    timings = StageTimings(derive=t1 - t0, functions=t2 - t1, generate=t3 - t2, compile=t4 - t3, cached=cached)
    return CompiledModel(model=model, eom=eom, functions=functions, sources=sources, library=library,
                         timings=timings, fallback_reason=reason)
