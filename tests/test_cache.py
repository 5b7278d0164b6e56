"""The cache under damage and bad settings: a damaged library is rebuilt and never loaded,
an unwritable cache falls back to a private one, killed builds leave nothing behind, and
the compiler runs under a time budget and never outlives dyngen."""
from __future__ import annotations

import dataclasses
import errno
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import pytest

from dyngen import cache
from dyngen.build import CompileConfig, build_model
from dyngen.errors import CompileError
from dyngen.model import Task
from dyngen.models import get_model
from dyngen.simulate import PControl, simulate

ROOT = Path(__file__).resolve().parent.parent
T1 = 2 * math.sqrt(2 * 293 / 600)  # polar, joint 1 alone over 2 rad: I = J + M a^2 = 293 kg m^2


def polar_joint1(**parameters):
    model = get_model("polar")
    return dataclasses.replace(model, parameters=dict(model.parameters, **parameters),
                               task=Task(start=(0.0, 0.0), target=(2.0, 0.0), tolerance=(0.01, 0.01)))


VICTIM = """
import sys
sys.path.insert(0, sys.argv[2])
from test_cache import polar_joint1
from dyngen.build import CompileConfig, build_model
from dyngen.simulate import PControl, simulate
compiled = build_model(polar_joint1(), CompileConfig(cache_dir=sys.argv[1]))
r = simulate(compiled, PControl((0,), (), (1.0, 0.0)))
print(r.status.name, repr(r.T))
"""


def run_victim(cache_dir: Path) -> tuple[float, list[str]]:
    """Simulate polar's joint 1 alone in a fresh process; returns (T, stderr lines)."""
    proc = subprocess.run([sys.executable, "-c", VICTIM, str(cache_dir), str(Path(__file__).parent)],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr[-2000:]}"  # -7 would be SIGBUS
    status, T = proc.stdout.split()
    assert status == "SUCCESS"
    return float(T), proc.stderr.splitlines()


@pytest.fixture(scope="module")
def seeded(tmp_path_factory):
    """A cache holding polar_joint1's entry, and the library of a polar with another gripper
    mass (same code, other constants: a library of the same size that gives another T)."""
    seed = tmp_path_factory.mktemp("seed")
    T, err = run_victim(seed)
    assert abs(T - T1) < 1e-9 and err == []
    other = tmp_path_factory.mktemp("other")
    build_model(polar_joint1(M=50.0), CompileConfig(cache_dir=other))
    return seed, next(other.glob("polar-*/libpolar.so"))


def _truncate(lib: Path, other: Path) -> None:
    os.truncate(lib, lib.stat().st_size // 2)


def _zero_part(lib: Path, other: Path) -> None:
    with open(lib, "r+b") as fh:
        fh.seek(lib.stat().st_size // 3)
        fh.write(bytes(4096))


def _replace(lib: Path, other: Path) -> None:
    assert other.stat().st_size == lib.stat().st_size
    with open(lib, "r+b") as fh:  # in place, as a careless copy would
        fh.write(other.read_bytes())


def _replace_and_forge_digest(lib: Path, other: Path) -> None:
    _replace(lib, other)
    manifest_path = lib.parent / cache.ENTRY_MANIFEST
    manifest = json.loads(manifest_path.read_text())
    manifest["library"].update(size=other.stat().st_size, sha256=cache.sha256_file(other))
    manifest_path.write_text(json.dumps(manifest))


def _garble_manifest(lib: Path, other: Path) -> None:
    (lib.parent / cache.ENTRY_MANIFEST).write_text('{"format": 1, "key": ')


@pytest.mark.parametrize("damage", [_truncate, _zero_part, _replace, _replace_and_forge_digest, _garble_manifest],
                         ids=["truncated", "zeroed", "replaced", "replaced-with-forged-digest", "bad-manifest"])
def test_damaged_library_is_rebuilt_never_loaded(seeded, damage, tmp_path):
    seed, other = seeded
    shutil.copytree(seed, tmp_path, dirs_exist_ok=True)
    lib = next(tmp_path.glob("polar-*/libpolar.so"))
    damage(lib, other)
    T, err = run_victim(tmp_path)
    assert abs(T - T1) < 1e-9  # the closed form, not the other model's 2*sqrt(2*243/600)
    assert len(err) == 1 and "rebuilding" in err[0], err
    assert "Traceback" not in err[0]
    if damage in (_truncate, _replace_and_forge_digest):
        T_again, err_again = run_victim(tmp_path)  # the rebuilt entry on disk is intact
        assert abs(T_again - T1) < 1e-9 and err_again == []


def test_library_damaged_after_build_is_rebuilt_before_loading(tmp_path):
    compiled = build_model(polar_joint1(), CompileConfig(cache_dir=tmp_path))  # cold: nothing loaded yet
    lib = compiled.library
    os.truncate(lib, 100)
    with pytest.warns(RuntimeWarning, match="rebuilding"):
        r = simulate(compiled, PControl((0,), (), (1.0, 0.0)))
    assert r.success and abs(r.T - T1) < 1e-9
    assert lib.stat().st_size > 100


def test_damaged_serialized_function_is_never_loaded(tmp_path):
    config = CompileConfig(cache_dir=tmp_path)
    cold = build_model(get_model("polar"), config)
    args = ([0.1, 0.2], [0.3, 0.4], [5, 6])
    expected = float(cold.functions.forward_dynamics(*args)[0])
    function_file = cold.entry / "functions" / "forward_dynamics.casadi"
    function_file.write_text("garbage")
    with pytest.warns(RuntimeWarning, match="rebuilding"):
        rebuilt = build_model(get_model("polar"), config)
    assert not rebuilt.timings.cached and float(rebuilt.functions.forward_dynamics(*args)[0]) == expected
    warm = build_model(get_model("polar"), config)
    function_file.write_text("garbage")  # damaged after the build, before the first use
    with pytest.warns(RuntimeWarning, match="deriving the functions again"):
        assert float(warm.functions.forward_dynamics(*args)[0]) == expected


# ---------------------------------------------------------------------- the cache directory

def test_cache_dir_is_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("DYNGEN_CACHE_DIR", "relative/cache")
    assert cache.resolve_cache_dir(None) == tmp_path / "relative" / "cache"
    assert cache.resolve_cache_dir("here") == tmp_path / "here"
    monkeypatch.delenv("DYNGEN_CACHE_DIR")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.resolve_cache_dir(None) == tmp_path / "home" / ".cache" / "dyngen"


RELATIVE = """
import sys
from dyngen.build import build_model
from dyngen.models import get_model
print(build_model(get_model("polar")).library)
"""


@pytest.mark.parametrize("env", [{"DYNGEN_CACHE_DIR": "rel/cache"}, {"HOME": ""}], ids=["relative", "no-home"])
def test_relative_cache_dir_and_empty_home(tmp_path, env):
    environ = {k: v for k, v in os.environ.items() if k != "DYNGEN_CACHE_DIR"}
    environ.update(env, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", RELATIVE], capture_output=True, text=True, cwd=tmp_path,
                          env=environ, timeout=300)
    assert proc.returncode == 0, proc.stderr
    library = Path(proc.stdout.strip())
    assert library.is_absolute()
    if "DYNGEN_CACHE_DIR" in env:
        assert library.is_relative_to(tmp_path / "rel" / "cache") and proc.stderr == ""
    else:
        assert library.is_relative_to(tempfile.gettempdir())
        assert len(proc.stderr.splitlines()) == 1 and "no usable home directory" in proc.stderr
        assert not library.exists()  # the private cache is removed when the process exits


def _simulates_correctly(compiled) -> bool:
    r = simulate(compiled, PControl((0,), (), (1.0, 0.0)))
    return r.success and abs(r.T - T1) < 1e-9


def test_cache_path_that_is_a_file_falls_back(tmp_path):
    path = tmp_path / "not-a-dir"
    path.write_text("x")
    with pytest.warns(RuntimeWarning, match="cannot write the cache") as caught:
        compiled = build_model(polar_joint1(), CompileConfig(cache_dir=path))
    assert len(caught) == 1 and "\n" not in str(caught[0].message)
    assert cache.is_private(compiled.library.parent.parent) and _simulates_correctly(compiled)
    assert path.read_text() == "x"


def test_read_only_cache_falls_back_and_still_serves_warm_builds(tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    warm_source = tmp_path / "warm"
    build_model(polar_joint1(), CompileConfig(cache_dir=warm_source))
    shutil.copytree(warm_source, ro, dirs_exist_ok=True)
    os.chmod(ro, 0o555)
    real_mkdtemp = tempfile.mkdtemp

    def mkdtemp(suffix=None, prefix=None, dir=None):  # root ignores the mode bits: refuse as the kernel would
        if dir is not None and Path(dir) == ro:
            raise PermissionError(errno.EACCES, "Permission denied", str(dir))
        return real_mkdtemp(suffix, prefix, dir)

    monkeypatch.setattr(cache.tempfile, "mkdtemp", mkdtemp)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            warm = build_model(polar_joint1(), CompileConfig(cache_dir=ro))  # read only: fine
        assert warm.timings.cached and warm.library.is_relative_to(ro) and _simulates_correctly(warm)
        other = dataclasses.replace(polar_joint1(), parameters=dict(polar_joint1().parameters, J=200.0))
        with pytest.warns(RuntimeWarning, match="cannot write the cache .*Permission denied"):
            fresh = build_model(other, CompileConfig(cache_dir=ro))
        assert not fresh.library.is_relative_to(ro) and fresh.library.exists()
    finally:
        os.chmod(ro, 0o755)


def test_full_disk_is_one_line(tmp_path, monkeypatch):
    real = cache.write_json
    full = {tmp_path / "full"}

    def write_json(path, doc):
        if any(path.is_relative_to(p) for p in full):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, doc)

    monkeypatch.setattr(cache, "write_json", write_json)
    with pytest.warns(RuntimeWarning, match="no space left on the device of the cache") as caught:
        compiled = build_model(polar_joint1(), CompileConfig(cache_dir=tmp_path / "full"))
    assert "\n" not in str(caught[0].message) and _simulates_correctly(compiled)
    full.add(cache.private_cache())
    other = dataclasses.replace(polar_joint1(), parameters=dict(polar_joint1().parameters, J=201.0))
    with pytest.raises(CompileError, match="no space left") as raised, pytest.warns(RuntimeWarning):
        build_model(other, CompileConfig(cache_dir=tmp_path / "full"))
    assert "\n" not in str(raised.value)
    assert not list((tmp_path / "full").glob(".build-*"))


# ------------------------------------------------------------------ killed builds, budgets

def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def test_stale_build_directories_are_cleaned(tmp_path):
    host = socket.gethostname()
    dirs = {}
    for label, owner, age in (("dead", f"{host} {_dead_pid()}", 0), ("orphan", None, 600),
                              ("live", f"{host} {os.getpid()}", 0), ("fresh", None, 0)):
        d = tmp_path / f".build-polar-0123456789abcdefghij-{label}"
        d.mkdir()
        (d / "junk.c").write_text("int x;")
        if owner:
            (d / "owner").write_text(owner + "\n")
        os.utime(d, (time.time() - age, time.time() - age))
        dirs[label] = d
    other = tmp_path / ".build-planar3-0123456789abcdefghij-dead"
    other.mkdir()
    (other / "owner").write_text(f"{host} {_dead_pid()}\n")
    build_model(polar_joint1(), CompileConfig(cache_dir=tmp_path))
    assert not dirs["dead"].exists() and not dirs["orphan"].exists()
    assert dirs["live"].exists() and dirs["fresh"].exists() and other.exists()


FAKE_CC = """#!/bin/sh
echo $$ >> "$DYNGEN_TEST_PIDS"
sleep 600 &
echo $! >> "$DYNGEN_TEST_PIDS"
wait
"""


def _fake_compiler(tmp_path: Path) -> Path:
    cc = tmp_path / "slow-cc"
    cc.write_text(FAKE_CC)
    cc.chmod(0o755)
    return cc


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _pids(path: Path, count: int, timeout: float = 60.0) -> list[int]:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if path.exists() and len(path.read_text().split()) >= count:
            return [int(p) for p in path.read_text().split()]
        time.sleep(0.05)
    raise AssertionError("the fake compiler did not start")


def _all_dead(pids: list[int], timeout: float = 10.0) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if not any(_alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


def test_compile_time_budget_kills_the_compiler(tmp_path, monkeypatch):
    pids = tmp_path / "pids"
    monkeypatch.setenv("DYNGEN_TEST_PIDS", str(pids))
    config = CompileConfig(compiler=str(_fake_compiler(tmp_path)), cache_dir=tmp_path / "cache", timeout=1.5)
    with pytest.raises(CompileError, match=r"compile time budget of 1.5 s .*DYNGEN_COMPILE_TIMEOUT") as raised:
        build_model(polar_joint1(), config)
    assert "\n" not in str(raised.value)
    assert _all_dead(_pids(pids, 2))
    assert not list((tmp_path / "cache").glob(".build-*"))
    monkeypatch.setenv("DYNGEN_COMPILE_TIMEOUT", "soon")
    with pytest.raises(CompileError, match="DYNGEN_COMPILE_TIMEOUT: expected seconds > 0, got 'soon'"):
        build_model(polar_joint1(), CompileConfig(compiler=config.compiler, cache_dir=config.cache_dir))
    with pytest.raises(CompileError, match="CompileConfig.timeout"):
        CompileConfig(timeout=-1)


KILLED = """
import sys
from dyngen.build import CompileConfig, build_model
from dyngen.models import get_model
build_model(get_model("polar"), CompileConfig(compiler=sys.argv[1], cache_dir=sys.argv[2]))
"""


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT], ids=["kill", "term", "int"])
def test_no_compiler_outlives_a_killed_build_and_its_directory_is_cleaned(tmp_path, sig):
    pids = tmp_path / "pids"
    root = tmp_path / "cache"
    proc = subprocess.Popen([sys.executable, "-c", KILLED, str(_fake_compiler(tmp_path)), str(root)],
                            cwd=ROOT, env=dict(os.environ, DYNGEN_TEST_PIDS=str(pids)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    compiler_pids = _pids(pids, 2)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert _all_dead(compiler_pids), "the compiler kept running after dyngen exited"
    if sig == signal.SIGKILL:
        assert list(root.glob(".build-polar-*"))  # left behind: nobody could clean up
    compiled = build_model(get_model("polar"), CompileConfig(cache_dir=root))
    assert compiled.library.exists()
    assert not list(root.glob(".build-*"))


def test_large_generated_code_is_compiled_with_O1(tmp_path, caplog):
    import logging

    with caplog.at_level(logging.INFO, logger="dyngen.build"):
        compiled = build_model(polar_joint1(), CompileConfig(cache_dir=tmp_path, large_code_bytes=1000))
    assert "-O1" in compiled.manifest["cflags"] and "-O3" not in compiled.manifest["cflags"]
    assert any("compiling with -O1" in r.message for r in caplog.records)
    assert _simulates_correctly(compiled)


# -------------------------------------------------------------------------------- the key

def test_key_walks_every_dynamics_field():
    base = polar_joint1()
    key = cache.model_fingerprint(base)
    assert cache.model_fingerprint(dataclasses.replace(base, description="x", source="y")) == key
    assert cache.model_fingerprint(dataclasses.replace(base, parameters=dict(base.parameters, a=1.0 + 1e-15))) != key
    assert cache.model_fingerprint(dataclasses.replace(base, name="polar2")) != key

    @dataclasses.dataclass(frozen=True)
    class Extended(type(base)):  # a field added later is covered without listing it
        friction: tuple[float, ...] = (0.0, 0.0)

    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    assert cache.model_fingerprint(Extended(**fields)) != cache.model_fingerprint(Extended(**fields, friction=(0.1, 0.0)))
    import sympy as sp

    q1 = sp.Symbol("q1", real=True)
    q1_any = sp.Symbol("q1")  # same name, other assumptions: another expression
    assert (cache.model_fingerprint(dataclasses.replace(base, potential=q1))
            != cache.model_fingerprint(dataclasses.replace(base, potential=q1_any)))
