"""Build cache: unchanged models are not rebuilt; concurrent builds all succeed."""
from __future__ import annotations

import os
import subprocess
import sys

import casadi as ca
import numpy as np

from dyngen.build import CompileConfig, build_model, compile_sources
from dyngen.models import get_model


def test_second_build_is_cached(tmp_path):
    config = CompileConfig(cache_dir=tmp_path)
    first = build_model(get_model("polar"), config)
    mtime = first.library.stat().st_mtime_ns
    second = build_model(get_model("polar"), config)
    assert not first.timings.cached and second.timings.cached
    assert second.library == first.library and second.library.stat().st_mtime_ns == mtime


def test_changed_model_gets_new_library(tmp_path):
    from dyngen.model import make_model

    config = CompileConfig(cache_dir=tmp_path)
    libs = set()
    for inertia in (1.0, 2.0):
        model = make_model("one", ["x"], parameters={"I": inertia}, kinetic="I*x_dot**2/2",
                           upper=[1], lower=[-1], start=[0], target=[1])
        libs.add(build_model(model, config).library)
    assert len(libs) == 2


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
                              stderr=subprocess.PIPE, text=True) for _ in range(4)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert abs(float(out) + 9.81) < 1e-12  # free fall of the vertical axis with R = 0
    libraries = list(tmp_path.glob("*/lib*.so"))
    assert len(libraries) == 1
    assert not list(tmp_path.glob("*/.build-*"))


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
