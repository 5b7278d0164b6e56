"""Command line of the controller export: ``dyngen export`` and ``dyngen closedloop``.

Part of :mod:`dyngen.cli` (same conventions: joints from 1, ``--json``, one-line errors).
The control is, in this order of precedence: ``--from FILE`` (the JSON of ``optimize`` or
``shoot``), ``--order/--start/--switch``, ``--order/--start`` (switching values by shooting), or
the P0-control synthesized first.
"""
from __future__ import annotations

import json
import math
from pathlib import Path


def _cli():
    from . import cli

    return cli


def _control_from_file(path: str, compiled):
    """(order, start, switch), 0-based, from the JSON of ``optimize`` (its ``best``) or ``shoot``."""
    cli = _cli()
    try:
        doc = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise cli.CliError(f"--from {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise cli.CliError(f"--from {path}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise cli.CliError(f"--from {path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if isinstance(doc, dict) and "best" in doc:
        doc = doc["best"]
        if doc is None:
            raise cli.CliError(f"--from {path}: the optimize result has no P-control (best is null)")
    if not isinstance(doc, dict) or not all(k in doc for k in ("order", "start", "switch")):
        raise cli.CliError(f"--from {path}: expected the JSON of `optimize` or `shoot` "
                           "(keys order, start, switch)")

    def numbers(key, kind):
        value = doc[key]
        if not isinstance(value, list) or not all(isinstance(v, kind) and not isinstance(v, bool) for v in value):
            raise cli.CliError(f"--from {path}: `{key}` must be a list of numbers, got {value!r}")
        return value

    from .pcontrol import moving_joints

    order_1 = tuple(int(k) for k in numbers("order", int))
    moving_1 = sorted(k + 1 for k in moving_joints(compiled.model))
    if sorted(order_1) != moving_1:
        raise cli.CliError(f"--from {path}: `order` {list(order_1)} must be a permutation of the moving joints "
                           f"{moving_1} (numbered from 1)")
    order = tuple(k - 1 for k in order_1)
    start = tuple(float(v) for v in numbers("start", (int, float)))
    switch = tuple(float(v) for v in numbers("switch", (int, float)))
    if not all(math.isfinite(v) for v in start + switch):
        raise cli.CliError(f"--from {path}: start and switch values must be finite")
    if len(switch) != compiled.model.n:
        raise cli.CliError(f"--from {path}: `switch` has {len(switch)} values, model {compiled.model.name} "
                           f"has {compiled.model.n} joints")
    return order, start, switch


def chosen_control(args, compiled):
    """The P-control the user asked for (see the module docstring), validated."""
    from .errors import SimulationError
    from .shoot import ShootConfig, shoot
    from .simulate import PControl, validate_control
    from .synthesize import synthesize

    cli = _cli()
    if args.from_file:
        if args.order or args.start or args.switch:
            raise cli.CliError("--from: give either --from FILE or --order/--start/--switch, not both")
        control = PControl(*_control_from_file(args.from_file, compiled))
    elif args.switch is not None:
        control = PControl(*cli._control_args(args, compiled, need_switch=True))
    elif args.order or args.start:
        order, start, _ = cli._control_args(args, compiled, need_switch=False)
        res = shoot(compiled, order, start, config=ShootConfig())
        if not res.feasible:
            raise cli.CliError(f"--order/--start: no P-control found ({res.status.name.lower()}: {res.message})")
        control = res.control
    else:
        best = synthesize(compiled).best
        if best is None:
            raise cli.CliError(f"{compiled.model.name}: no P-control exists for this task; nothing to export")
        control = PControl(best.order, best.start_values, tuple(float(v) for v in best.switch_values))
    try:
        validate_control(compiled.model, control)
    except SimulationError as exc:
        raise cli.CliError(f"{'--from ' + args.from_file if args.from_file else 'control'}: {exc}") from None
    return control


def cmd_export(args) -> int:
    from .export import export_controller

    cli = _cli()
    compiled = cli.build(args.model)
    control = chosen_control(args, compiled)
    result = export_controller(compiled, control, Path(args.output))
    spec = result.spec
    if args.json:
        cli.emit_json({"model": compiled.model.name, "files": [str(p) for p in result.files],
                       "order": [k + 1 for k in spec.order], "start": list(spec.start_values),
                       "switch": list(spec.switch_values), "T_predicted": spec.T,
                       "final_predicted": list(spec.final), "kp": list(spec.kp), "kd": list(spec.kd)})
    else:
        order = ",".join(str(k + 1) for k in spec.order)
        print(f"{compiled.model.name}: P-control order ({order}), start {list(spec.start_values)}, "
              f"switch {[round(v, 6) for v in spec.switch_values]}, predicted T = {spec.T:.6f} s")
        for path in result.files:
            print(f"wrote {path}")
    return 0


def cmd_closedloop(args) -> int:
    from . import report
    from .closedloop import ClosedLoopConfig, closedloop, parse_perturbation, report_json

    cli = _cli()
    compiled = cli.build(args.model)
    config = ClosedLoopConfig(period=args.period, substeps=args.substeps)
    perturbation = parse_perturbation(args.perturb, compiled.model)
    control = chosen_control(args, compiled)
    rep = closedloop(compiled, control, config=config, perturbation=perturbation)
    figure = None
    if args.plot:
        from .simulate import Simulator

        predicted = report.sample(Simulator(compiled), control, rep.spec.T)
        figure = report.plot_closedloop(rep, predicted, compiled.model, Path(args.plot))
    if args.json:
        doc = report_json(rep, compiled.model)
        doc["figure"] = str(figure) if figure else None
        cli.emit_json(doc)
    else:
        _print(rep, compiled.model)
        if figure:
            print(f"figure: {figure}")
    ok = all(r.status.name == "DONE" for r in (rep.threshold, rep.time_scheduled))
    return 0 if ok else cli.EXIT_FAILED


def _print(rep, model) -> None:
    from .report import fmt

    pert = ", ".join(f"{k} {100 * (v - 1):+g}%" for k, v in rep.perturbation.items()) or "none (nominal plant)"
    print(f"{model.name}: closed loop at a {rep.period:g} s period ({rep.substeps} RK4 steps per period); "
          f"plant perturbation: {pert}")
    print(f"  predicted (open loop)  T = {rep.spec.T:.6f} s  F = {fmt(rep.spec.final, 6)}")
    for run in (rep.threshold, rep.time_scheduled):
        label = "threshold switching" if run.policy == "threshold" else "time-scheduled     "
        print(f"  {label}    T = {run.T:.6f} s  F = {fmt(run.final, 6)}  "
              f"dT = {run.error_T:+.2e} s  max|dF| = {run.max_error_final:.2e}  ({run.status.name.lower()})")


def _control_flags(p) -> None:
    p.add_argument("--order", help="start order, joints numbered from 1 (default: the P0-control's)")
    p.add_argument("--start", help="start values p, one per joint after the first")
    p.add_argument("--switch", help="switching values q^s, one per joint (without it: solved by shooting)")


def add_parsers(add) -> dict:
    """Register ``export`` and ``closedloop``; returns their command functions."""
    for name, text in (("export", "write the P-control as a dependency-free C controller"),
                       ("closedloop", "run the exported controller in the loop with the plant simulator")):
        p = add(name, text)
        p.add_argument("--from", dest="from_file", metavar="FILE",
                       help="the control from the JSON of `optimize` (its best) or `shoot`")
        _control_flags(p)
        if name == "export":
            p.add_argument("--output", required=True, metavar="DIR", help="directory for the C files")
        else:
            p.add_argument("--period", type=float, default=1e-3, help="control period in s (default 1e-3)")
            p.add_argument("--substeps", type=int, help="plant RK4 steps per period (default: period/2.5e-5)")
            p.add_argument("--perturb", metavar="NAME=+N%,...",
                           help="scale named model parameters of the plant only, e.g. M=+10%%")
            p.add_argument("--plot", metavar="FILE", help="the closed-loop motion over the prediction (PNG)")
    return {"export": cmd_export, "closedloop": cmd_closedloop}
