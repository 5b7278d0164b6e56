"""Native harnesses: the CasADi-generated function and Pinocchio's ``aba`` in tight loops.

``c/loop.c`` is compiled together with a model's generated ``<model>_casadi.c`` with the
flags dyngen compiles its libraries with; ``c/aba_loop.cpp`` is compiled with the same
flags against the headers and library shipped in the ``pin`` wheel (``cmeel.prefix``).
Both read their states from a text file, time CALLS calls with ``CLOCK_MONOTONIC`` and
print ``ns_per_call``, a checksum and the result at the first state, which the suite
compares with the Python-side value. Binaries are cached under
``<dyngen cache>/bench/<hash>`` (hash of sources, compiler and flags).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

HERE = Path(__file__).resolve().parent
LOOP_C = HERE / "c" / "loop.c"
ABA_CPP = HERE / "c" / "aba_loop.cpp"
STATES = 16  # distinct states the loops cycle through
# Compile definitions of the pinocchio::pinocchio_headers / pinocchio_default CMake targets.
PINOCCHIO_DEFINES = ("-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
                     "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
                     "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", "-DNDEBUG")
CXX_TIMEOUT = 600.0  # s, the Pinocchio harness build (about a minute on 2 cores)


class HarnessUnavailable(RuntimeError):
    """A native harness cannot be built here; the message says why."""


def native_flags() -> tuple[str, ...]:
    """dyngen's library flags without the shared-library ones."""
    from dyngen.build import CFLAGS

    return tuple(f for f in CFLAGS if f not in ("-shared", "-fPIC"))


def bench_cache() -> Path:
    from dyngen.build import cache_dir

    return cache_dir() / "bench"


def random_states(model, count: int = STATES, seed: int = 42) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seeded (q, qdot, R), shape (count, n) each, around the task box and inside the bounds."""
    rng = np.random.default_rng(seed)
    lo = np.minimum(model.task.start, model.task.target) - 0.5
    hi = np.maximum(model.task.start, model.task.target) + 0.5
    q = rng.uniform(lo, hi, size=(count, model.n))
    qd = rng.uniform(-1.0, 1.0, size=(count, model.n))
    R = rng.uniform(model.bounds.lower, model.bounds.upper, size=(count, model.n))
    return q, qd, R


def write_states(path: Path, q: np.ndarray, qd: np.ndarray, R: np.ndarray) -> Path:
    lines = [f"{q.shape[1]} {q.shape[0]}"]
    lines += [" ".join(f"{v:.17g}" for v in np.concatenate([a, b, c])) for a, b, c in zip(q, qd, R)]
    path.write_text("\n".join(lines) + "\n")
    return path


@dataclass(frozen=True)
class LoopRun:
    ns_per_call: float
    first: np.ndarray


@dataclass(frozen=True)
class NativeLoop:
    """A built harness binary and the argument files it runs with."""

    binary: Path
    inputs: tuple[str, ...]
    compiler: str
    flags: tuple[str, ...]

    def run(self, calls: int) -> LoopRun:
        proc = subprocess.run([str(self.binary), *self.inputs, str(int(calls))], capture_output=True,
                              text=True, timeout=600)
        if proc.returncode != 0:
            raise HarnessUnavailable(f"{self.binary.name} failed: {proc.stderr.strip()[-300:]}")
        out = {line.split(" ", 1)[0]: line.split(" ", 1)[1] for line in proc.stdout.splitlines() if " " in line}
        return LoopRun(float(out["ns_per_call"]), np.array([float(v) for v in out["first"].split()]))

    def block(self, k: int) -> float:
        """Seconds per call of a k-call loop (the process start is not timed)."""
        return self.run(k).ns_per_call * 1e-9


def _binary_path(name: str, sources: Sequence[tuple[str, str]], cmd_tail: Sequence[str],
                 compiler: str, flags: Sequence[str]) -> Path:
    """``<bench cache>/<name>-<hash>/<name>``, hashed over sources, compiler and flags."""
    key = hashlib.sha256("\0".join([compiler, *flags, *cmd_tail, *(f"{n}\0{t}" for n, t in sources)])
                         .encode()).hexdigest()[:20]
    return bench_cache() / f"{name}-{key}" / name


def _cached_build(name: str, sources: Sequence[tuple[str, str]], cmd_tail: Sequence[str],
                  compiler: str, flags: Sequence[str], timeout: float) -> Path:
    """Compile ``sources`` (file name, text) into :func:`_binary_path` unless it exists."""
    binary = _binary_path(name, sources, cmd_tail, compiler, flags)
    directory = binary.parent
    if binary.exists():
        return binary
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory, prefix=".build-") as tmp:
        for fname, text in sources:
            (Path(tmp) / fname).write_text(text)
        out = Path(tmp) / name
        cmd = [compiler, *flags, "-I", tmp, "-o", str(out), *[str(Path(tmp) / f) for f, _ in sources
                                                              if f.endswith((".c", ".cpp"))], *cmd_tail]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise HarnessUnavailable(f"building {name} took longer than {timeout:.0f} s") from None
        if proc.returncode != 0:
            tail = [ln for ln in proc.stderr.splitlines() if "error" in ln][:1] or proc.stderr.splitlines()[-1:]
            raise HarnessUnavailable(f"building {name} failed: {(tail or ['no output'])[0][:300]}")
        os.replace(out, binary)
    return binary


def casadi_loop(compiled, function: str, workdir: Path, states) -> NativeLoop:
    """``c/loop.c`` + the model's ``<model>_casadi.c``, timing ``<model>_<function>``."""
    from dyngen.build import find_compiler

    compiler = find_compiler()
    if compiler is None:
        raise HarnessUnavailable("no C compiler found (set CC)")
    stem = f"{compiled.model.name}_casadi"
    files = compiled.sources.files
    sources = [("loop.c", LOOP_C.read_text()), (f"{stem}.c", files[f"{stem}.c"]), (f"{stem}.h", files[f"{stem}.h"])]
    flags = (*native_flags(), f"-DBENCH_FUNCTION={compiled.model.name}_{function}")
    binary = _cached_build(f"loop-{compiled.model.name}", sources, ["-lm"], compiler, flags, 600.0)
    path = write_states(workdir / f"states-{compiled.model.name}.txt", *states)
    return NativeLoop(binary, (str(path),), Path(compiler).name, flags)


# ------------------------------------------------------------------------------ Pinocchio

def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def joint_rows(arm) -> list[dict]:
    """Pinocchio joints of a DH arm (:class:`dyngen.model.SerialArm`), base first.

    The joint frame B_i has its z axis on joint i (as in :mod:`dyngen.serial`):
    B_i = B_{i-1} Rx(alpha) Tx(a) Rz(theta_i) Tz(d_i), with (a, alpha) of link i-1 for
    standard DH (none for the first link) and of link i for modified DH. Standard-DH
    inertial data are moved from link frame i = B_i Tx(a_i) Rx(alpha_i) into B_i.
    """
    modified = arm.convention == "modified"
    rows = []
    for i, link in enumerate(arm.links):
        placing = link if modified else (arm.links[i - 1] if i > 0 else None)
        a, alpha = (placing.a, placing.alpha) if placing is not None else (0.0, 0.0)
        R = _rot_x(alpha) @ _rot_z(link.theta)
        p = np.array([a, 0.0, 0.0]) + R @ np.array([0.0, 0.0, link.d])
        com, inertia = np.asarray(link.com, float), np.asarray(link.inertia, float)
        if not modified:
            rot = _rot_x(link.alpha)
            com = np.array([link.a, 0.0, 0.0]) + rot @ com
            inertia = rot @ inertia @ rot.T
        rows.append({"prismatic": link.joint == "prismatic", "R": R, "p": p, "mass": float(link.mass),
                     "com": com, "inertia": inertia, "armature": float(link.motor_inertia)})
    return rows


def pinocchio_model(arm):
    """A ``pinocchio.Model`` of a DH arm, with armature and gravity (see :func:`joint_rows`)."""
    return model_from_rows(joint_rows(arm), arm.gravity)


def model_from_rows(rows: list[dict], gravity):
    """The ``pinocchio.Model`` of z joints that ``c/aba_loop.cpp`` builds from ``rows``."""
    import pinocchio as pin

    model = pin.Model()
    parent = 0
    for i, row in enumerate(rows):
        joint = pin.JointModelPZ() if row["prismatic"] else pin.JointModelRZ()
        parent = model.addJoint(parent, joint, pin.SE3(row["R"], row["p"]), f"joint{i + 1}")
        model.appendBodyToJoint(parent, pin.Inertia(row["mass"], row["com"], row["inertia"]), pin.SE3.Identity())
    model.armature = np.array([row["armature"] for row in rows])
    model.gravity.linear = np.asarray(gravity, float)
    return model


def _z_to(axis: np.ndarray) -> np.ndarray:
    """A rotation Q with Q e_z = axis (unit)."""
    a = axis / np.linalg.norm(axis)
    c = float(a[2])
    if c > 1.0 - 1e-15:
        return np.eye(3)
    if c < -1.0 + 1e-15:
        return _rot_x(np.pi)
    v = np.array([-a[1], a[0], 0.0])  # e_z x a
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def pinocchio_rows(model) -> list[dict]:
    """Joint rows (as :func:`joint_rows`) of a serial ``pinocchio.Model`` with 1-DOF joints.

    A joint about (along) any axis a becomes a joint about (along) z of the frame rotated by
    Q with Q e_z = a; the placements and inertias are expressed in the rotated frames, so
    the C++ harness, which knows z joints only, computes the same dynamics.
    """
    import pinocchio as pin

    rows, Q_parent, q0 = [], np.eye(3), pin.neutral(model)
    for i in range(1, model.njoints):
        joint = model.joints[i]
        if model.parents[i] != i - 1 or joint.nv != 1:
            raise HarnessUnavailable(f"the Pinocchio model is not a serial chain of 1-DOF joints (joint {i})")
        jdata = joint.createData()
        joint.calc(jdata, q0)
        S = np.asarray(jdata.S, float).ravel()  # motion subspace: linear, angular
        prismatic = np.linalg.norm(S[3:]) < 0.5
        Q = _z_to(S[:3] if prismatic else S[3:])
        placement, inertia = model.jointPlacements[i], model.inertias[i]
        rows.append({"prismatic": bool(prismatic), "R": Q_parent.T @ placement.rotation @ Q,
                     "p": Q_parent.T @ placement.translation, "mass": float(inertia.mass),
                     "com": Q.T @ inertia.lever, "inertia": Q.T @ inertia.inertia @ Q,
                     "armature": float(model.armature[joint.idx_v])})
        Q_parent = Q
    return rows


def pinocchio_description(arm) -> str:
    """The model file read by ``c/aba_loop.cpp``, of a DH arm or a serial ``pinocchio.Model``."""
    if hasattr(arm, "njoints"):
        rows, gravity = pinocchio_rows(arm), np.asarray(arm.gravity.linear, float)
    else:
        rows, gravity = joint_rows(arm), arm.gravity
    lines = [f"{len(rows)} " + " ".join(f"{g:.17g}" for g in gravity)]
    for row in rows:
        values = [*row["R"].ravel(), *row["p"], row["mass"], *row["com"], *row["inertia"].ravel(), row["armature"]]
        lines.append(f"{int(row['prismatic'])} " + " ".join(f"{v:.17g}" for v in values))
    return "\n".join(lines) + "\n"


def pinocchio_prefix() -> Path:
    """The ``cmeel.prefix`` directory of the installed ``pin`` wheel."""
    try:
        import pinocchio
    except ImportError as exc:
        raise HarnessUnavailable(f"pinocchio is not installed ({exc})") from None
    for parent in Path(pinocchio.__file__).resolve().parents:
        if parent.name == "cmeel.prefix":
            return parent
    for base in map(Path, sys.path):
        if (base / "cmeel.prefix" / "include" / "pinocchio").is_dir():
            return base / "cmeel.prefix"
    raise HarnessUnavailable("no cmeel.prefix/include/pinocchio next to the pinocchio module")


def resolve_path(spec: str) -> str:
    """``erd:<path>`` -> that file of the example-robot-data package; anything else unchanged."""
    if not spec.startswith("erd:"):
        return spec
    path = pinocchio_prefix() / "share" / "example-robot-data" / "robots" / spec[4:]
    if not path.exists():
        raise HarnessUnavailable(f"{spec}: not in the installed example-robot-data ({path} missing)")
    return str(path)


def eigen_include(prefix: Path) -> Path:
    """Eigen headers: a cmeel-eigen package, the system's, or the copy shipped with CasADi."""
    candidates = [prefix / "include" / "eigen3", Path("/usr/include/eigen3"), Path("/usr/local/include/eigen3")]
    try:
        import casadi

        candidates.append(Path(casadi.__file__).resolve().parent / "include" / "eigen3")
    except ImportError:
        pass
    for path in candidates:
        if (path / "Eigen" / "Core").exists():
            return path
    raise HarnessUnavailable("no Eigen headers found (cmeel-eigen, /usr/include/eigen3 or CasADi's copy)")


def aba_loop(arm, workdir: Path, states, build: bool = True) -> NativeLoop:
    """``c/aba_loop.cpp`` built against the ``pin`` wheel (cached; ``build=False``: cache only),
    for a DH arm or a serial ``pinocchio.Model`` (:func:`pinocchio_description`)."""
    prefix = pinocchio_prefix()
    if not (prefix / "include" / "pinocchio" / "algorithm" / "aba.hpp").exists():
        raise HarnessUnavailable(f"the pin wheel ships no C++ headers (looked in {prefix.name}/include)")
    compiler = shutil.which(os.environ.get("CXX") or "c++") or shutil.which("g++") or shutil.which("clang++")
    if compiler is None:
        raise HarnessUnavailable("no C++ compiler found (set CXX)")
    lib = prefix / "lib"
    flags = (*native_flags(), "-std=c++17", *PINOCCHIO_DEFINES, "-I", str(prefix / "include"),
             "-I", str(eigen_include(prefix)))
    tail = ["-L", str(lib), "-lpinocchio_default", f"-Wl,-rpath,{lib}"]
    source = [("aba_loop.cpp", ABA_CPP.read_text())]
    if not build and not _binary_path("aba_loop", source, tail, compiler, flags).exists():
        raise HarnessUnavailable("not built in --quick (the C++ build takes about a minute); "
                                 "run the full suite once to build and cache it")
    binary = _cached_build("aba_loop", source, tail, compiler, flags, CXX_TIMEOUT)
    model_path = workdir / "pinocchio-model.txt"
    model_path.write_text(pinocchio_description(arm))
    path = write_states(workdir / "states-pinocchio.txt", *states)
    return NativeLoop(binary, (str(model_path), str(path)), Path(compiler).name, flags)

