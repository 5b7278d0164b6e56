"""The benchmark suite: speed and trust of dyngen against plain baselines, in one run.

``main(argv)`` is the entry point of ``python -m benchmarks`` and ``dyngen bench``::

    python -m benchmarks [--quick] [--output DIR] [--select REGEX]

It runs the problems of ``problems.toml`` (those whose name matches REGEX), then writes
``report.md``, ``report.json`` and PNG figures into DIR (default ``bench-report/``).
A benchmark that cannot run here (a model that does not build, a missing optional
library) is reported as unavailable with the reason; the suite itself does not fail.
"""
from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
import tomllib
import traceback
from pathlib import Path
from typing import Callable, NamedTuple

from . import build, controller, motion, nlp, pycall, rhs, scaling
from .common import BenchResult, Context, Settings, Unavailable
from .report import render
from .timing import machine, versions

PROBLEMS = Path(__file__).resolve().with_name("problems.toml")


class Kind(NamedTuple):
    title: str
    measures: str
    run: Callable[[dict, Context, BenchResult], None]


KINDS: dict[str, Kind] = {
    "rhs": Kind("right-hand side (forward dynamics) per call",
                "Time of one evaluation of qddot = M(q)^-1 (R - N(q, qdot)) by each contender, and each "
                "contender's difference from the compiled library.", rhs.run),
    "simulate": Kind("one P-control simulation",
                     "Wall time, accepted steps and right-hand-side evaluations of one P-control simulation "
                     "(events located, all joints to rest), and the error of T and F against a much "
                     "tighter reference run.", motion.run_simulate),
    "shoot": Kind("shooting F(q^s) = q^f",
                  "Time and simulations of one shooting solve (eq. 8): the paper's bisection and Newton on "
                  "the compiled simulator, and Newton on the scipy reference simulator.", motion.run_shoot),
    "synthesize": Kind("P0 synthesis",
                       "Time and simulations of the whole P0 search (all orders, start values) on the "
                       "compiled simulator, against the same search on the scipy reference simulator.",
                       motion.run_synthesize),
    "crosscheck": Kind("CasADi/IPOPT cross-check",
                       "IPOPT solve times and iterations of the fixed-structure and free time-optimal NLPs "
                       "that cross-check the P0-control, and whether their T agrees.", nlp.run),
    "pycall": Kind("forward dynamics from Python, per call",
                   "Time of one call of forward_dynamics(q, qdot, R) from Python: dyngen's fast path "
                   "(CompiledModel.native), its ctypes fallback, CasADi's call layer and virtual machine, and "
                   "pinocchio.aba; each contender's difference from the CasADi Function.", pycall.run_pycall),
    "batch": Kind("batched forward dynamics, per state",
                  "Time per state of forward dynamics at K states: one batched C call (CompiledModel.batch) "
                  "against Python loops over the fast path and over pinocchio.aba.", pycall.run_batch),
    "build": Kind("build times, cold and warm",
                  "Seconds inside build_model in a fresh process: cold (empty cache: derive, generate, compile) "
                  "and warm (the cached library found by the model's content key), and the whole process "
                  "time with Python's imports.", build.run),
    "controller": Kind("exported P-control",
                       "Time of one step of the exported C controller (holding force included), timed in C, "
                       "and the closed loop with the plant against the open-loop prediction, with threshold "
                       "and with time-scheduled switching.", controller.run),
    "scaling": Kind("scaling with degrees of freedom",
                    "Derive + generate + compile time, CasADi instruction count of the forward dynamics and "
                    "compiled call time (C loop) against the number of joints.", scaling.run),
}


def load_problems(path: Path = PROBLEMS, quick: bool = False) -> list[dict]:
    """The problem suite, with the ``quick`` overrides applied in quick mode."""
    with open(path, "rb") as f:
        document = tomllib.load(f)
    out = []
    for p in expand_robots(document["problem"], document.get("robots", []), path.name):
        p = dict(p)
        overrides = p.pop("quick", {})
        if quick:
            p.update(overrides)
        if p.get("kind") not in KINDS:
            raise ValueError(f"{path.name}: problem {p.get('name')!r} has unknown kind {p.get('kind')!r} "
                             f"(choose from {', '.join(KINDS)})")
        out.append(p)
    return out


def expand_robots(problems: list[dict], robots: list[dict], source: str) -> list[dict]:
    """Each problem with ``each = "robot"`` becomes one problem per robot (except those in
    its ``skip`` list), named ``<name>-<robot>``, with the robot's keys (``model``,
    ``pinocchio``, ``lock``, ...)."""
    out = []
    for p in problems:
        if p.get("each") is None:
            out.append(p)
            continue
        if p["each"] != "robot":
            raise ValueError(f"{source}: problem {p.get('name')!r}: each = {p['each']!r} (only \"robot\")")
        for robot in robots:
            if "name" not in robot or "model" not in robot:
                raise ValueError(f"{source}: robots: every robot needs a name and a model, got {robot!r}")
            if robot["name"] in p.get("skip", ()):
                continue
            q = {k: v for k, v in p.items() if k not in ("each", "skip")}
            q.update({k: v for k, v in robot.items() if k != "name"})
            q["name"], q["robot"] = f"{p['name']}-{robot['name']}", robot["name"]
            out.append(q)
    return out


def select(problems: list[dict], pattern: str | None) -> list[dict]:
    """Problems whose name matches ``pattern`` (``re.search``); all for None."""
    if not pattern:
        return problems
    rx = re.compile(pattern)
    return [p for p in problems if rx.search(p["name"])]


def run_problem(problem: dict, ctx: Context) -> BenchResult:
    """Run one benchmark; an exception makes it unavailable with the reason."""
    kind = KINDS[problem["kind"]]
    res = BenchResult(name=problem["name"], kind=problem["kind"], title=kind.title, measures=kind.measures,
                      inputs={}, repetitions=ctx.settings.describe())
    ctx.log(f"{res.name}: start")
    t0 = time.perf_counter()
    try:
        kind.run(problem, ctx, res)
    except Unavailable as exc:
        res.status, res.reason = "unavailable", str(exc)
    except Exception as exc:  # noqa: BLE001 - one broken benchmark must not stop the suite
        res.status, res.reason = "unavailable", f"{type(exc).__name__}: {exc}"
        res.data["traceback"] = traceback.format_exc(limit=6)
    res.seconds = time.perf_counter() - t0
    ctx.log(f"{res.name}: {res.status} in {res.seconds:.1f} s" + (f" ({res.reason})" if res.reason else ""))
    return res


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a short run (under a minute): fewer repeats and sizes")
    p.add_argument("--output", default="bench-report", metavar="DIR", help="report directory (default bench-report)")
    p.add_argument("--select", metavar="REGEX", help="only benchmarks whose name matches REGEX")
    p.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the suite; 0 on success, 2 for bad arguments."""
    args = make_parser().parse_args(argv)
    try:
        problems = select(load_problems(quick=args.quick), args.select)
    except (re.error, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.list:
        for p in problems:
            print(f"{p['name']:28s} {p['kind']}")
        return 0
    if not problems:
        print(f"error: no benchmark matches --select {args.select!r} (try --list)", file=sys.stderr)
        return 2
    output = Path(args.output)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="dyngen-bench-") as tmp:
        settings = Settings.make(args.quick, output, Path(tmp))
        ctx = Context(settings)
        results = [run_problem(p, ctx) for p in problems]
        meta = {"mode": "quick" if args.quick else "full", "settings": settings.describe(),
                "machine": machine(), "versions": versions(), "selected": args.select,
                "started": time.strftime("%Y-%m-%d %H:%M:%S"), "duration_seconds": time.perf_counter() - t0}
        files = render(output, meta, results)
    print(f"wrote {', '.join(str(f) for f in files)}")
    return 0
