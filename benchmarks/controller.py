"""The exported P-control: one controller step in C, and the closed loop against the prediction.

The step is timed inside C (a loop of ``<model>_pcontrol_step`` calls at the predicted state at
T/2, holding forces included), once per repeat; the goal is under 100 ns for polar and under
1 us for a 6-joint arm. The closed loop runs the exported controller against the plant at the
problem's control period, nominal and with each perturbation, with threshold and with
time-scheduled switching.
"""
from __future__ import annotations

from .common import BenchResult, Context, Table, fmt_float, fmt_sample
from .timing import Sample


def _control(problem: dict, compiled):
    from dyngen.shoot import shoot

    solved = shoot(compiled, tuple(problem["order"]), tuple(problem["start"]))
    if not solved.feasible:
        raise RuntimeError(f"shooting {problem['name']} failed: {solved.message}")
    return solved.control


def run(problem: dict, ctx: Context, res: BenchResult) -> None:
    from dyngen.closedloop import ClosedLoopConfig, closedloop, parse_perturbation, step_time_ns

    s = ctx.settings
    compiled = ctx.compiled(problem["model"])
    control = _control(problem, compiled)
    reps = int(problem.get("reps", 200_000 if not s.quick else 20_000))
    res.inputs.update({"model": compiled.model.name, "dof": compiled.model.n, "order": problem["order"],
                       "start": problem["start"], "calls per repeat": reps})
    values = tuple(step_time_ns(compiled, control, reps=reps) * 1e-9 for _ in range(s.repeats))
    sample = Sample(values, reps)
    goal = float(problem.get("goal_ns", 1000.0))
    res.tables.append(Table("controller step (C loop, holding force included)",
                            ("model", "time per step", "goal"),
                            ((compiled.model.name, fmt_sample(sample), f"{goal:g} ns"),)))
    res.data["step_seconds"] = sample.as_dict()
    rows, data = [], {}
    period = float(problem.get("period", 1e-3))
    for text in [""] + list(problem.get("perturb", [])):
        rep = closedloop(compiled, control, config=ClosedLoopConfig(period=period),
                         perturbation=parse_perturbation(text, compiled.model))
        for run_ in (rep.threshold, rep.time_scheduled):
            rows.append((text or "nominal", run_.policy, fmt_float(run_.error_T, 2),
                         fmt_float(run_.max_error_final, 2), run_.status.name.lower()))
            data[f"{text or 'nominal'}/{run_.policy}"] = {"error_T": run_.error_T,
                                                          "max_error_final": run_.max_error_final}
    res.tables.append(Table(f"closed loop at a {period:g} s period against the open-loop prediction",
                            ("plant", "switching", "T - T_pred [s]", "max|F - F_pred|", "status"), tuple(rows)))
    res.data["closedloop"] = data
