"""The Python call paths of the compiled functions (dyngen.native): extension and ctypes.

Every function of every built-in model, called pointwise and batched, is compared with the
evaluation of the CasADi Function it was generated from (CasADi's own virtual machine, an
independent evaluation of the same expression graph).
"""
from __future__ import annotations

import dataclasses
import pickle
import warnings

import numpy as np
import pytest

from dyngen import native
from helpers import BUILTIN_MODELS, random_states

pytestmark = pytest.mark.compiler
RTOL = 1e-14
STATES = 12


def _inputs(compiled, rng, count):
    """name -> (count, n) array of seeded values for every input name the functions use."""
    q, qd, R = random_states(compiled.model, count, rng)
    n = compiled.n
    return {"q": q, "qdot": qd, "R": R, "qddot": rng.uniform(-3.0, 3.0, size=(count, n)),
            "moving": rng.choice([-1.0, 0.0, 1.0], size=(count, n))}


def _functions(compiled):
    return [f.name()[len(compiled.model.name) + 1:] for f in compiled.functions.all()]


def _reference(f, args):
    out = f(*args)
    out = out if isinstance(out, tuple) else (out,)
    return [np.array(o.full()) for o in out]


def _agree(ours, ref, what):
    ours = ours if isinstance(ours, tuple) else (ours,)
    assert len(ours) == len(ref), what
    for j, (a, b) in enumerate(zip(ours, ref)):
        assert isinstance(a, np.ndarray) and a.dtype == np.float64, what
        b = b.reshape(a.shape)
        scale = max(float(np.max(np.abs(b))), 1e-300)
        assert float(np.max(np.abs(a - b))) <= RTOL * scale, f"{what}, output {j}: {a} vs {b}"


@pytest.fixture
def fastcall_on(monkeypatch):
    monkeypatch.delenv(native.ENV_SWITCH, raising=False)


@pytest.fixture
def fastcall_off(monkeypatch):
    monkeypatch.setenv(native.ENV_SWITCH, "0")


def _check_model(compiled, rng, path):
    values = _inputs(compiled, rng, STATES)
    for name in _functions(compiled):
        f = getattr(compiled.functions, name)
        fast, batch = compiled.native(name), compiled.batch(name)
        assert fast.call_path == path and batch.call_path == path
        names = [f.name_in(i) for i in range(f.n_in())]
        for k in range(STATES):
            args = [values[v][k] for v in names]
            _agree(fast(*args), _reference(f, args), f"{compiled.model.name} {name} at state {k}")
        out = batch(*[values[v] for v in names])
        out = out if isinstance(out, tuple) else (out,)
        for k in range(STATES):
            ref = _reference(f, [values[v][k] for v in names])
            _agree(tuple(o[k] for o in out), ref, f"{compiled.model.name} batched {name} at state {k}")


@pytest.mark.parametrize("model", BUILTIN_MODELS)
def test_extension_agrees_with_casadi(model, compiled_models, rng, fastcall_on):
    _check_model(compiled_models(model), rng, "extension")


@pytest.mark.parametrize("model", ["polar", "puma560"])
def test_ctypes_fallback_agrees_with_casadi(model, compiled_models, rng, fastcall_off):
    _check_model(compiled_models(model), rng, "ctypes")


@pytest.mark.parametrize("path", ["extension", "ctypes"])
def test_input_kinds_give_the_same_result(path, compiled_models, monkeypatch):
    monkeypatch.setenv(native.ENV_SWITCH, "1" if path == "extension" else "0")
    compiled = compiled_models("puma560")
    fd = compiled.native("forward_dynamics")
    assert fd.call_path == path
    q = np.linspace(-1.0, 1.0, 6)
    qd = np.linspace(0.5, -0.5, 6)
    R = np.array([10, -20, 5, 1, -1, 0.5])
    ref = fd(q, qd, R)
    wide = np.zeros((6, 2))
    wide[:, 1] = q
    variants = [(list(q), tuple(qd), list(R)), (q.reshape(6, 1), qd.reshape(1, 6), R),
                (wide[:, 1], qd[::-1][::-1], R.tolist()), (q, qd, [10, -20, 5, 1, -1, 0.5])]
    for args in variants:
        np.testing.assert_array_equal(fd(*args), ref)
    assert not np.shares_memory(fd(q, qd, R), q)
    a, b = fd(q, qd, R), fd(q, qd, R)
    assert a is not b
    a[:] = 0.0
    np.testing.assert_array_equal(fd(q, qd, R), b)
    M = compiled.native("mass_matrix")(q)
    assert M.shape == (6, 6) and M.flags.c_contiguous
    np.testing.assert_array_equal(M, compiled.functions.mass_matrix(q).full())


@pytest.mark.parametrize("path", ["extension", "ctypes"])
def test_bad_inputs_give_one_line_errors(path, compiled_models, monkeypatch):
    monkeypatch.setenv(native.ENV_SWITCH, "1" if path == "extension" else "0")
    compiled = compiled_models("puma560")
    fd, batch = compiled.native("forward_dynamics"), compiled.batch("forward_dynamics")
    assert fd.call_path == path and batch.call_path == path
    q, z = np.zeros(6), [0.0] * 6
    cases = [
        (fd, (q, q), TypeError, "takes 3 inputs (q, qdot, R), got 2"),
        (fd, (q, q, q, q), TypeError, "got 4"),
        (fd, (np.zeros(5), q, q), ValueError, "input q must have 6 values"),
        (fd, (q, [0.0] * 7, q), ValueError, "input qdot must have 6 values"),
        (fd, (q, q, np.zeros((2, 3))), ValueError, "got shape (2, 3)"),
        (fd, (q, q, [0, 0, np.nan, 0, 0, 0]), ValueError, "input R[2] is nan"),
        (fd, (np.array([0, 0, 0, 0, np.inf, 0]), q, q), ValueError, "input q[4] is inf"),
        (fd, (q, z, ["a"] * 6), (TypeError, ValueError), "input R"),
        (fd, (q, z, "abcdef"), (TypeError, ValueError), "input R"),
        (fd, (q.astype(complex), z, q), TypeError, "input q"),
        (fd, (q.astype(np.longdouble), z, q), TypeError, "input q"),
        (batch, (np.zeros((4, 5)), q, q), ValueError, "input q must have shape (K, 6) or (6,)"),
        (batch, (np.zeros((4, 6)), np.zeros((3, 6)), q), ValueError, "input qdot has 3 states"),
        (batch, (q, q, q), ValueError, "at least one input of shape (K, n)"),
        (batch, (np.zeros((4, 6)), q), TypeError, "takes 3 inputs"),
        (batch, (np.zeros((4, 6)), q, np.full((4, 6), -np.inf)), ValueError, "input R[0, 0] is -inf"),
    ]
    bad = np.zeros((4, 6))
    bad[3, 5] = np.nan
    cases.append((batch, (q, bad, q), ValueError, "input qdot[3, 5] is nan"))
    for fn, args, exc, text in cases:
        with pytest.raises(exc) as info:
            fn(*args)
        message = str(info.value)
        assert text in message, message
        assert "\n" not in message and "puma560_forward_dynamics" in message, message


def test_batch_shares_one_dimensional_inputs(compiled_models, rng, fastcall_on):
    compiled = compiled_models("puma560")
    values = _inputs(compiled, rng, 30)
    R = values["R"][0]
    out = compiled.batch("forward_dynamics")(values["q"], values["qdot"], R)
    assert out.shape == (30, 6)
    fd = compiled.functions.forward_dynamics
    for k in range(30):
        _agree(out[k], _reference(fd, [values["q"][k], values["qdot"][k], R]), f"state {k}")
    M = compiled.batch("mass_matrix")(values["q"])
    assert M.shape == (30, 6, 6)
    np.testing.assert_array_equal(M[7], compiled.functions.mass_matrix(values["q"][7]).full())
    empty = compiled.batch("forward_dynamics")(np.zeros((0, 6)), values["qdot"][0], R)
    assert empty.shape == (0, 6)


def test_functions_pickle_by_library_path(compiled_models, fastcall_on):
    compiled = compiled_models("polar")
    for fn in (compiled.native("forward_dynamics"), compiled.batch("held_dynamics")):
        clone = pickle.loads(pickle.dumps(fn))
        assert clone is not fn and clone.call_path == fn.call_path == "extension"
        args = ([0.1, 0.2], [0.3, -0.4], [100.0, -50.0]) + (([1.0, 0.0],) if fn.batched else ())
        if fn.batched:
            args = tuple(np.array([a, a]) for a in args)
        ours, theirs = fn(*args), clone(*args)
        for a, b in zip(ours if isinstance(ours, tuple) else (ours,), theirs if isinstance(theirs, tuple) else (theirs,)):
            np.testing.assert_array_equal(a, b)


def test_unbuildable_extension_warns_once_and_falls_back(compiled_models, monkeypatch, fastcall_on):
    compiled = compiled_models("polar")

    def fail():
        raise RuntimeError("no Python headers (test)")

    monkeypatch.setattr(native, "_build_extension", fail)
    native._extension_module.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="fast call path is unavailable .no Python headers"):
            fd = compiled.native("forward_dynamics")
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            batch = compiled.batch("forward_dynamics")
        assert fd.call_path == "ctypes" and batch.call_path == "ctypes"
        ref = _reference(compiled.functions.forward_dynamics, ([0.3, 0.1], [0.0, 1.0], [10.0, 5.0]))
        _agree(fd([0.3, 0.1], [0.0, 1.0], [10.0, 5.0]), ref, "fallback")
        _agree(batch([[0.3, 0.1]], [0.0, 1.0], [10.0, 5.0])[0], ref, "fallback batched")
    finally:
        native._extension_module.cache_clear()


def test_without_library_batch_loops_over_casadi(compiled_models):
    compiled = dataclasses.replace(compiled_models("polar"), library=None)
    q = np.array([[0.1, 0.2], [0.5, -0.1]])
    out = compiled.batch("mass_matrix")(q)
    assert out.shape == (2, 2, 2) and compiled.batch("mass_matrix").call_path == "casadi"
    for k in range(2):
        _agree(out[k], _reference(compiled.functions.mass_matrix, [q[k]]), f"state {k}")


def test_extension_is_cached_by_python_and_source(isolated_cache, fastcall_on):
    path = native._build_extension()
    assert path.parent.parent == isolated_cache and path.parent.name.startswith("fastcall-")
    assert native._build_extension() == path


def test_batched_calls_from_threads_agree(compiled_models, rng, fastcall_on):
    """Batched calls of K >= 64 states release the GIL: concurrent calls must not interfere."""
    from concurrent.futures import ThreadPoolExecutor

    compiled = compiled_models("puma560")
    batch = compiled.batch("held_dynamics")
    values = [_inputs(compiled, rng, 300) for _ in range(4)]
    args = [(v["q"], v["qdot"], v["R"], v["moving"]) for v in values]
    expected = [batch(*a) for a in args]
    with ThreadPoolExecutor(max_workers=4) as pool:
        results = list(pool.map(lambda i: batch(*args[i % 4]), range(40)))
    for i, res in enumerate(results):
        for a, b in zip(res, expected[i % 4]):
            np.testing.assert_array_equal(a, b)
