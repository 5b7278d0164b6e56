"""Build times of a model, as a user meets them: cold and warm, each in a fresh process.

- **cold**: an empty cache directory; ``build_model`` derives, generates C, compiles and
  publishes the cache entry (median of ``cold_repeats`` fresh caches);
- **warm**: the same cache; ``build_model`` finds the entry by the model's content key and
  loads it without deriving (median of ``warm_repeats`` fresh processes).

Each process reports the seconds inside ``build_model`` (after imports and model loading)
and its whole wall time from start to exit, which adds Python's imports. Runs once per robot
of ``problems.toml``'s ``robots`` list.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from .common import BenchResult, Context, Table, fmt_time
from .harness import resolve_path

_CHILD = """
import json, sys, time
t0 = time.perf_counter()
from dyngen.build import build_model
from dyngen.models import resolve_model
model = resolve_model(sys.argv[1])
t1 = time.perf_counter()
compiled = build_model(model)
t2 = time.perf_counter()
print(json.dumps({"build": t2 - t1, "load": t1 - t0, "n": compiled.n}))
"""


def _one(spec: str, cache: str) -> tuple[float, float]:
    env = dict(os.environ, DYNGEN_CACHE_DIR=cache)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _CHILD, spec], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"building {spec} failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])["build"], wall


def run(problem: dict, ctx: Context, res: BenchResult) -> None:
    spec = resolve_path(problem["model"])
    if problem.get("lock"):  # a URDF with locked joints: the TOML model a user would write
        from pathlib import Path

        toml = Path(ctx.settings.workdir) / f"{problem['name']}.toml"
        toml.write_text(f'[model]\nname = "{problem["name"].replace("-", "_")}"\n[urdf]\nfile = "{spec}"\n'
                        f"lock = {json.dumps(list(problem['lock']))}\n")
        spec = str(toml)
    quick = ctx.settings.quick
    cold_n = int(problem.get("cold_repeats", 1 if quick else 3))
    warm_n = int(problem.get("warm_repeats", 3 if quick else 5))
    res.inputs.update({"model": problem["model"], "cold processes": cold_n, "warm processes": warm_n})
    cold, warm = [], []
    for _ in range(cold_n):
        with tempfile.TemporaryDirectory(prefix="dyngen-build-bench-", dir=ctx.settings.workdir) as cache:
            cold.append(_one(spec, cache))
            if not warm:
                warm = [_one(spec, cache) for _ in range(warm_n)]
    rows = []
    for label, values in (("cold (empty cache)", cold), ("warm (cached library)", warm)):
        build = statistics.median(v[0] for v in values)
        wall = statistics.median(v[1] for v in values)
        rows.append((label, fmt_time(build), f"{fmt_time(min(v[0] for v in values))} - "
                     f"{fmt_time(max(v[0] for v in values))}", fmt_time(wall)))
        res.data[label.split()[0]] = {"build_model_seconds": [v[0] for v in values],
                                      "process_seconds": [v[1] for v in values]}
    share = statistics.median(v[0] for v in warm) / statistics.median(v[0] for v in cold)
    res.tables.append(Table("build_model in a fresh process", ("build", "build_model (median)", "min - max",
                                                               "whole process (median)"), tuple(rows)))
    res.notes.append(f"warm build_model is {100 * share:.2f} % of the cold one")
