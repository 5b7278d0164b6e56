"""Benchmark 5: cost against degrees of freedom.

For each model (the planar N-link family and the PUMA 560) in a fresh build cache:
derive + CasADi functions + generate + compile time (:attr:`CompiledModel.timings`), the
CasADi instruction count of the generated forward dynamics (``n_instructions()``) and the
compiled call time in the tight C loop (``c/loop.c``). The builds run one after another
in a child process, so a size that takes too long is stopped at its timeout; larger sizes
are then skipped, and so is a size whose build time, extrapolated from the two previous
sizes by a power law, exceeds the timeout.
"""
from __future__ import annotations

import math
import multiprocessing as mp
import queue
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import BenchResult, Context, Table, fmt_float, fmt_time

STAGES = ("derive", "functions", "generate", "compile")
CHILD_SLACK = 30.0  # s on top of the build timeout: child start-up, harness build, call timing


def measure_one(name: str, repeats: int, target: float, workdir: str) -> dict:
    """Build ``name`` from scratch and time its compiled forward dynamics (child process)."""
    from dyngen.build import CompileConfig, build_model
    from dyngen.models import get_model

    from . import harness
    from .timing import interleaved

    with tempfile.TemporaryDirectory(prefix="dyngen-scaling-") as cache:
        t0 = time.perf_counter()
        compiled = build_model(get_model(name), CompileConfig(cache_dir=Path(cache)))
        total = time.perf_counter() - t0
        out = {"name": name, "dof": compiled.model.n, "build_seconds": total,
               "stages": {k: getattr(compiled.timings, k) for k in STAGES},
               "instructions": int(compiled.functions.forward_dynamics.n_instructions()),
               "method": compiled.eom.method}
        try:
            loop = harness.casadi_loop(compiled, "forward_dynamics", Path(workdir), harness.random_states(compiled.model))
            sample = interleaved({"loop": loop.block}, repeats, target)["loop"]
            out["seconds_per_call"] = sample.as_dict()
        except harness.HarnessUnavailable as exc:
            out["call_unavailable"] = str(exc)
    return out


def _child(names: list[str], repeats: int, target: float, workdir: str, results: mp.Queue) -> None:
    for name in names:
        try:
            results.put(measure_one(name, repeats, target, workdir))
        except Exception as exc:  # noqa: BLE001 - reported per size by the parent
            results.put({"name": name, "error": f"{type(exc).__name__}: {exc}"})


def _wait(results: mp.Queue, proc, timeout: float) -> dict | None:
    """The child's next result, or None at the timeout or when the child has died."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            return results.get(timeout=1.0)
        except queue.Empty:
            if not proc.is_alive():
                try:
                    return results.get(timeout=1.0)
                except queue.Empty:
                    return None
    return None


def _predicted(done: list[dict], dof: int) -> float | None:
    """Build time at ``dof`` from a power law through the last two planar builds."""
    pts = [(d["dof"], d["build_seconds"]) for d in done if "build_seconds" in d and d["name"].startswith("planar")]
    if len(pts) < 2:
        return None
    (n1, t1), (n2, t2) = pts[-2], pts[-1]
    if n2 <= n1 or t1 <= 0 or t2 <= 0:
        return None
    p = math.log(t2 / t1) / math.log(n2 / n1)
    return t2 * (dof / n2) ** max(p, 1.0)


def _names(problem: dict, quick: bool) -> list[str]:
    sizes = problem.get("quick_sizes" if quick else "sizes", [2, 3, 4])
    small = [f"{problem.get('family', 'planar')}{n}" for n in sizes if n <= 7]
    large = [f"{problem.get('family', 'planar')}{n}" for n in sizes if n > 7]
    return small + list(problem.get("models", [])) + large


def run(problem: dict, ctx: Context, res: BenchResult) -> None:
    s = ctx.settings
    names = _names(problem, s.quick)
    timeout = float(problem.get("quick_timeout" if s.quick else "timeout", 60.0))
    res.inputs.update({"models": names, "timeout per build": f"{timeout:g} s", "cache": "fresh per model"})
    res.repetitions = f"build: once per model; call time: {s.describe()}"
    results: mp.Queue = mp.get_context("spawn").Queue()
    proc = mp.get_context("spawn").Process(target=_child, args=(names, s.repeats, s.target, str(s.workdir), results),
                                           daemon=True)
    done: list[dict] = []
    skip_reason = ""
    proc.start()
    try:
        for name in names:
            if skip_reason:
                done.append({"name": name, "skipped": skip_reason})
                continue
            dof = _dof(name)
            guess = _predicted(done, dof) if name.startswith("planar") else None
            if guess is not None and guess > timeout:
                skip_reason = f"predicted build time {guess:.0f} s > timeout {timeout:g} s"
                done.append({"name": name, "skipped": skip_reason})
                continue
            ctx.log(f"{res.name}: {name}")
            item = _wait(results, proc, timeout + CHILD_SLACK)
            if item is None:
                skip_reason = (f"{name} did not finish within {timeout:g} s" if proc.is_alive()
                               else f"the build process died (exit code {proc.exitcode})")
                item = {"name": name, "error": skip_reason}
            done.append(item)
    finally:
        if proc.is_alive():
            proc.terminate()
        proc.join(5.0)
    _report(res, done)


def _dof(name: str) -> int:
    digits = "".join(ch for ch in name if ch.isdigit())
    return 6 if name == "puma560" else int(digits or 0)


def _report(res: BenchResult, done: list[dict]) -> None:
    rows = []
    for d in done:
        if "build_seconds" in d:
            st = d["stages"]
            call = d.get("seconds_per_call")
            rows.append((d["name"], str(d["dof"]), fmt_time(d["build_seconds"]), fmt_time(st["derive"]),
                         fmt_time(st["functions"] + st["generate"]), fmt_time(st["compile"]), str(d["instructions"]),
                         f"{fmt_time(call['median'])} ({fmt_time(call['min'])} - {fmt_time(call['max'])})"
                         if call else d.get("call_unavailable", "-")))
        else:
            why = d.get("error") or d.get("skipped") or "no result"
            rows.append((d["name"], str(_dof(d["name"])), "-", "-", "-", "-", "-", why))
            res.unavailable(d["name"], why)
    res.tables.append(Table("Cost against degrees of freedom (fresh build cache)",
                            ("model", "DOF", "build total", "derive", "functions + generate", "compile",
                             "instructions (forward dynamics)", "C loop time per call"), tuple(rows)))
    res.data["models"] = done
    planar = [d for d in done if "build_seconds" in d and d["name"].startswith("planar")]
    fits = {}
    for key, get in (("instructions", lambda d: d["instructions"]), ("build_seconds", lambda d: d["build_seconds"]),
                     ("seconds_per_call", lambda d: d.get("seconds_per_call", {}).get("median"))):
        pts = [(d["dof"], get(d)) for d in planar if get(d)]
        if len(pts) >= 3:
            x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
            fits[key] = float(np.polyfit(x, y, 1)[0])
    res.data["power_law_exponents"] = fits
    if fits:
        res.notes.append("Least-squares power-law exponents over the planar family (cost ~ N^p): "
                         + ", ".join(f"{k} p = {fmt_float(v, 3)}" for k, v in fits.items()) + ".")
    if all("build_seconds" not in d for d in done):
        res.status, res.reason = "unavailable", "no model built"
