"""The library cache: where it lives, what a model's key is, entries that verify themselves,
and the one loader of a library (:func:`load_library`).

A cache entry is the directory ``<cache>/<model>-<key[:20]>/`` holding

- ``lib<model>.so``: the compiled library, which carries the full key as the C string
  ``dyngen_model_key``;
- ``functions/<function>.casadi``: the model's CasADi Functions (``Function.save``);
- ``entry.json``: the manifest, with what a loader needs without deriving anything (the
  sizes, the function names and work sizes, the dynamics form, operation counts, the printed
  M and N once a ``derive`` asked for them) and the sha256 of every file of the entry.

The key is the sha256 of the model's dynamics (every field of the
:class:`~dyngen.model.ManipulatorModel` except the task, the actuator bounds, the position
limits and the description: see :func:`model_fingerprint`), the generator (every source file
of the package and its C templates), the CasADi and sympy versions, and the compiler and its
flags. A changed task therefore reuses the library; a changed generator never does.

Entries are built in ``<cache>/.build-<model>-<key>-*`` and renamed into place (atomic), so
concurrent builds of one model all end with one complete entry; build directories left by a
killed build are removed on the next build of that model.
"""
from __future__ import annotations

import atexit
import ctypes
import dataclasses
import errno
import functools
import hashlib
import importlib.util
import json
import os
import shutil
import socket
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping

from .errors import CompileError

#: Fields of ManipulatorModel that do not change the compiled code (never part of the key).
NON_DYNAMICS_FIELDS = frozenset({"bounds", "task", "limits", "description", "source"})
ENTRY_MANIFEST = "entry.json"
ENTRY_FORMAT = 1
KEY_SYMBOL = "dyngen_model_key"
#: A build directory without an owner file is left alone this long (s): its builder may be
#: about to write the file.
ORPHAN_AGE = 60.0
#: A build directory of a live (or unknown) owner is removed after this long (s).
STALE_AGE = 24 * 3600.0


def warn(message: str) -> None:
    """A one-line RuntimeWarning (no source line is printed with it)."""
    warnings.warn_explicit(message, RuntimeWarning, "dyngen", 0)


# ------------------------------------------------------------------------------ the key

def model_fingerprint(model: Any) -> str:
    """sha256 of a canonical text of the model's dynamics-relevant fields.

    Walks the dataclass generically, so a field added later is part of the key unless it is
    listed in :data:`NON_DYNAMICS_FIELDS`. sympy objects are written with ``srepr`` (names
    and assumptions of every symbol), floats exactly (``float.hex``).
    """
    h = hashlib.sha256()
    for chunk in _canonical(model, top=True):
        h.update(chunk.encode())
        h.update(b"\0")
    return h.hexdigest()


def _canonical(value: Any, top: bool = False):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        yield f"dataclass {type(value).__module__}.{type(value).__qualname__}"
        for f in dataclasses.fields(value):
            if top and f.name in NON_DYNAMICS_FIELDS:
                continue
            yield f"field {f.name}"
            yield from _canonical(getattr(value, f.name))
        yield "end"
    elif value is None or isinstance(value, (bool, int, str)):
        yield f"{type(value).__name__} {value!r}"
    elif isinstance(value, float):
        yield f"float {value.hex()}"
    elif type(value).__module__.split(".")[0] == "sympy":
        import sympy as sp

        yield f"sympy {sp.srepr(value)}"
    elif isinstance(value, Mapping):
        yield f"mapping {len(value)}"
        for k in sorted(value, key=str):
            yield from _canonical(k)
            yield from _canonical(value[k])
    elif isinstance(value, (tuple, list)):
        yield f"sequence {len(value)}"
        for v in value:
            yield from _canonical(v)
    elif hasattr(value, "tolist"):  # numpy arrays and scalars
        yield f"array {getattr(value, 'shape', ())}"
        yield from _canonical(value.tolist())
    else:
        yield f"{type(value).__qualname__} {value!r}"


def _template_dir() -> Path | None:
    here = Path(__file__).resolve().parent
    for candidate in (here / "templates", here.parent / "templates"):
        if (candidate / "c").is_dir():
            return candidate
    return None


@functools.lru_cache(maxsize=None)
def generator_digest() -> str:
    """sha256 of every source file of the package and of its templates (the generator)."""
    here = Path(__file__).resolve().parent
    files = [(f"dyngen/{p.relative_to(here)}", p) for p in here.rglob("*.py") if "__pycache__" not in p.parts]
    templates = _template_dir()
    if templates is not None:
        files += [(f"templates/{p.relative_to(templates)}", p) for p in templates.rglob("*")
                  if p.is_file() and "__pycache__" not in p.parts]
    h = hashlib.sha256()
    for name, path in sorted(files):
        h.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


@functools.lru_cache(maxsize=None)
def casadi_version() -> str:
    """CasADi's installed distribution, without importing CasADi (that costs a quarter of a
    second): its dist-info name and the size and time of its package file."""
    spec = importlib.util.find_spec("casadi")
    if spec is None or spec.origin is None:
        return "none"
    package = Path(spec.origin).parent
    infos = sorted(p.name for p in package.parent.glob("casadi-*info"))
    stat = os.stat(spec.origin)
    return f"{infos} {stat.st_size} {stat.st_mtime_ns}"


def compiler_identity(compiler: str) -> str:
    """The compiler's resolved path, size and modification time."""
    real = os.path.realpath(compiler)
    try:
        st = os.stat(real)
        return f"{real} {st.st_size} {st.st_mtime_ns}"
    except OSError:
        return real


def cache_key(model: Any, compiler: str, cflags: tuple[str, ...]) -> str:
    """The full (64 hex digits) key of a model's library: see the module docstring."""
    import sympy

    parts = [f"dyngen-cache {ENTRY_FORMAT}", model_fingerprint(model), generator_digest(),
             casadi_version(), sympy.__version__, compiler_identity(compiler), *cflags]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()


# --------------------------------------------------------------------- the cache directory

_PRIVATE: list[Path] = []
_HOME_WARNED: list[bool] = []


def private_cache() -> Path:
    """This process's temporary cache (removed when the process exits)."""
    if not _PRIVATE:
        path = Path(tempfile.mkdtemp(prefix="dyngen-cache-"))
        _PRIVATE.append(path)
        atexit.register(shutil.rmtree, path, True)
    return _PRIVATE[0]


def is_private(path: Path) -> bool:
    return bool(_PRIVATE) and path == _PRIVATE[0]


def resolve_cache_dir(configured: str | os.PathLike | None) -> Path:
    """The absolute cache directory: ``configured``, ``$DYNGEN_CACHE_DIR`` or
    ``~/.cache/dyngen`` (a relative path is taken relative to the working directory).

    Without a usable home directory (``HOME`` empty, relative or ``/``) the private temporary
    cache is used, with a one-line warning.
    """
    if configured is not None and str(configured) != "":
        return Path(configured).expanduser().absolute()
    env = os.environ.get("DYNGEN_CACHE_DIR")
    if env:
        return Path(env).expanduser().absolute()
    home = os.path.expanduser("~")
    if not home or not os.path.isabs(home) or os.path.realpath(home) == "/":
        path = private_cache()
        if _HOME_WARNED:
            return path
        _HOME_WARNED.append(True)
        warn(f"no usable home directory (HOME={os.environ.get('HOME', '')!r}); using the temporary "
             f"cache {path} (set DYNGEN_CACHE_DIR to keep libraries)")
        return path
    return Path(home) / ".cache" / "dyngen"


def entry_dir(root: Path, name: str, key: str) -> Path:
    return root / f"{name}-{key[:20]}"


# --------------------------------------------------------------------------------- entries

def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_entry(directory: Path, key: str) -> dict | None:
    """The manifest of a complete entry of ``key``, or None (missing, or another key)."""
    try:
        manifest = json.loads((directory / ENTRY_MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("key") != key or manifest.get("format") != ENTRY_FORMAT:
        return None
    return manifest


def check_file(directory: Path, record: Mapping) -> str:
    """'' when the file recorded as {"file", "size", "sha256"} is intact, else the problem."""
    path = directory / record["file"]
    try:
        size = path.stat().st_size
    except OSError:
        return f"{path} is missing"
    if size != record["size"]:
        return f"{path} has {size} bytes, {record['size']} were recorded (truncated or replaced)"
    if sha256_file(path) != record["sha256"]:
        return f"{path} does not match the digest recorded when it was built (damaged or replaced)"
    return ""


def file_record(directory: Path, relative: str) -> dict:
    path = directory / relative
    return {"file": relative, "size": path.stat().st_size, "sha256": sha256_file(path)}


def write_json(path: Path, doc: dict) -> None:
    """Write ``doc`` to ``path`` atomically (temporary file and rename)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    os.replace(tmp, path)


def build_entry(root: Path, name: str, key: str, fill: Callable[[Path], dict]) -> tuple[Path, dict]:
    """Create the entry of ``key`` under ``root``: ``fill(directory)`` writes the files and
    returns the manifest (written last); the directory is then renamed into place.

    Returns (entry directory, manifest). When another process published a complete entry
    first, that one is kept and returned. Raises OSError when ``root`` cannot be written.
    """
    clean_stale_builds(root, name)
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".build-{name}-{key[:20]}-"))
    try:
        (tmp / "owner").write_text(f"{socket.gethostname()} {os.getpid()}\n")
        manifest = fill(tmp)
        write_json(tmp / ENTRY_MANIFEST, manifest)
        (tmp / "owner").unlink()
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; an entry is as readable as a plain mkdir
        final = _publish(tmp, entry_dir(root, name, key), key)
        return final, read_entry(final, key) or manifest  # the manifest of the entry kept
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _publish(tmp: Path, final: Path, key: str) -> Path:
    for _ in range(5):
        try:
            os.rename(tmp, final)
            return final
        except OSError as exc:
            if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise
        if read_entry(final, key) is not None and not check_entry_files(final, read_entry(final, key)):
            return final  # a concurrent build finished first: keep its (equivalent) entry
        discard(final)
    raise OSError(errno.EBUSY, f"could not replace the cache entry {final}")


def check_entry_files(directory: Path, manifest: dict) -> str:
    """'' when the library and every serialized function of the entry are intact."""
    for record in [manifest["library"], *manifest.get("function_files", {}).values()]:
        problem = check_file(directory, record)
        if problem:
            return problem
    return ""


def discard(directory: Path) -> None:
    """Move an entry out of the way (rename, so a process that mapped its library keeps a
    valid mapping), then delete it."""
    aside = directory.with_name(f".stale-{directory.name}-{os.getpid()}-{time.monotonic_ns()}")
    try:
        os.rename(directory, aside)
    except FileNotFoundError:
        return
    shutil.rmtree(aside, ignore_errors=True)


def clean_stale_builds(root: Path, name: str) -> None:
    """Remove build directories of ``name`` left by killed builds (never a live build's).

    A build directory whose owner process (on this host) is gone is removed at once; one
    without an owner file after :data:`ORPHAN_AGE`; any after :data:`STALE_AGE`.
    """
    try:
        candidates = [*root.glob(f".build-{name}-*"), *root.glob(f".stale-{name}-*"),
                      *root.glob(f"{name}-*/.build-*")]
    except OSError:
        return
    host, now = socket.gethostname(), time.time()
    for path in candidates:
        try:
            age = now - path.stat().st_mtime
            if _is_stale(path, host, age):
                shutil.rmtree(path, ignore_errors=True)
        except OSError:
            continue


def _is_stale(path: Path, host: str, age: float) -> bool:
    if path.name.startswith(".stale-") or age > STALE_AGE:
        return True
    try:
        owner_host, pid = (path / "owner").read_text().split()
    except (OSError, ValueError):
        return age > ORPHAN_AGE
    if owner_host != host:
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except (PermissionError, ValueError):
        return False
    return False


def is_write_failure(exc: OSError) -> bool:
    """Whether an OSError means the cache cannot be written (read-only, full, not a dir)."""
    return exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT,
                         errno.ENOTDIR, errno.EEXIST, errno.ENOENT, errno.EISDIR)


# --------------------------------------------------------------------------------- loading

_HANDLES: dict[Path, tuple[tuple, ctypes.CDLL]] = {}  # verified library -> (stat, handle)
_POISONED: set[Path] = set()  # paths whose dlopen gave a wrong library (dlopen caches by path)
_OWNERS: dict[Path, Any] = {}  # library -> the CompiledModel that can rebuild it


def load_library(compiled: Any) -> ctypes.CDLL:
    """The verified ``ctypes.CDLL`` of a compiled model; the only way to load a library.

    ``compiled`` is a :class:`~dyngen.build.CompiledModel`, an object with a ``library``
    attribute, or a library path. Before ``dlopen``, the file must match the size and sha256 recorded in its
    cache entry; after, the key compiled into it must be the model's. On any mismatch or
    load failure the library is rebuilt (one-line warning) and the damaged file is never
    loaded; CompileError when it cannot be rebuilt.
    """
    owner = compiled if hasattr(compiled, "_rebuild") else None
    path = Path(compiled) if isinstance(compiled, (str, os.PathLike)) else compiled.library
    if path is None:
        raise CompileError(f"{getattr(compiled, 'model', None) and compiled.model.name}: no compiled library "
                           "(no C compiler was found)")
    path = Path(path)
    owner = owner or _OWNERS.get(path)
    for attempt in range(2):
        lib, problem = _verified_load(path, owner)
        if lib is not None:
            if owner is not None:
                _OWNERS[path] = owner
            return lib
        if owner is None or attempt:
            raise CompileError(f"library {path}: {problem}; rebuild it (delete the cache entry {path.parent})")
        warn(f"{problem}; rebuilding it")
        try:
            discard(path.parent)
        except OSError:
            pass  # a read-only cache: the rebuild goes to the private cache
        owner._rebuild()
        path = owner.library
    raise AssertionError("unreachable")  # pragma: no cover


def _verified_load(path: Path, owner: Any) -> tuple[ctypes.CDLL | None, str]:
    try:
        st = path.stat()
    except OSError:
        return None, f"library {path} is missing"
    signature = (st.st_ino, st.st_size, st.st_mtime_ns)
    known = _HANDLES.get(path)
    if known is not None and known[0] == signature:
        return known[1], ""
    manifest = owner.manifest if owner is not None and owner.manifest else read_entry(
        path.parent, _manifest_key(path.parent))
    if not manifest:
        return None, f"library {path} has no cache manifest (its digest cannot be checked)"
    problem = check_file(path.parent, manifest["library"])
    if problem:
        return None, problem
    key = owner.key if owner is not None else manifest["key"]
    target = path
    if path in _POISONED:  # dlopen would return the wrong library it loaded from this path
        target = private_cache() / f"{path.stem}-{manifest['library']['sha256'][:16]}.so"
        shutil.copyfile(path, target)
    try:
        lib = ctypes.CDLL(str(target), mode=getattr(ctypes, "RTLD_LOCAL", 0))
    except OSError as exc:
        return None, f"library {path} cannot be loaded ({str(exc).splitlines()[0][:200]})"
    try:
        found = (ctypes.c_char * 65).in_dll(lib, KEY_SYMBOL).value.decode()
    except (ValueError, UnicodeDecodeError):
        found = "<none>"
    if found != key:
        _POISONED.add(path)
        return None, f"library {path} was built for another model (key {found[:20]}, expected {key[:20]})"
    _HANDLES[path] = (signature, lib)
    return lib, ""


def _manifest_key(directory: Path) -> str:
    try:
        return str(json.loads((directory / ENTRY_MANIFEST).read_text()).get("key"))
    except (OSError, ValueError, AttributeError):
        return ""
