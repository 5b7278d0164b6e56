"""Benchmark 1: one evaluation of the forward dynamics qddot = M(q)^-1 (R - N(q, qdot)).

Contenders, all on the same state and checked against each other:

- ``sympy.lambdify`` of M and N (numpy or math module, with or without ``cse``), solved
  with ``numpy.linalg.solve``: what a user writes first;
- the model's CasADi Function (SX) called from Python;
- the compiled library called from Python (``CompiledModel.external``, CasADi's call layer,
  and ``CompiledModel.native``, dyngen's fast path);
- the compiled function in a tight C loop (``c/loop.c``): the floor;
- for serial arms: Pinocchio's ``aba`` from Python, and in a tight C++ loop built with the
  same compiler flags (``c/aba_loop.cpp``).
"""
from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from . import harness
from .common import BenchResult, Context, Headline, Table, Unavailable, fmt_float, fmt_sample, fmt_time
from .timing import interleaved, python_block, ratio

C_LOOP = "compiled, tight C loop"
FROM_PYTHON = "compiled library, from Python"
NATIVE = "compiled library, dyngen fast path (CompiledModel.native)"
CASADI_SX = "CasADi Function (SX), from Python"
PIN_PY = "Pinocchio aba, from Python"
PIN_CPP = "Pinocchio aba, tight C++ loop"
LAMBDIFY = {  # variant -> (module, cse)
    "numpy": ("numpy", False),
    "numpy-cse": ("numpy", True),
    "math": ("math", False),
    "math-cse": ("math", True),
}


def lambdify_forward_dynamics(eom, module: str, cse: bool) -> Callable:
    """qddot(q, qdot, R) from sympy M and N with ``lambdify``, solved with numpy."""
    import sympy as sp

    M, N = eom.numeric()
    if module == "math":  # the math printer knows no matrices: lambdify nested lists
        M, N = M.tolist(), list(N)
    fM = sp.lambdify([*eom.q], M, module, cse=cse)
    fN = sp.lambdify([*eom.q, *eom.u], N, module, cse=cse)

    def forward_dynamics(q, qdot, R):
        return np.linalg.solve(np.asarray(fM(*q), dtype=float), R - np.asarray(fN(*q, *qdot), dtype=float).ravel())

    return forward_dynamics


def _max_rel_diff(fn: Callable, ref: Callable, states) -> float:
    worst = 0.0
    for q, qd, R in zip(*states):
        a, b = np.asarray(fn(q, qd, R), float).ravel(), np.asarray(ref(q, qd, R), float).ravel()
        worst = max(worst, float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)))
    return worst


def run(problem: dict, ctx: Context, res: BenchResult) -> None:
    s = ctx.settings
    compiled = ctx.compiled(problem["model"])
    model = compiled.model
    states = harness.random_states(model)
    x = tuple(a[0] for a in states)
    res.inputs.update({"model": model.name, "dof": model.n, "states": f"{harness.STATES} seeded random "
                       "(q, qdot, R) inside the task box +- 0.5 and the bounds; Python contenders time the first, "
                       "the loops cycle through all"})
    ext = compiled.external("forward_dynamics")
    reference = lambda q, qd, R: ext(q, qd, R).full().ravel()  # noqa: E731
    python: dict[str, tuple[Callable, float]] = {}  # name -> (fn(q, qd, R), setup seconds)
    for variant in problem.get("lambdify", ["numpy", "numpy-cse"]):
        module, cse = LAMBDIFY[variant]
        t0 = time.perf_counter()
        python[f"sympy lambdify ({variant}) + numpy.linalg.solve"] = (
            lambdify_forward_dynamics(compiled.eom, module, cse), time.perf_counter() - t0)
    f = compiled.functions.forward_dynamics
    python[CASADI_SX] = (lambda q, qd, R: f(q, qd, R).full(), compiled.timings.functions)
    python[FROM_PYTHON] = (reference, compiled.timings.compile)
    python[NATIVE] = (compiled.native("forward_dynamics"), 0.0)
    native: dict[str, Any] = {}
    try:
        native[C_LOOP] = harness.casadi_loop(compiled, "forward_dynamics", s.workdir, states)
    except harness.HarnessUnavailable as exc:
        res.unavailable(C_LOOP, str(exc))
    if problem.get("pinocchio"):
        _add_pinocchio(problem, ctx, res, model, states, python, native)
    contenders = {name: python_block(lambda fn=fn: fn(*x)) for name, (fn, _) in python.items()}
    contenders.update({name: loop.block for name, loop in native.items()})
    ctx.log(f"{res.name}: timing {len(contenders)} contenders")
    samples = interleaved(contenders, s.repeats, s.target)
    rows, data = [], {}
    for name, sample in samples.items():
        if name in python:
            diff, setup = _max_rel_diff(python[name][0], reference, states), python[name][1]
        else:
            first = native[name].run(1).first
            diff, setup = float(np.max(np.abs(first - reference(*x))) / np.max(np.abs(reference(*x)))), None
        rows.append((name, fmt_sample(sample), fmt_float(diff, 2), fmt_time(setup) if setup is not None else "-"))
        data[name] = {"seconds_per_call": sample.as_dict(), "max_rel_diff_vs_compiled": diff, "setup_seconds": setup}
    res.tables.append(Table(f"Forward dynamics of {model.name} ({model.n} DOF), time per call",
                            ("contender", "median (min - max)", "max rel. diff vs compiled", "setup"), tuple(rows)))
    res.data["contenders"] = data
    res.notes.append("setup: time to build the callable (lambdify; CasADi Function construction; C compile of "
                     "the library). max rel. diff: max over the states of max|a - b| / max|b| against the "
                     "compiled library (for the loops: at the first state, as printed by the harness).")
    for name, loop in native.items():
        flags = [f for f, prev in zip(loop.flags, ("",) + loop.flags) if f != "-I" and prev != "-I"]
        res.notes.append(f"{name}: built with {loop.compiler} {' '.join(flags)}")
    if FROM_PYTHON in samples and C_LOOP in samples:
        res.notes.append(f"From Python one call into the compiled library costs {fmt_time(samples[FROM_PYTHON].median)}"
                         f" against {fmt_time(samples[C_LOOP].median)} in C: CasADi's Python call overhead dominates, "
                         "which is why dyngen's simulator makes one call into C per simulation.")
    _ratios(res, samples, model.name)


def _add_pinocchio(problem, ctx, res, model, states, python, native) -> None:
    from .pycall import pinocchio_configuration, pinocchio_for

    spec = dict(problem)
    if spec.get("pinocchio") is True:
        spec["pinocchio"] = "dh"
    try:
        import pinocchio  # noqa: F401 - imported before the setup time starts
    except ImportError:
        pass
    t0 = time.perf_counter()
    try:
        pin, pmodel, pdata = pinocchio_for(spec, ctx.compiled(problem["model"]))
    except Unavailable as exc:
        res.unavailable("Pinocchio", str(exc))
        return
    python[PIN_PY] = (lambda q, qd, R: pin.aba(pmodel, pdata, pinocchio_configuration(pmodel, np.asarray(q)), qd, R),
                      time.perf_counter() - t0)
    try:
        ctx.log(f"{res.name}: building the Pinocchio C++ harness (cached after the first build)")
        native[PIN_CPP] = harness.aba_loop(pmodel, ctx.settings.workdir, states, build=not ctx.settings.quick)
    except harness.HarnessUnavailable as exc:
        res.unavailable(PIN_CPP, str(exc))


def _ratios(res: BenchResult, samples, model_name: str) -> None:
    lambdas = sorted((n for n in samples if n.startswith("sympy")), key=lambda n: samples[n].median)
    pairs = []
    if C_LOOP in samples:
        if len(lambdas) > 1:
            pairs.append((lambdas[-1], C_LOOP, "slowest lambdify variant vs the compiled floor"))
        if lambdas:
            pairs.append((lambdas[0], C_LOOP, "fastest lambdify variant vs the compiled floor"))
        pairs.append((FROM_PYTHON, C_LOOP, "cost of one Python call into the library"))
        pairs.append((CASADI_SX, C_LOOP, "CasADi's virtual machine from Python vs compiled"))
        if PIN_CPP in samples:
            pairs.append((PIN_CPP, C_LOOP, "Pinocchio aba vs dyngen, both compiled, same flags"))
    if lambdas:
        pairs.append((lambdas[0], FROM_PYTHON, "staying in Python: fastest lambdify vs the library"))
        if NATIVE in samples:
            pairs.append((lambdas[0], NATIVE, "staying in Python: fastest lambdify vs dyngen's fast path"))
    if NATIVE in samples:
        pairs.append((FROM_PYTHON, NATIVE, "CasADi's call layer vs dyngen's fast path, both from Python"))
    if PIN_PY in samples:
        pairs.append((PIN_PY, FROM_PYTHON, "both called from Python"))
        if NATIVE in samples:
            pairs.append((PIN_PY, NATIVE, "both called from Python (dyngen fast path)"))
    for num, den, meaning in pairs:
        r = res.add_ratio(ratio(f"{model_name}: {num} / {den}", samples, num, den, meaning))
        if r is None:
            continue
        if den == C_LOOP and num in (lambdas[0] if lambdas else None, PIN_CPP):
            res.headlines.append(Headline(f"forward dynamics, {model_name}: {num} vs C loop",
                                          fmt_time(samples[den].median), fmt_time(samples[num].median), r))
