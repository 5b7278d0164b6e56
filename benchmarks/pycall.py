"""Benchmarks 7 and 8: forward dynamics called from Python, point by point and batched.

``pycall`` times one call of qddot = forward_dynamics(q, qdot, R) from Python:

- dyngen's fast path, ``CompiledModel.native`` (the vectorcall extension of
  :mod:`dyngen.native`), with float64 ndarray inputs and with list inputs;
- dyngen's ctypes path (the fallback, ``DYNGEN_FASTCALL=0``);
- the compiled library through CasADi's call layer (``CompiledModel.external``) and the
  CasADi Function (SX) itself, results converted with ``.full()``;
- ``pinocchio.aba(model, data, q, v, tau)`` on ndarrays, ``data`` allocated once.

``batch`` times K states (K = 1000 by default) per call and reports time per state:

- ``CompiledModel.batch("forward_dynamics")(Q, Qdot, R)``: one C call, the loop in C;
- a Python loop over the fast path, and a Python loop over ``pinocchio.aba`` that stores
  each row into a preallocated (K, n) array (what a user writes).

Both run once per robot of ``problems.toml``'s ``robots`` list. The Pinocchio model comes
from the robot's DH table (``pinocchio = "dh"``) or from a URDF file
(``pinocchio = "urdf"``: the model's own file; or a path), with the robot's ``lock`` joints
removed by ``pinocchio.buildReducedModel`` at q = 0; continuous joints get Pinocchio's
(cos q, sin q) configuration (converted before timing). ``erd:<path>`` names a file of the
example-robot-data package (``<cmeel.prefix>/share/example-robot-data/robots/<path>``).
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from . import harness
from .common import BenchResult, Context, Headline, Table, Unavailable, fmt_float, fmt_sample, fmt_time
from .timing import Sample, interleaved, python_block, ratio

FAST = "dyngen fast path (CompiledModel.native), ndarray inputs"
FAST_LIST = "dyngen fast path (CompiledModel.native), list inputs"
CTYPES = "dyngen ctypes path (DYNGEN_FASTCALL=0 fallback)"
EXTERNAL = "compiled library via CasADi's call layer (CompiledModel.external)"
CASADI_SX = "CasADi Function (SX), from Python"
PIN_PY = "Pinocchio aba, from Python"
BATCH = "dyngen batched, one C call (CompiledModel.batch)"
FAST_LOOP = "Python loop over the dyngen fast path"
PIN_LOOP = "Python loop over pinocchio.aba"
TRUST_STATES = 16


def pinocchio_for(problem: dict, compiled):
    """(pinocchio module, Model, Data) for the problem's robot; Unavailable with the reason."""
    try:
        import pinocchio as pin
    except ImportError as exc:
        raise Unavailable(f"pinocchio is not installed ({exc})") from None
    spec = problem.get("pinocchio", "dh")
    if spec == "dh":
        if compiled.model.serial_arm is None:
            raise Unavailable(f"{compiled.model.name} has no DH table (set pinocchio to a URDF file)")
        model = harness.pinocchio_model(compiled.model.serial_arm)
    else:
        urdf = harness.resolve_path(problem["model"] if spec == "urdf" else spec)
        if not urdf.endswith(".urdf"):
            raise Unavailable(f"pinocchio = {spec!r}: {urdf} is not a URDF file")
        model = pin.buildModelFromUrdf(urdf)
        lock = list(problem.get("lock", []))
        if lock:
            unknown = [j for j in lock if not model.existJointName(j)]
            if unknown:
                raise Unavailable(f"lock: no joint {unknown[0]!r} in {Path(urdf).name}")
            model = pin.buildReducedModel(model, [model.getJointId(j) for j in lock], pin.neutral(model))
    if model.nv != compiled.n:
        raise Unavailable(f"the Pinocchio model has {model.nv} velocities, {compiled.model.name} has {compiled.n}")
    return pin, model, model.createData()


def pinocchio_configuration(model, q: np.ndarray) -> np.ndarray:
    """Joint angles (..., nv) as Pinocchio configurations (..., nq): a continuous
    (unbounded revolute) joint is (cos q, sin q); other joints are copied."""
    if model.nq == model.nv:
        return q
    out = np.empty(q.shape[:-1] + (model.nq,))
    for joint in model.joints[1:]:
        iq, iv = joint.idx_q, joint.idx_v
        if joint.nq == 2 and joint.nv == 1:
            out[..., iq], out[..., iq + 1] = np.cos(q[..., iv]), np.sin(q[..., iv])
        elif joint.nq == joint.nv:
            out[..., iq:iq + joint.nq] = q[..., iv:iv + joint.nv]
        else:
            raise Unavailable(f"Pinocchio joint {joint.shortname()} has nq = {joint.nq}, nv = {joint.nv}")
    return out


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


def _describe(problem: dict, compiled) -> dict:
    return {"robot": problem.get("robot", compiled.model.name), "model": problem["model"], "dof": compiled.n,
            "pinocchio model": problem.get("pinocchio", "dh")
            + (f", locked {', '.join(problem['lock'])}" if problem.get("lock") else "")}


def run_pycall(problem: dict, ctx: Context, res: BenchResult) -> None:
    from dyngen.native import NativeFunction

    s = ctx.settings
    compiled = ctx.compiled(problem["model"])
    if compiled.library is None:
        raise Unavailable(f"no compiled library ({compiled.fallback_reason})")
    name = problem.get("robot", compiled.model.name)
    states = harness.random_states(compiled.model, TRUST_STATES)
    q, qd, R = (a[0].copy() for a in states)
    ql, qdl, Rl = q.tolist(), qd.tolist(), R.tolist()
    res.inputs.update(_describe(problem, compiled))
    res.inputs["states"] = (f"{TRUST_STATES} seeded random (q, qdot, R) inside the task box +- 0.5 and the bounds; "
                            "every contender is timed on the first")
    fast = compiled.native("forward_dynamics")
    f = compiled.functions.forward_dynamics
    ext = compiled.external("forward_dynamics")
    ctypes_fn = NativeFunction(compiled.library, f)
    fns: dict[str, Callable] = {FAST: fast, CTYPES: ctypes_fn, EXTERNAL: lambda a, b, c: ext(a, b, c).full(),
                                CASADI_SX: lambda a, b, c: f(a, b, c).full()}
    contenders = {FAST: python_block(lambda: fast(q, qd, R)), FAST_LIST: python_block(lambda: fast(ql, qdl, Rl)),
                  CTYPES: python_block(lambda: ctypes_fn(q, qd, R)),
                  EXTERNAL: python_block(lambda: ext(q, qd, R).full()),
                  CASADI_SX: python_block(lambda: f(q, qd, R).full())}
    if fast.call_path != "extension":
        res.unavailable(FAST, f"the extension is not available (call path {fast.call_path!r}); "
                        "the fast-path rows time the ctypes fallback")
    try:
        pin, pmodel, pdata = pinocchio_for(problem, compiled)
        q_pin = pinocchio_configuration(pmodel, q)
        fns[PIN_PY] = lambda a, b, c: pin.aba(pmodel, pdata, pinocchio_configuration(pmodel, np.asarray(a)), b, c)
        contenders[PIN_PY] = python_block(lambda: pin.aba(pmodel, pdata, q_pin, qd, R))
    except Unavailable as exc:
        res.unavailable(PIN_PY, str(exc))
    ctx.log(f"{res.name}: timing {len(contenders)} contenders")
    samples = interleaved(contenders, s.repeats, s.target)
    reference = [f(*x).full().ravel() for x in zip(*states)]
    rows, data = [], {}
    for label, sample in samples.items():
        fn = fns.get(label, fast)
        diff = max(_rel(np.ravel(fn(*x)), r) for x, r in zip(zip(*states), reference))
        rows.append((label, fmt_sample(sample), fmt_float(diff, 2)))
        data[label] = {"seconds_per_call": sample.as_dict(), "max_rel_diff_vs_casadi": diff}
    res.tables.append(Table(f"Forward dynamics of {name} ({compiled.n} DOF) from Python, time per call",
                            ("contender", "median (min - max)", "max rel. diff vs CasADi Function"), tuple(rows)))
    res.data["contenders"] = data
    res.data["call_path"] = fast.call_path
    res.notes.append("max rel. diff: max over the states of max|a - b| / max|b| against the CasADi Function "
                     "(SX virtual machine), an evaluation independent of the compiled code. Pinocchio's differs by "
                     "its own rounding (different algorithm and operation order).")
    pairs = [(PIN_PY, FAST, "both called from Python with ndarrays: target >= 2"),
             (PIN_PY, FAST_LIST, "Pinocchio (ndarrays) vs dyngen with Python lists"),
             (CTYPES, FAST, "the old ctypes path vs the fast path"),
             (EXTERNAL, FAST, "CasADi's call layer vs the fast path"),
             (CASADI_SX, FAST, "CasADi's virtual machine from Python vs the fast path")]
    for num, den, meaning in pairs:
        if num in samples and den in samples:
            r = res.add_ratio(ratio(f"{name}: {num} / {den}", samples, num, den, meaning))
            if r is not None and num == PIN_PY and den == FAST:
                res.headlines.append(Headline(f"forward dynamics from Python, {name}: pinocchio.aba vs "
                                              "CompiledModel.native", fmt_time(samples[FAST].median),
                                              fmt_time(samples[PIN_PY].median), r))


def run_batch(problem: dict, ctx: Context, res: BenchResult) -> None:
    s = ctx.settings
    compiled = ctx.compiled(problem["model"])
    if compiled.library is None:
        raise Unavailable(f"no compiled library ({compiled.fallback_reason})")
    name = problem.get("robot", compiled.model.name)
    K = int(problem.get("states", 1000))
    Q, Qd, R = harness.random_states(compiled.model, count=K, seed=7)
    res.inputs.update(_describe(problem, compiled))
    res.inputs["states"] = f"K = {K} seeded random (q, qdot, R) per call, arrays of shape ({K}, {compiled.n})"
    batch = compiled.batch("forward_dynamics")
    fast = compiled.native("forward_dynamics")
    out = np.empty((K, compiled.n))

    def fast_loop():
        for k in range(K):
            out[k] = fast(Q[k], Qd[k], R[k])
        return out

    results: dict[str, Callable] = {BATCH: lambda: batch(Q, Qd, R), FAST_LOOP: fast_loop}
    if batch.call_path != "extension":
        res.unavailable(BATCH, f"the extension is not available (call path {batch.call_path!r}); "
                        "the batched call loops in Python")
    try:
        pin, pmodel, pdata = pinocchio_for(problem, compiled)
        pin_out = np.empty((K, compiled.n))
        Q_pin = pinocchio_configuration(pmodel, Q)  # converted before timing

        def pin_loop():
            for k in range(K):
                pin_out[k] = pin.aba(pmodel, pdata, Q_pin[k], Qd[k], R[k])
            return pin_out

        results[PIN_LOOP] = pin_loop
    except Unavailable as exc:
        res.unavailable(PIN_LOOP, str(exc))
    contenders = {label: python_block(fn) for label, fn in results.items()}
    ctx.log(f"{res.name}: timing {len(contenders)} contenders, {K} states per call")
    samples = {label: Sample(tuple(v / K for v in sample.values), sample.calls)  # per state
               for label, sample in interleaved(contenders, s.repeats, s.target).items()}
    f = compiled.functions.forward_dynamics
    check = range(0, K, max(1, K // TRUST_STATES))
    reference = np.array([f(Q[k], Qd[k], R[k]).full().ravel() for k in check])
    rows, data = [], {}
    for label, sample in samples.items():
        diff = _rel(np.asarray(results[label]())[list(check)], reference)
        rows.append((label, fmt_sample(sample), fmt_time(sample.median * K), fmt_float(diff, 2)))
        data[label] = {"seconds_per_state": sample.as_dict(), "max_rel_diff_vs_casadi": diff}
    res.tables.append(Table(f"Forward dynamics of {name} ({compiled.n} DOF) at K = {K} states, time per state",
                            ("contender", "median per state (min - max)", "per call of K", "max rel. diff vs CasADi"),
                            tuple(rows)))
    res.data["contenders"] = data
    res.data["call_path"] = batch.call_path
    res.notes.append(f"max rel. diff: at {len(check)} of the K states, max|a - b| / max|b| against the CasADi "
                     "Function. The loops store each result into a preallocated (K, n) array.")
    for num, den, meaning in ((PIN_LOOP, BATCH, "per state: target >= 10"),
                              (FAST_LOOP, BATCH, "Python loop over the fast path vs one batched call")):
        if num in samples and den in samples:
            r = res.add_ratio(ratio(f"{name}: {num} / {den}", samples, num, den, meaning))
            if r is not None and num == PIN_LOOP:
                res.headlines.append(Headline(f"batched forward dynamics, {name}, K = {K}: Python loop over "
                                              "pinocchio.aba vs CompiledModel.batch, per state",
                                              fmt_time(samples[BATCH].median), fmt_time(samples[PIN_LOOP].median), r))

