"""Shared fixtures: an isolated build cache, compiled built-in models, a seeded rng,
``--update-golden`` to rewrite the checked-in generated code, and skips for the markers
``compiler`` (no C compiler) and ``ipopt`` (no IPOPT plugin in CasADi), with the reason."""
from __future__ import annotations

import os
import subprocess

import numpy as np
import pytest


def pytest_addoption(parser):
    parser.addoption("--update-golden", action="store_true",
                     help="rewrite generated/<model>/ from the current code generator")


def _missing_peers() -> dict[str, str]:
    """marker -> reason to skip, for the optional peers that are missing here."""
    from dyngen.build import find_compiler

    missing = {}
    if find_compiler() is None:
        missing["compiler"] = "needs a C compiler (none found: install gcc or clang, or set CC)"
    try:
        import casadi

        has_ipopt = casadi.has_nlpsol("ipopt")
    except Exception:  # noqa: BLE001 - a broken plugin counts as missing
        has_ipopt = False
    if not has_ipopt:
        missing["ipopt"] = "needs CasADi's IPOPT plugin (casadi.has_nlpsol('ipopt') is False)"
    return missing


def pytest_collection_modifyitems(config, items):
    missing = _missing_peers()
    for item in items:
        for marker, reason in missing.items():
            if marker in item.keywords:
                item.add_marker(pytest.mark.skip(reason=reason))


@pytest.fixture(scope="session", autouse=True)
def isolated_cache(tmp_path_factory):
    """Every test session builds into its own cache directory."""
    path = tmp_path_factory.mktemp("dyngen-cache")
    old = os.environ.get("DYNGEN_CACHE_DIR")
    os.environ["DYNGEN_CACHE_DIR"] = str(path)
    yield path
    if old is None:
        os.environ.pop("DYNGEN_CACHE_DIR", None)
    else:
        os.environ["DYNGEN_CACHE_DIR"] = old


_COMPILED: dict = {}


@pytest.fixture(scope="session")
def compiled_models(isolated_cache):
    """name -> CompiledModel, built once per session."""
    from dyngen.build import build_model
    from dyngen.models import get_model

    def get(name: str):
        if name not in _COMPILED:
            _COMPILED[name] = build_model(get_model(name))
        return _COMPILED[name]

    return get


@pytest.fixture
def rng():
    return np.random.default_rng(42)


@pytest.fixture
def cli(capsys):
    """Run ``dyngen ARGS`` in this process -> (exit code, stdout, stderr)."""
    from dyngen.cli import main

    def run(*args):
        capsys.readouterr()
        code = main([str(a) for a in args])
        out = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, out.out, out.err)
    return run
