"""Compile a model into a shared library, cached by the model's content (:mod:`dyngen.cache`).

The cache directory is ``$DYNGEN_CACHE_DIR`` or ``~/.cache/dyngen`` (absolute; a private
temporary cache, with a one-line warning, when it cannot be written). A known model is
loaded from its cache entry without any derivation, code generation or CasADi function
construction: :class:`CompiledModel` computes ``eom``, ``functions`` and ``sources`` on
first access. Every library is verified before it is loaded (:func:`load_library`: the
sha256 recorded at build time, and the model key compiled into it); a damaged library is
rebuilt, never loaded. The C compiler runs in its own process group under a time budget
and never outlives dyngen. Without a C compiler, :func:`build_model` returns a model whose
``library`` is None and callers fall back to CasADi's in-process evaluation.
"""
from __future__ import annotations

import dataclasses
import errno
import hashlib
import logging
import math
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import cache
from .errors import CompileError

if TYPE_CHECKING:  # pragma: no cover
    from .model import ManipulatorModel
    from .codegen import GeneratedSources
    from .derive import EquationsOfMotion, PrintedEquations
    from .functions import ModelFunctions

logger = logging.getLogger(__name__)

CFLAGS = ("-O3", "-march=x86-64-v2", "-fPIC", "-shared", "-fno-math-errno")
COMPILE_TIMEOUT = 300.0  # s; $DYNGEN_COMPILE_TIMEOUT or CompileConfig.timeout override it
LARGE_CODE_BYTES = 4_000_000  # generated C above this is compiled with -O1
_FIELD_OF_METHOD = {"lagrange": "[energy].kinetic", "equations": "[equations].mass_matrix",
                    "recursive": "[serial_arm]"}


@dataclass(frozen=True)
class CompileConfig:
    """C compiler settings.

    ``compiler`` None means ``$CC`` or ``cc``; ``cache_dir`` None means
    ``$DYNGEN_CACHE_DIR`` or ``~/.cache/dyngen``; ``timeout`` (s) None means
    ``$DYNGEN_COMPILE_TIMEOUT`` or 300 s; generated C larger than ``large_code_bytes`` is
    compiled with ``-O1`` instead of ``-O2``/``-O3``.
    """

    compiler: str | None = None
    cflags: tuple[str, ...] = CFLAGS
    cache_dir: Path | None = None
    timeout: float | None = None
    large_code_bytes: int = LARGE_CODE_BYTES

    def __post_init__(self):
        if self.timeout is not None and not (isinstance(self.timeout, (int, float)) and 0 < self.timeout < math.inf):
            raise CompileError(f"CompileConfig.timeout: expected seconds > 0, got {self.timeout!r}")
        if not isinstance(self.large_code_bytes, int) or self.large_code_bytes <= 0:
            raise CompileError(f"CompileConfig.large_code_bytes: expected bytes > 0, got {self.large_code_bytes!r}")

    def compile_timeout(self) -> tuple[float, str]:
        """(budget in s, where it was set)."""
        if self.timeout is not None:
            return float(self.timeout), "CompileConfig.timeout"
        text = os.environ.get("DYNGEN_COMPILE_TIMEOUT", "")
        if not text:
            return COMPILE_TIMEOUT, "the default"
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not 0 < value < math.inf:
            raise CompileError(f"DYNGEN_COMPILE_TIMEOUT: expected seconds > 0, got {text!r}")
        return value, "DYNGEN_COMPILE_TIMEOUT"


@dataclass(frozen=True)
class StageTimings:
    """Seconds spent in each stage of :func:`build_model` (``compile`` is the load time of a
    cached library)."""

    derive: float = 0.0
    functions: float = 0.0
    generate: float = 0.0
    compile: float = 0.0
    cached: bool = False

    def as_dict(self) -> dict:
        return {"derive": self.derive, "functions": self.functions, "generate": self.generate,
                "compile": self.compile, "cached": self.cached}


@dataclass(frozen=True, eq=False)
class CompiledModel:
    """A model ready to simulate: library, and (computed on first access) equations, CasADi
    functions and generated sources.

    ``library`` is the path of the shared library, or None when no C compiler was found
    (``fallback_reason`` says why); load it only with :func:`load_library`. ``key`` is the
    model's cache key, ``entry`` the cache entry directory and ``manifest`` its manifest.
    """

    model: ManipulatorModel
    library: Path | None
    timings: StageTimings = field(default_factory=StageTimings)
    fallback_reason: str = ""
    key: str = ""
    entry: Path | None = None
    config: CompileConfig = field(default_factory=CompileConfig, repr=False)
    _lazy: dict = field(default_factory=dict, repr=False)

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def manifest(self) -> dict:
        return self._lazy.get("manifest", {})

    @property
    def eom(self) -> EquationsOfMotion:
        """The equations of motion (derived on first access when loaded from the cache)."""
        if "eom" not in self._lazy:
            from .derive import derive

            self._lazy["eom"] = derive(self.model)
        return self._lazy["eom"]

    @property
    def functions(self) -> ModelFunctions:
        """The CasADi Functions (deserialized from the cache entry on first access)."""
        if "functions" not in self._lazy:
            self._lazy["functions"] = _load_functions(self) or _make_functions(self.eom)
        return self._lazy["functions"]

    @property
    def sources(self) -> GeneratedSources:
        """The generated C sources (regenerated on first access when loaded from the cache)."""
        if "sources" not in self._lazy:
            from .codegen import generate

            self._lazy["sources"] = generate(self.eom, self.functions)
        return self._lazy["sources"]

    @property
    def method(self) -> str:
        """How M and N were derived (``lagrange``, ``equations`` or ``recursive``)."""
        return self.manifest.get("method") or self.eom.method

    @property
    def dynamics_form(self) -> str:
        """``closed-form`` or ``articulated-body``: the form of the compiled functions."""
        return self.manifest.get("dynamics_form") or self.functions.form

    @property
    def instructions(self) -> dict[str, int]:
        """CasADi instruction count per function (``mass_matrix``, ``bias``, ...)."""
        if self.manifest:
            return {attr: sig["instructions"] for attr, sig in self.manifest["functions"].items()}
        return {f.name().removeprefix(self.model.name + "_"): int(f.n_instructions())
                for f in self.functions.all()}

    def printed(self) -> PrintedEquations:
        """M and N as text (from the cache entry; derived and stored there on first use)."""
        from .derive import PrintedEquations, printed_equations

        stored = self.manifest.get("equations")
        if stored:
            return PrintedEquations(stored["mass_matrix"], stored["bias"],
                                    [tuple(s) for s in stored["subexpressions"]])
        printed = printed_equations(self.eom)
        if self.entry is not None and self.manifest:
            self.manifest["equations"] = dataclasses.asdict(printed)
            try:
                cache.write_json(self.entry / cache.ENTRY_MANIFEST, self.manifest)
            except OSError:
                pass  # a read-only cache: printed again next time
        return printed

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
        load_library(self)
        return ca.external(f"{self.model.name}_{function}", str(self.library))

    def _rebuild(self) -> None:
        """Rebuild the library (after a failed check); updates ``library`` and ``manifest``."""
        rebuilt = _build_entry(self.model, self.config, _compiler(self.config), self.key, self)
        object.__setattr__(self, "library", rebuilt.library)
        object.__setattr__(self, "entry", rebuilt.entry)
        self._lazy["manifest"] = rebuilt.manifest


def cache_dir(config: CompileConfig = CompileConfig()) -> Path:
    """The absolute cache directory (see :func:`dyngen.cache.resolve_cache_dir`)."""
    return cache.resolve_cache_dir(config.cache_dir)


def find_compiler(config: CompileConfig = CompileConfig()) -> str | None:
    """Path of the C compiler, or None."""
    name = config.compiler or os.environ.get("CC") or "cc"
    try:
        words = shlex.split(name)
    except ValueError:
        return None
    return shutil.which(words[0]) if words else None


def _compiler(config: CompileConfig) -> str:
    compiler = find_compiler(config)
    if compiler is None:
        raise CompileError(f"no C compiler found (looked for {config.compiler or os.environ.get('CC') or 'cc'}); "
                           "install gcc or clang, or set CC")
    return compiler


# ---------------------------------------------------------------------------- building

def build_model(model: ManipulatorModel, config: CompileConfig = CompileConfig()) -> CompiledModel:
    """The model's library from the cache, or derive -> CasADi functions -> C -> library.

    Raises
    ------
    ModelError
        The mass matrix is not positive definite at the task's start.
    CompileError
        The compiler failed or exceeded its time budget, or no cache could be written.
    """
    t0 = time.perf_counter()
    compiler = find_compiler(config)
    if compiler is None:
        return _build_in_process(model, config)
    key = cache.cache_key(model, compiler, config.cflags)
    compiled = _from_cache(model, config, key, cache_dir(config))
    if compiled is not None:
        object.__setattr__(compiled, "timings", StageTimings(compile=time.perf_counter() - t0, cached=True))
    else:
        compiled = _build_entry(model, config, compiler, key)
    _OWNERS[compiled.library] = compiled  # a loader given only the path can still rebuild it
    return compiled


def _build_in_process(model: ManipulatorModel, config: CompileConfig) -> CompiledModel:
    from .codegen import generate
    from .derive import derive

    t0 = time.perf_counter()
    eom = derive(model)
    t1 = time.perf_counter()
    functions = _make_functions(eom)
    t2 = time.perf_counter()
    sources = generate(eom, functions)
    t3 = time.perf_counter()
    reason = str(_compile_error_no_compiler(config))
    warnings.warn(f"{reason}; falling back to CasADi's in-process evaluation (slow)", RuntimeWarning, stacklevel=3)
    timings = StageTimings(derive=t1 - t0, functions=t2 - t1, generate=t3 - t2)
    return CompiledModel(model=model, library=None, timings=timings, fallback_reason=reason, config=config,
                         _lazy={"eom": eom, "functions": functions, "sources": sources})


def _compile_error_no_compiler(config: CompileConfig) -> CompileError:
    try:
        _compiler(config)
    except CompileError as exc:
        return exc
    return CompileError("no C compiler")  # pragma: no cover


def _make_functions(eom):
    from .codegen import casadi_functions

    return casadi_functions(eom)


def _from_cache(model: ManipulatorModel, config: CompileConfig, key: str, root: Path) -> CompiledModel | None:
    """The verified entry of ``key`` under ``root``, or None (missing, or damaged: then it is
    discarded with a one-line warning)."""
    directory = cache.entry_dir(root, model.name, key)
    manifest = cache.read_entry(directory, key)
    if manifest is None:
        if (directory / cache.ENTRY_MANIFEST).exists():
            cache.warn(f"cache entry {directory} has an unreadable manifest; rebuilding it")
            _discard(directory)
        return None
    problem = cache.check_entry_files(directory, manifest)
    if problem:
        cache.warn(f"{problem}; rebuilding it")
        _discard(directory)
        return None
    cache.clean_stale_builds(root, model.name)
    compiled = CompiledModel(model=model, library=directory / manifest["library"]["file"], key=key,
                             entry=directory, config=config, _lazy={"manifest": manifest})
    _check_mass_matrix(compiled)
    return compiled


def _discard(directory: Path) -> None:
    try:
        cache.discard(directory)
    except OSError:
        pass  # a read-only cache: the rebuild goes to the private cache


def _build_entry(model: ManipulatorModel, config: CompileConfig, compiler: str, key: str,
                 previous: CompiledModel | None = None) -> CompiledModel:
    """Derive (unless ``previous`` holds the results), generate, compile and publish."""
    from .codegen import generate
    from .derive import derive

    lazy = dict(previous._lazy) if previous is not None else {}
    lazy.pop("manifest", None)
    t0 = time.perf_counter()
    eom = lazy.get("eom") or derive(model)
    t1 = time.perf_counter()
    functions = lazy.get("functions") or _make_functions(eom)
    t2 = time.perf_counter()
    sources = lazy.get("sources") or generate(eom, functions)
    t3 = time.perf_counter()

    def fill(directory: Path) -> dict:
        return _fill_entry(directory, model, eom, functions, sources, compiler, key, config)

    root = cache_dir(config)
    try:
        entry, manifest = cache.build_entry(root, model.name, key, fill)
    except OSError as exc:
        if cache.is_private(root) or not cache.is_write_failure(exc):
            raise CompileError(_write_failure(root, exc)) from None
        fallback = cache.private_cache()
        cache.warn(f"{_write_failure(root, exc)}; using the temporary cache {fallback}")
        found = _from_cache(model, config, key, fallback) if previous is None else None
        if found is not None:
            return found
        try:
            entry, manifest = cache.build_entry(fallback, model.name, key, fill)
        except OSError as exc2:
            raise CompileError(_write_failure(fallback, exc2)) from None
    t4 = time.perf_counter()
    timings = StageTimings(derive=t1 - t0, functions=t2 - t1, generate=t3 - t2, compile=t4 - t3)
    lazy.update(eom=eom, functions=functions, sources=sources, manifest=manifest)
    return CompiledModel(model=model, library=entry / manifest["library"]["file"], timings=timings, key=key,
                         entry=entry, config=config, _lazy=lazy)


def _write_failure(root: Path, exc: OSError) -> str:
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return f"no space left on the device of the cache {root}"
    if root.exists() and not root.is_dir():
        return f"cannot write the cache {root} (it is a file, not a directory)"
    return f"cannot write the cache {root} ({exc.strerror or exc})"


def _fill_entry(directory: Path, model, eom, functions, sources, compiler: str, key: str,
                config: CompileConfig) -> dict:
    """Compile into ``directory`` and serialize the functions; returns the manifest."""
    src = directory / "src"
    sources.write(src)
    key_file = f"{model.name}_key.c"
    (src / key_file).write_text(f"/* the cache key of model {model.name} (generated by dyngen) */\n"
                                f'const char {cache.KEY_SYMBOL}[] = "{key}";\n')
    c_files = [*sources.c_files, key_file]
    size = sum((src / f).stat().st_size for f in sources.c_files)
    cflags = tuple(config.cflags)
    if size > config.large_code_bytes:
        cflags = tuple("-O1" if re.fullmatch(r"-O([2-9s]|fast)", f) else f for f in cflags)
        logger.info("%s: %d bytes of generated C (> %d): compiling with -O1", model.name, size,
                    config.large_code_bytes)
    library = f"lib{model.name}.so"
    cmd = [compiler, *cflags, "-o", str(directory / library), *[str(src / f) for f in c_files], "-lm"]
    _run_compiler(cmd, src, model.name, config)
    manifest: dict[str, Any] = {
        "format": cache.ENTRY_FORMAT, "key": key, "model": model.name, "n": model.n,
        "coordinates": list(model.coordinates), "method": eom.method, "dynamics_form": functions.form,
        "compiler": compiler, "cflags": list(cflags), "casadi_version": cache.casadi_version(),
        "library": cache.file_record(directory, library), "functions": {}, "function_files": {},
    }
    (directory / "functions").mkdir()
    for fld in dataclasses.fields(functions):
        f = getattr(functions, fld.name)
        if f is None or isinstance(f, str):
            continue
        relative = f"functions/{fld.name}.casadi"
        f.save(str(directory / relative))
        manifest["function_files"][fld.name] = cache.file_record(directory, relative)
        manifest["functions"][fld.name] = {
            "name": f.name(), "instructions": int(f.n_instructions()),
            "inputs": [f.name_in(i) for i in range(f.n_in())],
            "outputs": [f.name_out(i) for i in range(f.n_out())],
            "size_in": [list(f.size_in(i)) for i in range(f.n_in())],
            "size_out": [list(f.size_out(i)) for i in range(f.n_out())],
            "sz_arg": int(f.sz_arg()), "sz_res": int(f.sz_res()), "sz_iw": int(f.sz_iw()), "sz_w": int(f.sz_w()),
            "sparsity_out": [[list(map(int, t)) for t in f.sparsity_out(i).get_triplet()]
                             for i in range(f.n_out())],
        }
    return manifest


def compile_standalone(files: dict[str, str], name: str, cflags: tuple[str, ...],
                       config: CompileConfig = CompileConfig()):
    """Compile C ``files`` (name -> text) into a cached shared library and load it verified.

    For code beside a model's own library (the closed-loop driver): the entry is keyed by the
    sha256 of the files, the compiler and ``cflags``; it gets the same digest and compiled-in
    key checks, stale-build cleanup and compile budget as a model's library. A damaged entry
    is rebuilt once (one-line warning). Returns the ``ctypes.CDLL``.
    """
    compiler = _compiler(config)
    digest = hashlib.sha256()
    for fname in sorted(files):
        digest.update(fname.encode() + b"\0" + files[fname].encode() + b"\0")
    digest.update("\0".join((cache.compiler_identity(compiler), *cflags)).encode())
    key = digest.hexdigest()
    library = f"lib{name}.so"

    def fill(directory: Path) -> dict:
        src = directory / "src"
        src.mkdir()
        for fname, text in files.items():
            (src / fname).write_text(text)
        (src / "key.c").write_text(f'const char {cache.KEY_SYMBOL}[] = "{key}";\n')
        c_files = sorted(f for f in files if f.endswith(".c")) + ["key.c"]
        cmd = [compiler, *cflags, "-o", str(directory / library), *[str(src / f) for f in c_files], "-lm"]
        _run_compiler(cmd, src, name, config)
        return {"format": cache.ENTRY_FORMAT, "key": key, "model": name,
                "library": cache.file_record(directory, library)}

    root = cache_dir(config)
    for attempt in range(2):
        entry = cache.entry_dir(root, name, key)
        if cache.read_entry(entry, key) is None:
            try:
                entry, _ = cache.build_entry(root, name, key, fill)
            except OSError as exc:
                raise CompileError(_write_failure(root, exc)) from None
        lib, problem = cache._verified_load(entry / library, None)
        if lib is not None:
            return lib
        if attempt:
            raise CompileError(f"{name}: {problem}; delete the cache entry {entry}")
        cache.warn(f"{problem}; rebuilding it")
        cache.discard(entry)
    raise AssertionError("unreachable")  # pragma: no cover


#: Runs the compiler as its child in the process group it leads, and kills that group when
#: its stdin reaches EOF: dyngen holds the other end, so the compiler never outlives dyngen,
#: even when dyngen is killed.
_SUPERVISOR = """
import os, signal, subprocess, sys, threading
child = subprocess.Popen(sys.argv[1:], stdin=subprocess.DEVNULL)
def watch():
    while os.read(0, 4096):
        pass
    os.killpg(0, signal.SIGKILL)
threading.Thread(target=watch, daemon=True).start()
code = child.wait()
os._exit(code if code >= 0 else 128 - code)
"""


def _run_compiler(cmd: list[str], cwd: Path, name: str, config: CompileConfig) -> None:
    """Run the compiler in its own process group under the time budget; the group is
    killed on timeout, on any exception (KeyboardInterrupt too) and when dyngen exits."""
    budget, origin = config.compile_timeout()
    logger.debug("compiling: %s", " ".join(cmd))
    supervised = [sys.executable, "-I", "-S", "-c", _SUPERVISOR, *cmd] if sys.executable else cmd
    proc = subprocess.Popen(supervised, cwd=cwd,
                            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    chunks: list[bytes] = []
    reader = threading.Thread(target=lambda: chunks.append(proc.stderr.read()), daemon=True)
    reader.start()
    try:
        proc.wait(timeout=budget)  # stdin stays open: the supervisor's lifeline
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        raise CompileError(f"compiling {name} exceeded the compile time budget of {budget:g} s ({origin}); "
                           "raise it with DYNGEN_COMPILE_TIMEOUT=<seconds> or CompileConfig(timeout=...)",
                           cmd) from None
    except BaseException:
        _kill_group(proc)
        raise
    finally:
        proc.stdin.close()
    reader.join(10)
    proc.stderr.close()
    err = b"".join(chunks)
    stderr = err.decode(errors="replace")
    if proc.returncode != 0:
        if "No space left on device" in stderr:
            raise OSError(errno.ENOSPC, "No space left on device")
        tail = stderr.strip().splitlines()[-1:] or [f"exit status {proc.returncode}"]
        raise CompileError(f"compiling {name} failed: {tail[0][:300]}", cmd, stderr[-4000:])


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait()


# ----------------------------------------------------------------------------- loading

load_library = cache.load_library  # the one verified loader (see dyngen.cache.load_library)
_OWNERS = cache._OWNERS

def _load_functions(compiled: CompiledModel):
    """The CasADi Functions serialized in the cache entry, or None (then they are rebuilt)."""
    manifest = compiled.manifest
    if not manifest or compiled.entry is None:
        return None
    import casadi as ca

    from .functions import ModelFunctions

    loaded = {}
    for attr, record in manifest["function_files"].items():
        problem = cache.check_file(compiled.entry, record)
        if problem:
            cache.warn(f"{problem}; deriving the functions again")
            return None
        try:
            loaded[attr] = ca.Function.load(str(compiled.entry / record["file"]))
        except RuntimeError as exc:
            cache.warn(f"{compiled.entry / record['file']} cannot be loaded ({str(exc)[:200]}); "
                       "deriving the functions again")
            return None
    return ModelFunctions(**loaded, form=manifest["dynamics_form"])


def _check_mass_matrix(compiled: CompiledModel) -> None:
    """M must be symmetric positive definite at the task's start (as :func:`derive` checks),
    evaluated in the cached library: the task is not part of the cache key."""
    from .checks import check_mass_matrix

    model, n = compiled.model, compiled.model.n
    field_name = _FIELD_OF_METHOD.get(compiled.manifest.get("method"), "[model]")
    where = f"{model.source}: {field_name}: mass matrix at the task's start q = {list(model.task.start)}"
    values = _call_mass_matrix(load_library(compiled), compiled.manifest["functions"]["mass_matrix"],
                               model.task.start, n)
    check_mass_matrix(values, where)


def _call_mass_matrix(lib, sig: dict, q, n: int):
    """M(q) from the library's ``<model>_mass_matrix`` (CasADi's C calling convention)."""
    import ctypes

    import numpy as np

    dp = ctypes.POINTER(ctypes.c_double)
    fn = getattr(lib, sig["name"])
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.POINTER(dp), ctypes.POINTER(dp), ctypes.POINTER(ctypes.c_longlong), dp, ctypes.c_int]
    rows, cols = sig["sparsity_out"][0]
    q_in, out = (ctypes.c_double * n)(*q), (ctypes.c_double * max(len(rows), 1))()
    arg = (dp * max(sig["sz_arg"], 1))(ctypes.cast(q_in, dp))
    res = (dp * max(sig["sz_res"], 1))(ctypes.cast(out, dp))
    iw = (ctypes.c_longlong * max(sig["sz_iw"], 1))()
    w = (ctypes.c_double * max(sig["sz_w"], 1))()
    if fn(arg, res, iw, w, 0) != 0:
        raise CompileError(f"{sig['name']} failed in the compiled library")
    values = np.zeros((n, n))
    values[rows, cols] = np.frombuffer(out, dtype=float)[:len(rows)]
    return values
