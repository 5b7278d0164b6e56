"""Build cache: keyed by the model's content, loaded without any derivation; concurrent
builds all succeed; no compiler means CasADi's in-process evaluation."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from dyngen.build import CompileConfig, build_model
from dyngen.errors import ModelError
from dyngen.model import ActuatorBounds, PositionLimits, Task, load_model, make_model
from dyngen.models import get_model

ROOT = Path(__file__).resolve().parent.parent


def test_second_build_is_cached(tmp_path):
    config = CompileConfig(cache_dir=tmp_path)
    first = build_model(get_model("polar"), config)
    mtime = first.library.stat().st_mtime_ns
    second = build_model(get_model("polar"), config)
    assert not first.timings.cached and second.timings.cached
    assert second.library == first.library and second.library.stat().st_mtime_ns == mtime


def test_changed_model_gets_new_library(tmp_path):
    config = CompileConfig(cache_dir=tmp_path)
    libs = set()
    for inertia in (1.0, 2.0):
        model = make_model("one", ["x"], parameters={"I": inertia}, kinetic="I*x_dot**2/2",
                           upper=[1], lower=[-1], start=[0], target=[1])
        libs.add(build_model(model, config).library)
    assert len(libs) == 2


def test_task_bounds_limits_do_not_enter_the_key(tmp_path):
    config = CompileConfig(cache_dir=tmp_path)
    model = get_model("cylindrical")
    first = build_model(model, config)
    variants = [
        dataclasses.replace(model, task=Task(start=(0.5, 0.1, 0.2), target=(1.0, 0.9, 0.4), tolerance=(0.1,) * 3)),
        dataclasses.replace(model, bounds=ActuatorBounds(upper=(10.0, 20.0, 30.0), lower=(-5.0, -6.0, -7.0))),
        dataclasses.replace(model, limits=PositionLimits(lower=(-4.0, -1.0, -1.0), upper=(4.0, 2.0, 2.0))),
        dataclasses.replace(model, description="another text", source="elsewhere.toml"),
    ]
    for variant in variants:
        again = build_model(variant, config)
        assert again.timings.cached and again.library == first.library
    heavier = dataclasses.replace(model, parameters=dict(model.parameters, M=101.0))
    assert build_model(heavier, config).library != first.library


MODEL_FILE = """
[model]
name = "slider"
coordinates = ["x"]

[parameters]
m = 2.0

[energy]
kinetic = "m*x_dot**2/2"

[actuators]
upper = [{upper}]
lower = [-{upper}]

[task]
start = [0.0]
target = [{target}]
tolerance = [0.01]
"""


def test_task_only_change_of_a_model_file_reuses_the_library(tmp_path):
    config = CompileConfig(cache_dir=tmp_path / "cache")
    path = tmp_path / "slider.toml"
    libraries = []
    for upper, target in ((4.0, 1.0), (4.0, 2.5), (9.0, 2.5)):
        path.write_text(MODEL_FILE.format(upper=upper, target=target))
        libraries.append(build_model(load_model(path), config).library)
    assert libraries[0] == libraries[1] == libraries[2]
    path.write_text(MODEL_FILE.format(upper=4.0, target=1.0).replace("m = 2.0", "m = 3.0"))
    assert build_model(load_model(path), config).library != libraries[0]


WARM = """
import sys
class Forbid:  # derivation and code generation must not even be imported
    names = ("dyngen.derive", "dyngen.codegen", "dyngen.featherstone", "dyngen.serial", "dyngen.functions")
    def find_spec(self, name, path=None, target=None):
        if name in self.names:
            raise ImportError(f"{name} imported for a cached model")
sys.meta_path.insert(0, Forbid())
from dyngen.build import CompileConfig, build_model
from dyngen.models import get_model
from dyngen.simulate import PControl, simulate
compiled = build_model(get_model("polar"), CompileConfig(cache_dir=sys.argv[1]))
assert compiled.timings.cached
r = simulate(compiled, PControl((0, 1), (1.0,), (1.0, 0.5)))
print(r.status.name, repr(r.T))
assert "casadi" not in sys.modules
del sys.meta_path[0]
f = compiled.functions.held_dynamics  # deserialized lazily from the cache entry
print(type(f).__name__, f.name(), float(f([0.3, 0.2], [0.1, 0.4], [600, 500], [1, 1])[0][0]))
print("eom" in compiled._lazy)
"""


def test_cached_model_loads_without_derivation(tmp_path):
    config = CompileConfig(cache_dir=tmp_path)
    cold = build_model(get_model("polar"), config)
    from dyngen.simulate import PControl, simulate

    expected = simulate(cold, PControl((0, 1), (1.0,), (1.0, 0.5))).T
    qdd = float(cold.functions.held_dynamics([0.3, 0.2], [0.1, 0.4], [600, 500], [1, 1])[0][0])
    proc = subprocess.run([sys.executable, "-c", WARM, str(tmp_path)], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    first, second, derived = proc.stdout.splitlines()
    status, T = first.split()
    assert status == "SUCCESS" and float(T) == expected
    kind, name, value = second.split()
    assert kind == "Function" and name == "polar_held_dynamics" and float(value) == qdd
    assert derived == "False"


def test_cached_functions_and_sources_equal_fresh_ones(tmp_path):
    config = CompileConfig(cache_dir=tmp_path)
    cold = build_model(get_model("planar2r"), config)
    warm = build_model(get_model("planar2r"), config)
    assert warm.timings.cached and "functions" not in warm._lazy and "eom" not in warm._lazy
    assert warm.method == cold.eom.method and warm.dynamics_form == cold.functions.form
    assert warm.instructions == cold.instructions
    rng = np.random.default_rng(1)
    for attr in ("mass_matrix", "bias", "forward_dynamics", "held_dynamics", "energy"):
        f, g = getattr(cold.functions, attr), getattr(warm.functions, attr)
        args = [rng.uniform(-1, 1, f.size_in(i)) for i in range(f.n_in())]
        for a, b in zip(f(*args) if f.n_out() > 1 else [f(*args)], g(*args) if g.n_out() > 1 else [g(*args)]):
            np.testing.assert_array_equal(np.array(a), np.array(b))
    assert warm.sources.files == cold.sources.files


def test_cached_model_still_checks_the_mass_matrix_at_the_new_start(tmp_path):
    config = CompileConfig(cache_dir=tmp_path)
    # M = (x - 1)^2: positive at x = 0, singular at x = 1
    model = make_model("degenerate", ["x"], kinetic="(x - 1)**2*x_dot**2/2", upper=[1], lower=[-1],
                       start=[0], target=[0.5])
    assert not build_model(model, config).timings.cached
    singular = dataclasses.replace(model, task=Task(start=(1.0,), target=(2.0,), tolerance=(0.01,)))
    with pytest.raises(ModelError, match="not positive definite"):
        build_model(singular, config)
    with pytest.raises(ModelError, match="not positive definite"):
        build_model(singular, CompileConfig(cache_dir=tmp_path / "fresh"))  # the same message cold


def test_derive_prints_the_same_equations_from_the_cache(tmp_path, capsys, monkeypatch):
    from dyngen.cli import main

    monkeypatch.setenv("DYNGEN_CACHE_DIR", str(tmp_path))
    docs = []
    for _ in range(3):  # cold; warm without printed text; warm with the stored text
        assert main(["derive", "planar2r", "--json"]) == 0
        doc = json.loads(capsys.readouterr().out)
        doc.pop("timings")
        docs.append(doc)
    assert docs[0] == docs[1] == docs[2]
    entry = next(tmp_path.glob("planar2r-*/entry.json"))
    assert json.loads(entry.read_text())["equations"]["mass_matrix"] == docs[0]["mass_matrix"]


SCRIPT = """
import sys, numpy as np
from dyngen.build import CompileConfig, build_model
from dyngen.models import get_model
c = build_model(get_model("cylindrical"), CompileConfig(cache_dir=sys.argv[1]))
f = c.external("forward_dynamics")
print(float(f([0, 0, 0], [0, 0, 0], [0, 0, 0])[2]))
"""


def test_concurrent_builds_all_succeed(tmp_path):
    procs = [subprocess.Popen([sys.executable, "-c", SCRIPT, str(tmp_path)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=ROOT) for _ in range(4)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert abs(float(out) + 9.81) < 1e-12  # free fall of the vertical axis with R = 0
    libraries = list(tmp_path.glob("*/lib*.so"))
    assert len(libraries) == 1
    assert not list(tmp_path.glob(".build-*")) and not list(tmp_path.glob("*/.build-*"))


def test_missing_compiler_falls_back_to_casadi(tmp_path):
    import warnings

    config = CompileConfig(compiler="no-such-cc-xyz", cache_dir=tmp_path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        compiled = build_model(get_model("polar"), config)
    assert compiled.library is None
    assert "no C compiler" in compiled.fallback_reason
    assert any("falling back" in str(w.message) for w in caught)
    qdd = np.array(compiled.external("forward_dynamics")([0, 0], [0, 0], [600, 0])).ravel()
    np.testing.assert_allclose(qdd, [600 / 293, 0], rtol=1e-14)
    assert not any(tmp_path.iterdir())


def test_import_dyngen_loads_no_heavy_dependency():
    code = textwrap.dedent("""
        import sys, dyngen
        heavy = [m for m in ("casadi", "scipy", "jinja2", "sympy", "matplotlib") if m in sys.modules]
        assert not heavy, heavy
        assert dyngen.build_model.__module__ == "dyngen.build" and dyngen.PControl.__name__ == "PControl"
        assert "get_model" in dir(dyngen)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr
