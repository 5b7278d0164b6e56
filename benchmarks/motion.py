"""Benchmarks 2 and 3: one P-control simulation, shooting, and P0 synthesis.

The baseline is the pure-scipy reference simulator (:func:`dyngen.reference.reference_simulate`):
``solve_ivp(method="DOP853")`` with terminal events over a right-hand side lambdified from
sympy (:func:`dyngen.reference.lambdify_held_dynamics`), one ``solve_ivp`` call per segment
between events: the simulator a user writes with scipy. :func:`reference_simulator` lets
dyngen's own shooting and synthesis code run on it, so both sides use the same algorithm
and differ only in the simulator.
"""
from __future__ import annotations

import math
import statistics
import time

import numpy as np

from .common import BenchResult, Context, Headline, Table, fmt_float, fmt_sample, fmt_time
from .timing import Sample, interleaved, python_block, ratio, ratio_of_values


def reference_simulator(compiled, rtol: float, atol: float):
    """The scipy reference backend (:class:`dyngen.reference.ReferenceSimulator`) over a
    right-hand side lambdified from sympy: dyngen's shooting and synthesis run on it through
    the simulator protocol, so both sides use the same algorithm and differ only in the
    simulator. Its ``simulations`` attribute counts the simulations."""
    from dyngen.reference import ReferenceSimulator, lambdify_held_dynamics
    from dyngen.simulate import SimulateConfig

    M, N = compiled.eom.numeric()
    dynamics = lambdify_held_dynamics(M, N, compiled.eom.q, compiled.eom.u)
    return ReferenceSimulator(compiled, SimulateConfig(rtol=rtol, atol=atol), dynamics=dynamics)


def _control(problem: dict):
    from dyngen.simulate import PControl

    return PControl(tuple(problem["order"]), tuple(problem["start"]), tuple(problem["switch"]))


# ------------------------------------------------------------------------------ simulate

def run_simulate(problem: dict, ctx: Context, res: BenchResult) -> None:
    from dyngen.simulate import SimulateConfig, Simulator

    s = ctx.settings
    compiled = ctx.compiled(problem["model"])
    control = _control(problem)
    rtol, atol, tight = problem.get("rtol", 1e-10), problem.get("atol", 1e-10), problem.get("reference_tol", 1e-13)
    res.inputs.update({"model": compiled.model.name, "order (0-based)": control.order,
                       "start values": control.start_values, "switch values": control.switch_values,
                       "rtol": rtol, "atol": atol, "accuracy reference": f"scipy reference at rtol = atol = {tight:g}"})
    ref = reference_simulator(compiled, rtol, atol)
    sim = Simulator(compiled, SimulateConfig(rtol=rtol, atol=atol))
    contenders = {
        "scipy reference (solve_ivp DOP853 + events)": python_block(lambda: ref.run(control)),
        "compiled Simulator.final": python_block(lambda: sim.final(control.order, control.start_values,
                                                                   control.switch_values)),
        "compiled Simulator.run": python_block(lambda: sim.run(control)),
    }
    ctx.log(f"{res.name}: timing")
    samples = interleaved(contenders, s.repeats, s.target)
    truth = reference_simulator(compiled, tight, tight).run(control)
    tight_compiled = Simulator(compiled, SimulateConfig(rtol=tight, atol=tight)).run(control)
    results = {"scipy reference (solve_ivp DOP853 + events)": ref.run(control), "compiled Simulator.run": sim.run(control),
               "compiled Simulator.final": sim.run(control)}
    rows, data = [], {}
    for name, sample in samples.items():
        r = results[name]
        dT, dF = abs(r.T - truth.T), float(np.max(np.abs(r.final - truth.final)))
        rows.append((name, fmt_sample(sample), str(r.steps), str(r.nfev), r.status.name, f"{r.T:.10f}",
                     fmt_float(dT, 2), fmt_float(dF, 2)))
        data[name] = {"seconds": sample.as_dict(), "steps": r.steps, "nfev": r.nfev, "status": r.status.name,
                      "T": r.T, "final": r.final.tolist(), "abs_error_T": dT, "max_abs_error_F": dF}
    res.tables.append(Table(f"One P-control simulation of {compiled.model.name}, rtol = atol = {rtol:g}",
                            ("simulator", "time median (min - max)", "steps", "RHS evals", "status", "T (s)",
                             "|T - T_tight| (s)", "max|F - F_tight|"), tuple(rows)))
    agree = abs(tight_compiled.T - truth.T)
    res.data.update({"contenders": data, "tight": {"T": truth.T, "final": truth.final.tolist(), "steps": truth.steps,
                                                   "compiled_T": tight_compiled.T, "abs_diff_T": agree}})
    res.notes.append(f"Both simulators at {tight:g}: T = {truth.T:.13f} s (scipy), {tight_compiled.T:.13f} s "
                     f"(compiled), |difference| = {agree:.1e} s. Simulator.final is the shooting hot path "
                     "(no validation, no event list); Simulator.run validates and returns the events. "
                     "steps: accepted steps; RHS evals: right-hand-side evaluations.")
    ref_name = "scipy reference (solve_ivp DOP853 + events)"
    r = res.add_ratio(ratio(f"{compiled.model.name}: reference / Simulator.final", samples, ref_name,
                            "compiled Simulator.final", "one simulation, same tolerances"))
    res.add_ratio(ratio(f"{compiled.model.name}: reference / Simulator.run", samples, ref_name,
                        "compiled Simulator.run", "one simulation with validation and events"))
    if r:
        res.headlines.append(Headline(f"one P-control simulation, {compiled.model.name} (rtol {rtol:g})",
                                      fmt_time(samples["compiled Simulator.final"].median),
                                      fmt_time(samples[ref_name].median), r))


# --------------------------------------------------------------------------------- shoot

def run_shoot(problem: dict, ctx: Context, res: BenchResult) -> None:
    from dyngen.shoot import ShootConfig, shoot

    s = ctx.settings
    compiled = ctx.compiled(problem["model"])
    order, start = tuple(problem["order"]), tuple(problem["start"])
    rtol = problem.get("rtol", 1e-10)
    res.inputs.update({"model": compiled.model.name, "order (0-based)": order, "start values": start,
                       "Newton tol": problem.get("tol", 1e-10), "bisection tol": "the task's eps (eq. 9)",
                       "simulator rtol = atol": rtol})
    from dyngen.simulate import SimulateConfig

    sim_cfg = SimulateConfig(rtol=rtol, atol=rtol)
    configs = {"Newton, compiled": ShootConfig(method="newton", tol=problem.get("tol", 1e-10), simulate=sim_cfg),
               "bisection (paper), compiled": ShootConfig(method="bisection", tol=None, simulate=sim_cfg)}
    last = {}

    def solver(name, cfg, simulator=None):
        def solve():
            last[name] = shoot(compiled, order, start, config=cfg, simulator=simulator, full_result=False)
        return solve

    contenders = {name: python_block(solver(name, cfg)) for name, cfg in configs.items()}
    ref = reference_simulator(compiled, rtol, rtol)
    ref_name = "Newton, scipy reference"
    contenders[ref_name] = python_block(solver(ref_name, configs["Newton, compiled"], ref))
    ctx.log(f"{res.name}: timing")
    samples = interleaved(contenders, s.repeats, s.target, calls={ref_name: 1})
    res.repetitions = (f"{s.repeats} interleaved repeats; compiled: blocks of calibrated calls lasting at least "
                       f"{s.target * 1e3:.0f} ms; reference: one solve per repeat")
    rows, data = [], {}
    for name, sample in samples.items():
        r = last[name]
        rows.append((name, fmt_sample(sample), str(r.simulations), str(r.iterations), r.status.name,
                     f"{r.T:.8f}", fmt_float(r.max_residual, 2)))
        data[name] = {"seconds": sample.as_dict(), "simulations": r.simulations, "iterations": r.iterations,
                      "status": r.status.name, "T": r.T, "switch_values": np.asarray(r.switch_values).tolist(),
                      "max_residual": r.max_residual}
    res.tables.append(Table(f"Shooting F(q^s) = q^f on {compiled.model.name}",
                            ("method", "time median (min - max)", "simulations", "iterations", "status", "T (s)",
                             "max|F - q^f|"), tuple(rows)))
    res.data["contenders"] = data
    for name in samples:
        if last[name].status.name != "CONVERGED":
            res.notes.append(f"{name}: {last[name].status.name}: {last[name].message}")
    name = compiled.model.name
    res.add_ratio(ratio(f"{name}: bisection / Newton (time)", samples, "bisection (paper), compiled",
                        "Newton, compiled", "the paper's bisection vs Newton, both on the compiled simulator"))
    r = res.add_ratio(ratio(f"{name}: Newton on reference / Newton on compiled (time)", samples, ref_name,
                            "Newton, compiled", "same algorithm, scipy vs compiled simulator"))
    sims = [last[n].simulations for n in ("bisection (paper), compiled", "Newton, compiled")]
    res.add_ratio(ratio_of_values(f"{name}: bisection / Newton (simulations)", "bisection", "Newton",
                                  [sims[0]], [sims[1]], "simulations per solve (counts, no spread)"))
    if r:
        res.headlines.append(Headline(f"one Newton shooting solve, {name}", fmt_time(samples["Newton, compiled"].median),
                                      fmt_time(samples[ref_name].median), r))


# ---------------------------------------------------------------------------- synthesize

def _reference_synthesis(compiled, config, ref, orders) -> tuple[float, int, float]:
    """The same order-by-order search on the reference simulator: (seconds, simulations, best T)."""
    from dyngen.synthesize import optimize_order

    t0 = time.perf_counter()
    results = [optimize_order(compiled, order, config, ref) for order in orders]
    best = min((r.T for r in results if r.success), default=math.inf)
    return time.perf_counter() - t0, sum(r.simulations for r in results), best


def _seconds_per_reference_simulation(compiled, best, config, ref, solves: int) -> list[float]:
    """Seconds per simulation of ``solves`` Newton shooting solves on the reference simulator,
    at start values spread between the P0 optimum and the middle of each range."""
    from dyngen.shoot import shoot

    q0, qf = np.asarray(compiled.model.task.start), np.asarray(compiled.model.task.target)
    mid = [0.5 * (q0[k] + qf[k]) for k in best.order[:-1]]
    per = []
    for j in range(solves):
        w = j / max(solves - 1, 1)
        p = tuple((1 - w) * a + w * b for a, b in zip(best.start_values, mid))
        before = ref.simulations
        t0 = time.perf_counter()
        shoot(compiled, best.order, p, config=config.shoot, simulator=ref, full_result=False)
        per.append((time.perf_counter() - t0) / max(ref.simulations - before, 1))
    return per


def run_synthesize(problem: dict, ctx: Context, res: BenchResult) -> None:
    from dyngen.synthesize import SynthesisConfig, all_orders, synthesize

    s = ctx.settings
    compiled = ctx.compiled(problem["model"])
    config = SynthesisConfig()
    orders = config.orders or all_orders(compiled.model)
    mode = problem.get("reference", "extrapolate")
    res.inputs.update({"model": compiled.model.name, "orders": len(orders), "search": "SynthesisConfig() defaults "
                       f"(scan_points {config.scan_points}, Newton tol {config.shoot.tol:g}, rtol "
                       f"{config.shoot.simulate.rtol:g})", "reference": mode})
    out = {}

    def synth():
        out["result"] = synthesize(compiled, config=config)

    ctx.log(f"{res.name}: compiled synthesis")
    repeats = problem.get("repeats", s.repeats)
    sample = interleaved({"compiled": python_block(synth)}, repeats, 0.0, calls={"compiled": 1})["compiled"]
    res.repetitions = (f"compiled: {repeats} runs of synthesize(); reference: {problem.get('sample_solves', 3)} "
                       "Newton solves timed for the estimate" + ("" if s.quick or mode != "full"
                                                                 else ", and the whole search run once"))
    best = out["result"].best
    if best is None:
        res.status, res.reason = "unavailable", "the synthesis found no P-control"
        return
    sims = out["result"].simulations
    ref = reference_simulator(compiled, config.shoot.simulate.rtol, config.shoot.simulate.atol)
    ctx.log(f"{res.name}: reference seconds per simulation")
    per = _seconds_per_reference_simulation(compiled, best, config, ref, problem.get("sample_solves", 3))
    estimate = [p * sims for p in per]
    rows = [("compiled (dyngen)", fmt_sample(sample), str(sims), f"{best.T:.10f}", "measured"),
            ("scipy reference, estimated", f"{fmt_time(statistics.median(estimate))} ({fmt_time(min(estimate))} - "
             f"{fmt_time(max(estimate))})", str(sims), "-", f"{len(per)} Newton solves x compiled simulation count")]
    res.data.update({"compiled": {"seconds": sample.as_dict(), "simulations": sims, "T": best.T,
                                  "order": best.order, "start_values": best.start_values},
                     "reference_seconds_per_simulation": per, "reference_estimated_seconds": estimate})
    name = compiled.model.name
    full = mode == "full" and not s.quick
    if full:
        ctx.log(f"{res.name}: full reference synthesis (one run)")
        seconds, ref_sims, ref_T = _reference_synthesis(compiled, config, ref, orders)
        rows.append(("scipy reference, measured", f"{fmt_time(seconds)} (one run)", str(ref_sims),
                     f"{ref_T:.10f}", "the full search, once"))
        res.data["reference_measured"] = {"seconds": seconds, "simulations": ref_sims, "T": ref_T,
                                          "abs_diff_T": abs(ref_T - best.T)}
        res.notes.append(f"Check of the extrapolation: the estimate is {statistics.median(estimate) / seconds:.2f} x "
                         "the measured reference synthesis (below 1: the estimate favours the reference); "
                         f"|T_reference - T_compiled| = {abs(ref_T - best.T):.1e} s.")
        r = res.add_ratio(ratio_of_values(f"{name}: reference / compiled synthesis (measured)", "reference",
                                          "compiled", [seconds], sample.values,
                                          "one reference run vs the compiled repeats"))
        baseline = fmt_time(seconds)
    else:
        r, baseline = None, ""
    r_est = res.add_ratio(ratio_of_values(f"{name}: reference (estimated) / compiled synthesis", "reference (est.)",
                                          "compiled", estimate, sample.values,
                                          "seconds per reference simulation x simulations of the compiled run"))
    res.tables.append(Table(f"P0 synthesis of {name} ({len(orders)} orders): best order {best.order}, "
                            f"start values {tuple(round(v, 6) for v in best.start_values)}",
                            ("simulator", "time", "simulations", "T (s)", "how"), tuple(rows)))
    res.notes.append("Estimated reference time = (seconds per simulation of a few reference Newton solves) x "
                     "(simulations of the compiled synthesis); the search itself is dyngen's in both cases.")
    head = r or r_est
    if head:
        res.headlines.append(Headline(f"P0 synthesis, {name}{'' if r else ' (reference estimated)'}",
                                      fmt_time(sample.median), baseline if r else
                                      f"{fmt_time(statistics.median(estimate))} (estimated)", head))
