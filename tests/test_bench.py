"""Smoke test of the benchmark suite: ``dyngen bench --quick`` writes its report.

Nothing here is about speed: the run must produce report.md, report.json and the PNG
figures the JSON names, and every ratio it reports must be finite and positive.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory, isolated_cache):
    out = tmp_path_factory.mktemp("bench-report")
    env = dict(os.environ, DYNGEN_CACHE_DIR=str(isolated_cache), MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    proc = subprocess.run([sys.executable, "-m", "dyngen", "bench", "--quick", "--output", str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, json.loads((out / "report.json").read_text())


@pytest.mark.slow
@pytest.mark.compiler
def test_quick_run_writes_markdown_json_and_figures(quick_report):
    out, doc = quick_report
    md = (out / "report.md").read_text()
    assert md.startswith("# dyngen benchmark report")
    assert "## Headline" in md
    assert doc["mode"] == "quick"
    assert doc["machine"]["cores"] == os.cpu_count()
    names = [b["name"] for b in doc["benchmarks"]]
    assert len(names) == len(set(names)) and names, names
    figures = [f for b in doc["benchmarks"] for f in b["figures"]]
    assert figures, "no figure was written"
    for f in figures:
        path = out / f
        assert path.suffix == ".png" and path.stat().st_size > 1000, f
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f


@pytest.mark.slow
@pytest.mark.compiler
def test_every_ratio_is_finite_and_positive(quick_report):
    _, doc = quick_report
    ratios = [(b["name"], r) for b in doc["benchmarks"] for r in b["ratios"]] + \
             [("headline", r) for r in doc["headline"]]
    assert ratios, "the quick run reported no ratio"
    for bench, r in ratios:
        for key in ("median", "min", "max"):
            value = r[key]
            assert value is not None and math.isfinite(value) and value > 0, f"{bench}: {r['name']}: {key} = {value}"
        assert r["min"] <= r["median"] <= r["max"], f"{bench}: {r['name']}"


@pytest.mark.slow
@pytest.mark.compiler
def test_every_benchmark_states_inputs_and_repetitions(quick_report):
    _, doc = quick_report
    for b in doc["benchmarks"]:
        assert b["status"] in ("ok", "partial", "unavailable"), b["name"]
        assert b["measures"] and b["repetitions"], b["name"]
        if b["status"] == "unavailable":
            assert b["reason"], f"{b['name']} is unavailable without a reason"
        else:
            assert b["inputs"], b["name"]


def test_select_and_problem_suite():
    """The problem suite parses, every kind is known, and --select filters by regex."""
    sys.path.insert(0, str(ROOT))
    try:
        from benchmarks.suite import load_problems, main, select
    finally:
        sys.path.remove(str(ROOT))
    problems = load_problems()
    assert {p["kind"] for p in problems} >= {"rhs", "simulate", "shoot", "synthesize", "crosscheck", "scaling"}
    assert [p["name"] for p in select(problems, "^shoot-")] == ["shoot-polar-row7", "shoot-cylindrical"]
    assert main(["--select", "no-such-benchmark"]) == 2
