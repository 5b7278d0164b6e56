"""Benchmark 4: the CasADi/IPOPT cross-checks of the P0-control (:mod:`dyngen.crosscheck`).

The P0-control comes from :func:`dyngen.synthesize.synthesize`; its simulation (with the
trajectory sampled at 201 points) initialises the NLPs. Times are IPOPT's solve times as
reported by :mod:`dyngen.crosscheck` (CasADi's ``t_wall_total``) and the wall time of the
whole :func:`~dyngen.crosscheck.crosscheck` call.
"""
from __future__ import annotations

import statistics
import time

import numpy as np

from .common import BenchResult, Context, Headline, Table, Unavailable, fmt_float, fmt_time
from .timing import ratio_of_values


def run(problem: dict, ctx: Context, res: BenchResult) -> None:
    try:
        from dyngen.crosscheck import CrosscheckConfig, crosscheck
    except ImportError as exc:
        raise Unavailable(f"dyngen.crosscheck is not importable ({exc})") from None
    from dyngen.simulate import Simulator
    from dyngen.synthesize import synthesize

    s = ctx.settings
    compiled = ctx.compiled(problem["model"])
    options = dict(problem.get("config", {}))
    config = CrosscheckConfig(**options)
    res.inputs.update({"model": compiled.model.name, "CrosscheckConfig": options or "defaults",
                       "P-control": "the P0-control from synthesize() (compiled)"})
    t0 = time.perf_counter()
    synthesis = synthesize(compiled)
    synth_seconds = time.perf_counter() - t0
    if synthesis.best is None:
        raise Unavailable("the synthesis found no P-control")
    control = synthesis.best.shooting.control
    p0 = Simulator(compiled).run(control, sample_times=np.linspace(0.0, synthesis.best.T, 201))
    repeats = problem.get("repeats", 1 if s.quick else 3)
    walls, reports = [], []
    for _ in range(repeats):
        ctx.log(f"{res.name}: crosscheck")
        t0 = time.perf_counter()
        reports.append(crosscheck(compiled.model, compiled.functions, control, p0, config=config))
        walls.append(time.perf_counter() - t0)
    rep = reports[-1]
    rows, data = [], {}
    for key in ("fixed", "fixed_start", "free"):
        solves = [getattr(r, key) for r in reports if getattr(r, key) is not None]
        if not solves:
            continue
        times = [x.solve_time for x in solves]
        last = solves[-1]
        rows.append((key, f"{fmt_time(statistics.median(times))} ({fmt_time(min(times))} - {fmt_time(max(times))})",
                     str(last.iterations), last.status, fmt_float(last.T, 10), last.discretization or "-"))
        data[key] = {"solve_time": times, "iterations": last.iterations, "status": last.status, "T": last.T,
                     "success": last.success}
    rows.append(("whole crosscheck() call", f"{fmt_time(statistics.median(walls))} ({fmt_time(min(walls))} - "
                 f"{fmt_time(max(walls))})", "-", "-", "-", "-"))
    res.tables.append(Table(f"Cross-check NLPs of {compiled.model.name} (T_shooting = {rep.T_shooting:.10f} s)",
                            ("NLP", "solve time median (min - max)", "iterations", "status", "T (s)",
                             "discretization"), tuple(rows)))
    res.data.update({"nlps": data, "wall_seconds": walls, "synthesis_seconds": synth_seconds,
                     "T_shooting": rep.T_shooting, "rel_diff_fixed": rep.rel_diff_fixed,
                     "gap_free_percent": rep.gap_free_percent})
    res.repetitions = f"{repeats} run(s) of crosscheck(); IPOPT solve times as reported by CasADi"
    if rep.fixed_reason:
        res.notes.append(f"fixed-structure NLP: {rep.fixed_reason}")
    if rep.rel_diff_fixed is not None:
        res.notes.append(f"(T_nlp_fixed - T_shooting) / T_shooting = {rep.rel_diff_fixed:.1e}; "
                         f"free optimum {rep.gap_free_percent:.3f} % below T_P0.")
    name = compiled.model.name
    r = res.add_ratio(ratio_of_values(f"{name}: crosscheck() / P0 synthesis (wall time)", "crosscheck",
                                      "synthesis", walls, [synth_seconds],
                                      "the independent NLP check vs the shooting synthesis it checks"))
    if rep.T_nlp_fixed is not None and rep.T_shooting:
        res.add_ratio(ratio_of_values(f"{name}: T_nlp_fixed / T_shooting", "T_nlp_fixed", "T_shooting",
                                      [rep.T_nlp_fixed], [rep.T_shooting], "agreement of the two routes (1 = equal)"))
    if r:
        res.headlines.append(Headline(f"NLP cross-check vs synthesis, {name}", fmt_time(synth_seconds),
                                      fmt_time(statistics.median(walls)), r))
