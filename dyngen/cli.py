"""Command line: ``dyngen derive|simulate|shoot|optimize|batch|table1|crosscheck|export|closedloop|bench``.

A thin layer: flags -> config dataclasses -> stage verbs -> text or ``--json``. Joints are
numbered from 1 here, as in the paper.

Every numeric flag is checked once, before any work, against its range in
:data:`dyngen.settings.SETTINGS` (``FLAG_SETTINGS`` maps flags to settings). Output files
(``--plot``, ``--csv``, ``--output``) are planned before the run (extension, not an input,
a directory where one is expected) and written after the result is printed; a write that
fails is reported in one line and never loses the result.

Exit status: 0 success; 1 the computation ran but found no valid result; 2 bad input (one
line on stderr), also when the result was printed but an output file could not be written;
``optimize`` adds 3 (time limit) and 130 (interrupted).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
from pathlib import Path

import numpy as np

from .errors import DyngenError

EXIT_BAD_INPUT = 2
EXIT_FAILED = 1
EXIT_OUTPUT = EXIT_BAD_INPUT  # the result is printed, an output file could not be written

#: Numeric flags (argparse ``dest``) -> their setting in :data:`dyngen.settings.SETTINGS`.
FLAG_SETTINGS: dict[str, str] = {
    "tol": "tol", "rtol": "rtol", "atol": "atol", "t_max": "t_max", "max_iterations": "max_iterations",
    "scan_points": "scan_points", "workers": "workers", "intervals": "intervals",
    "time_limit": "time_limit", "max_orders": "max_orders", "verify_budget": "verify_budget",
    "period": "period", "substeps": "substeps",
}
#: Flags naming input files, never to be overwritten by an output.
INPUT_FLAGS: tuple[str, ...] = ("model",)
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


class CliError(DyngenError, ValueError):
    """Bad command-line input."""


# ---------------------------------------------------------------------------------- utils

def emit_json(document: dict) -> None:
    from ._json import jsonable

    json.dump(jsonable(document), sys.stdout, indent=2)
    sys.stdout.write("\n")


def parse_floats(text: str, flag: str) -> tuple[float, ...]:
    """``"1.0,2"`` -> (1.0, 2.0); one-line error naming the flag."""
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip() != "")
    except ValueError:
        raise CliError(f"{flag}: expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise CliError(f"{flag}: expected at least one number, got {text!r}")
    if not all(math.isfinite(v) for v in values):
        raise CliError(f"{flag}: values must be finite, got {text!r}")
    return values


def parse_order(text: str, flag: str = "--order") -> tuple[int, ...]:
    """``"1,2"`` (1-based joints) -> (0, 1) (0-based)."""
    try:
        joints = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise CliError(f"{flag}: expected comma-separated joint numbers (from 1), got {text!r}") from None
    if any(j < 1 for j in joints):
        raise CliError(f"{flag}: joints are numbered from 1, got {text!r}")
    return tuple(j - 1 for j in joints)


def _flag(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def check_flags(args) -> None:
    """Check every numeric flag against its setting (one line naming the flag and the value)."""
    from .settings import check_setting

    for dest, setting in FLAG_SETTINGS.items():
        value = getattr(args, dest, None)
        if value is not None:
            check_setting(setting, value, CliError, label=_flag(dest))
    for dest in ("order", "start", "switch"):
        value = getattr(args, dest, None)
        if value is not None and not value.strip():
            raise CliError(f"{_flag(dest)}: empty value {value!r}")
    for dest in ("plot", "csv", "output"):
        if getattr(args, dest, None) == "":
            raise CliError(f"{_flag(dest)}: empty path")
    for text in getattr(args, "orders", None) or ():
        if not text.strip():
            raise CliError(f"--orders: empty order {text!r}")
    select = getattr(args, "select", None)
    if select is not None:
        import re

        try:
            re.compile(select)
        except re.error as exc:
            raise CliError(f"--select {select!r}: not a regular expression ({exc})") from None


# --------------------------------------------------------------------------------- outputs

class Outputs:
    """The output files of one command: planned before the run, written after the result.

    ``figure``/``table``/``directory`` check a flag's path before any work (extension, an
    existing directory, not an input file) and return where the file will go. ``write``
    runs a writer and records a failure instead of raising; ``finish`` reports the failures
    in one line on stderr and turns the exit status into ``EXIT_OUTPUT``.
    """

    def __init__(self, args):
        self.command = args.command
        self.inputs = []
        for dest in INPUT_FLAGS:
            value = getattr(args, dest, None)
            if value and Path(value).is_file():
                self.inputs.append(Path(value).resolve())
        self.written: list[Path] = []
        self.errors: list[str] = []

    def _not_an_input(self, flag: str, path: Path) -> Path:
        if path.resolve() in self.inputs:
            raise CliError(f"{flag} {str(path)!r} is an input file; refusing to overwrite it")
        return path

    def file(self, flag: str, value: str | None, suffixes: tuple[str, ...], default_name: str) -> Path | None:
        """The file a FILE flag writes: ``value``, or ``value/default_name`` for a directory."""
        if value is None:
            return None
        path = Path(value).expanduser()
        if path.is_dir() or value.endswith(("/", "\\")):
            path = path / default_name
        if path.suffix.lower() not in suffixes:
            raise CliError(f"{flag} {value!r}: unknown extension {path.suffix or '(none)'!r}; "
                           f"use {', '.join(suffixes)} or an existing directory")
        if path.is_dir():
            raise CliError(f"{flag} {value!r}: {str(path)!r} is a directory")
        return self._not_an_input(flag, path)

    def directory(self, flag: str, value: str | None) -> Path | None:
        """The directory a DIR flag writes into (created when written if it does not exist)."""
        if value is None:
            return None
        path = Path(value).expanduser()
        if path.exists() and not path.is_dir():
            raise CliError(f"{flag} {value!r} is a file, expected a directory")
        return path

    def write(self, flag: str, path: Path, writer) -> Path | None:
        """``writer(path)``; the path written, or None after recording the error."""
        try:
            self._not_an_input(flag, path)
            path.parent.mkdir(parents=True, exist_ok=True)
            writer(path)
        except CliError as exc:
            self.errors.append(str(exc))
            return None
        except Exception as exc:  # noqa: BLE001 - an output must never lose the printed result
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc).splitlines()[0][:200]
            self.errors.append(f"{flag} {str(path)!r}: cannot write ({reason})")
            return None
        self.written.append(path)
        return path

    def finish(self, code: int) -> int:
        if not self.errors:
            return code
        print(f"dyngen {self.command}: error: " + "; ".join(self.errors), file=sys.stderr)
        return EXIT_OUTPUT


def load(spec: str):
    from .models import resolve_model

    return resolve_model(spec)


def build(spec: str):
    return _build_model(load(spec))


def _build_model(model):
    from .build import build_model

    return build_model(model)


# -------------------------------------------------------------------------------- derive

def cmd_derive(args) -> int:
    outputs = Outputs(args)
    out_dir = outputs.directory("--output", args.output)
    compiled = build(args.model)  # a cached model: nothing is derived, M and N come as text
    model = compiled.model
    printed = compiled.printed()
    instructions = compiled.instructions
    doc = {
        "model": model.name,
        "coordinates": list(model.coordinates),
        "velocities": [str(u) for u in model.u],
        "method": compiled.method,
        "dynamics_form": compiled.dynamics_form,
        "mass_matrix": printed.mass_matrix,
        "bias": printed.bias,
        "subexpressions": [{"name": k, "expression": v} for k, v in printed.subexpressions],
        "parameters": dict(model.parameters),
        "library": str(compiled.library) if compiled.library else None,
        "fallback": compiled.fallback_reason or None,
        "operation_counts": {"casadi_instructions": instructions},
        "timings": compiled.timings.as_dict(),
    }
    if out_dir is not None:
        for fname in sorted(compiled.sources.files):
            text = compiled.sources.files[fname]
            if outputs.write("--output", out_dir / fname, lambda path, text=text: path.write_text(text)) is None:
                break  # one line for the directory, not one per file
    if args.json:
        doc["sources_written"] = [str(p) for p in outputs.written]
        emit_json(doc)
        return outputs.finish(0)
    print(f"model {doc['model']} (derived by {doc['method']}; compiled in {doc['dynamics_form']} form): "
          f"coordinates {', '.join(doc['coordinates'])}")
    if doc["parameters"]:
        print("parameters: " + ", ".join(f"{k} = {v:g}" for k, v in doc["parameters"].items()))
    print("M(q) qddot + N(q, qdot) = R")
    big = max(len(s) for row in _rows(doc["mass_matrix"]) for s in row)
    if printed.subexpressions and not args.full:
        print(f"  (M and N are large: {len(printed.subexpressions)} shared subexpressions; "
              "use --full or --json to print them)")
    elif big > 2000 and not args.full:
        print(f"  (M and N are large: longest entry {big} characters; use --full or --json to print them)")
    else:
        for name, text in printed.subexpressions:
            print(f"  {name} = {text}")
        for i, row in enumerate(_rows(doc["mass_matrix"])):
            for j, s in enumerate(row):
                if s != "0":
                    print(f"  M[{i + 1},{j + 1}] = {s}")
        for i, s in enumerate(doc["bias"]):
            print(f"  N[{i + 1}] = {s}")
    print("operation counts (CasADi instructions): "
          + ", ".join(f"{k} {v}" for k, v in instructions.items()))
    t = compiled.timings
    print(f"timings: derive {t.derive:.3f} s, functions {t.functions:.3f} s, generate {t.generate:.3f} s, "
          f"compile {t.compile:.3f} s{' (cached)' if t.cached else ''}")
    print(f"library: {doc['library'] or 'none (' + compiled.fallback_reason + ')'}")
    if outputs.written:
        print(f"sources: {len(outputs.written)} files written to {out_dir}")
    return outputs.finish(0)


def _rows(mass_matrix):
    return mass_matrix if isinstance(mass_matrix[0], list) else [[s] for s in mass_matrix]


# ------------------------------------------------------------------- simulate and shoot

def _simulate_config(args):
    from .errors import SimulationError
    from .simulate import SimulateConfig

    try:
        return SimulateConfig(rtol=args.rtol, atol=args.atol, t_max=args.t_max)
    except SimulationError as exc:
        raise CliError(str(exc).replace("`rtol`", "--rtol").replace("`atol`", "--atol")
                       .replace("`t_max`", "--t-max")) from None


def _control_args(args, compiled, need_switch: bool):
    """--order, --start (and --switch) in 1-based CLI terms -> 0-based values, checked by
    the one validator of a control (:func:`dyngen.pcontrol.validate_control`)."""
    from .pcontrol import ControlNames, PControl, moving_joints, validate_control

    model = compiled.model
    order = parse_order(args.order) if args.order is not None else moving_joints(model)
    if args.start is None:
        if len(order) > 1:
            raise CliError(f"--start: {len(order) - 1} start value(s) needed for order {args.order}")
        start = ()
    else:
        start = parse_floats(args.start, "--start")
    switch = None
    if need_switch:
        if args.switch is None:
            raise CliError("--switch: switching values q^s are required (one per joint)")
        switch = parse_floats(args.switch, "--switch")
    names = ControlNames(order="--order", start_values="--start", switch_values="--switch", base=1)
    validate_control(model, PControl(tuple(order), start, switch or ()), names=names, error=CliError,
                     check_switch=need_switch)
    return tuple(order), start, switch


def cmd_simulate(args) -> int:
    from . import report
    from .errors import SimulationError
    from .simulate import PControl, Simulator

    outputs = Outputs(args)
    model = load(args.model)
    plot = outputs.file("--plot", args.plot, FIGURE_SUFFIXES, f"{model.name}_motion.png")
    compiled = _build_model(model)
    order, start, switch = _control_args(args, compiled, need_switch=True)
    sim = Simulator(compiled, _simulate_config(args))
    control = PControl(order, start, switch)
    try:
        result = sim.run(control)
    except SimulationError as exc:
        raise CliError(str(exc).replace("`start_values", "`--start").replace("`switch_values", "`--switch")) from None

    def figures():
        if plot is not None and np.isfinite(result.T):
            outputs.write("--plot", plot, lambda path: report.plot_motion(
                report.sample(sim, control, result.T), compiled.model, path))
        return outputs.written
    _emit(args, report.simulation_json(result, compiled.model), figures,
          lambda: report.print_simulation(result, compiled.model))
    return outputs.finish(0 if result.success else EXIT_FAILED)


def _emit(args, doc: dict | None, write_outputs, print_text) -> None:
    """Print the result, then write the outputs (text), or write them and print the JSON
    document with the paths actually written (``figures``): either way the result is printed
    whatever happens to the files."""
    if args.json:
        written = write_outputs()
        doc["figures"] = [str(f) for f in written if f.suffix.lower() in FIGURE_SUFFIXES]
        emit_json(doc)
        return
    print_text()
    sys.stdout.flush()
    for path in write_outputs():
        print(f"{'figure' if path.suffix.lower() in FIGURE_SUFFIXES else 'table'}: {path}")


def cmd_shoot(args) -> int:
    from . import report
    from .shoot import ShootConfig, shoot
    from .simulate import Simulator

    outputs = Outputs(args)
    model = load(args.model)
    plot = outputs.file("--plot", args.plot, FIGURE_SUFFIXES, f"{model.name}_shoot.png")
    compiled = _build_model(model)
    order, start, _ = _control_args(args, compiled, need_switch=False)
    tol = args.tol if args.tol is not None else (None if args.method == "bisection" else 1e-10)
    config = ShootConfig(method=args.method, tol=tol, max_iterations=args.max_iterations,
                         simulate=_simulate_config(args))
    sim = Simulator(compiled, config.simulate)
    res = shoot(compiled, order, start, config=config, simulator=sim)

    def figures():
        if plot is not None and np.isfinite(res.T):
            outputs.write("--plot", plot, lambda path: report.plot_motion(
                report.sample(sim, res.control, res.T), compiled.model, path))
        return outputs.written

    def text():
        print(f"shooting ({res.method}): {res.status.name.lower()} - {res.message}")
        print(f"switch q^s = {report.fmt(res.switch_values, 6)}, residual max|F - q^f| = {res.max_residual:.2e}")
        print(f"{res.iterations} iterations, {res.simulations} simulations, {res.seconds * 1e3:.2f} ms")
        if res.simulation is not None:
            report.print_simulation(res.simulation, compiled.model)
    _emit(args, report.shooting_json(res, compiled.model), figures, text)
    ok = res.success and res.simulation is not None and res.simulation.success
    return outputs.finish(0 if ok else EXIT_FAILED)


# ---------------------------------------------------------------------- optimize, table1

def _synthesis_config(args, compiled):
    """The search settings from the flags; ``compiled`` is a CompiledModel or a model."""
    from dataclasses import fields

    from .shoot import ShootConfig
    from .synthesize import SynthesisConfig, moving_joints

    orders = None
    if getattr(args, "orders", None):
        orders = tuple(parse_order(o, "--orders") for o in args.orders)
        moving = sorted(moving_joints(getattr(compiled, "model", compiled)))
        for o, text in zip(orders, args.orders):
            if sorted(o) != moving:
                raise CliError(f"--orders {text}: must be a permutation of the moving joints "
                               f"{','.join(str(k + 1) for k in moving)} (numbered from 1)")
    _check_int(args.workers, "--workers", 1)
    extra = {}
    if getattr(args, "no_verify", False) and "verify" in {f.name for f in fields(SynthesisConfig)}:
        extra["verify"] = False
    return SynthesisConfig(orders=orders, scan_points=args.scan_points, workers=args.workers,
                           shoot=ShootConfig(tol=1e-10 if args.tol is None else args.tol,
                                             simulate=_simulate_config(args)), **extra)


def _check_int(value, flag: str, minimum: int) -> int:
    """An integer flag >= minimum (one-line error naming the flag)."""
    if value is None or isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise CliError(f"{flag}: expected an integer >= {minimum}, got {value!r}")
    return value


def _check_seconds(value, flag: str):
    """A finite number of seconds > 0, or None."""
    if value is not None and not (0 < value < math.inf):
        raise CliError(f"{flag}: expected a finite number of seconds > 0, got {value!r}")
    return value


def _campaign_config(args):
    from .campaign import CampaignConfig

    from .campaign import DEFAULT_MAX_ORDERS

    _not_an_input(args.csv, "--csv", args.model, args.resume)
    _not_an_input(args.stream, "--stream", args.model)
    max_orders = DEFAULT_MAX_ORDERS if args.max_orders is None else _check_int(args.max_orders, "--max-orders", 1)
    return CampaignConfig(max_orders=max_orders,
                          time_limit=_check_seconds(args.time_limit, "--time-limit"),
                          stream=args.stream, csv=args.csv, resume=args.resume, dask=args.dask)


def _progress_bar(args, total: int, initial: int, desc: str):
    """A tqdm bar on stderr (orders done, best T so far, ETA): shown when stderr is a
    terminal or with --progress; None otherwise. stdout is never written."""
    if not (getattr(args, "progress", False) or sys.stderr.isatty()):
        return None
    from tqdm import tqdm

    tqdm.monitor_interval = 0  # no monitor thread (worker processes are forked)
    return tqdm(total=total, initial=initial, desc=desc, unit="order", file=sys.stderr, dynamic_ncols=True,
                mininterval=0.2, smoothing=0.1)


def _progress(bar):
    """``progress(done, total, order_result)`` updating ``bar`` with the best T so far."""
    if bar is None:
        return None
    best, seen = [math.inf], [0, 0]  # best T; orders and simulations seen by this run

    def show(done, total, res):
        if res.success and res.T < best[0]:
            best[0] = res.T
        seen[0] += 1
        seen[1] += res.simulations
        bar.update(done - bar.n)
        text = f"best T = {best[0]:.4f} s" if math.isfinite(best[0]) else "no P-control yet"
        bar.set_postfix_str(f"{text}, {seen[1] / seen[0]:,.0f} simulations/order", refresh=False)
    return show


EXIT_TIME_LIMIT = 3
EXIT_INTERRUPTED = 130


def cmd_optimize(args) -> int:
    """Exit codes: 0 a P0-control over all orders; 1 none exists (infeasible or
    infeasible_static); 2 bad input; 3 time limit (best so far printed); 130 Ctrl-C (best so
    far printed)."""
    from . import report
    from .campaign import check_order_count, read_stream
    from .synthesize import synthesize

    from .build import build_model

    outputs = Outputs(args)
    model = load(args.model)
    plot_dir = outputs.directory("--plot", args.plot)
    config = _synthesis_config(args, model)
    campaign = _campaign_config(args)
    total = check_order_count(model, config, campaign.max_orders)  # refuse before building
    compiled = build_model(model)
    resumed = len(read_stream(campaign.resume, compiled, config)) if campaign.resume else 0
    bar = _progress_bar(args, total, resumed, f"{compiled.model.name}: {total} orders")
    try:
        result = synthesize(compiled, config=config, progress=_progress(bar), campaign=campaign)
    finally:
        if bar is not None:
            bar.close()

    verification = None
    if result.best is not None and result.status == "optimal" and not args.no_verify:
        verification = _verify(compiled, result.best, args)
        if verification.status.name == "SEARCH_NOT_OPTIMAL":  # the status follows the evidence
            result = dataclasses.replace(result, status="uncertified", message=verification.message)

    def figures():
        if plot_dir is not None:
            _optimize_figures(outputs, plot_dir, compiled, result)
        return outputs.written

    def text():
        _print_optimize(result, compiled.model)
        if verification is not None:
            diff = "" if verification.difference is None else f" (T_nlp - T = {verification.difference:+.1e} s)"
            print(f"verification by the fixed-structure NLP: {verification.status.name.lower()}{diff}: "
                  f"{verification.message}")
    doc = None
    if args.json:
        doc = _optimize_json(result)
        doc["verification"] = verification.to_dict() if verification is not None else None
    _emit(args, doc, figures, text)
    if result.output_error:  # the result is printed; the lost file is reported after it
        outputs.errors.append(result.output_error)
    return outputs.finish({"optimal": 0, "uncertified": 0, "time_limit": EXIT_TIME_LIMIT,
                           "interrupted": EXIT_INTERRUPTED}.get(result.status, EXIT_FAILED))


def _verify(compiled, best, args):
    """The best order checked by the fixed-structure NLP with free start values, within
    ``--verify-budget`` seconds of IPOPT wall time (inconclusive beyond it)."""
    from .crosscheck import CrosscheckConfig
    from .verify import verify_best

    budget = _check_seconds(args.verify_budget, "--verify-budget")
    return verify_best(compiled, best, config=CrosscheckConfig(ipopt_options={"max_wall_time": float(budget)}))


def _optimize_json(result) -> dict:
    from . import report

    doc = report.synthesis_json(result)
    doc.update({"status": result.status, "message": result.message, "orders_done": result.orders_done,
                "orders_total": result.orders_total})
    static = result.static
    if static is not None:
        if static.violation is not None:
            doc.update({k: v for k, v in static.violation.as_json().items() if k in ("joint", "needed", "bound")})
            doc["pose"] = static.violation.pose
        doc["static_warnings"] = [w.as_json() for w in static.path_warnings]
    return doc


def _print_optimize(result, model) -> None:
    from . import report

    if result.status == "infeasible_static":
        print(f"infeasible_static: {result.message}")
        return
    if result.static is not None:
        for w in result.static.path_warnings:
            print(f"warning: {w.message(model)} (a moving joint may pass it; the search goes on)")
    report.print_order_table(result, model)
    if result.status in ("time_limit", "interrupted"):
        print(f"{result.status}: {result.orders_done} of {result.orders_total} orders done "
              f"({result.orders_total - result.orders_done} left); {result.message}")


def cmd_batch(args) -> int:
    """Exit codes: 0 every task has a P0-control; 1 some task has none; 2 bad input."""
    from .campaign import DEFAULT_MAX_ORDERS
    from .tasks import output_kind, read_tasks, run_batch, write_records

    compiled = build(args.model)
    config = _synthesis_config(args, compiled)
    max_orders = DEFAULT_MAX_ORDERS if args.max_orders is None else _check_int(args.max_orders, "--max-orders", 1)
    tasks = read_tasks(args.tasks, compiled.model)
    if args.output:
        _not_an_input(args.output, "--output", args.tasks, args.model)
        output_kind(args.output)
        _check_writable(Path(args.output), "--output")
    bar = _progress_bar(args, len(tasks), 0, f"{compiled.model.name}: {len(tasks)} tasks")
    if bar is not None:
        bar.unit = "task"
    try:
        records = run_batch(compiled, tasks, config, max_orders=max_orders, dask=args.dask,
                            progress=None if bar is None else (lambda done, total: bar.update(done - bar.n)))
    finally:
        if bar is not None:
            bar.close()
    output_error = ""
    if args.output:
        try:
            write_records(records, args.output)
        except OSError as exc:
            output_error = f"--output {args.output}: writing failed: {exc.strerror or exc}"
    if args.json:
        emit_json({"model": compiled.model.name, "tasks": records})
    elif not args.output or output_error:
        for record in records:
            print(json.dumps(record))
    else:
        solved = sum(r["T"] is not None for r in records)
        print(f"{len(records)} tasks, {solved} with a P0-control: {args.output}")
    if output_error:
        print(f"dyngen batch: error: {output_error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0 if all(r["T"] is not None for r in records) else EXIT_FAILED


def _not_an_input(path, flag: str, *inputs) -> None:
    """Refuse an output path that is one of the command's input files."""
    if path is None:
        return
    for item in inputs:
        if item is not None and Path(item).exists() and Path(path).resolve() == Path(item).resolve():
            raise CliError(f"{flag} {path}: is an input of this command (it would be overwritten)")


def _check_writable(path: Path, flag: str) -> None:
    """Refuse, before any work, an output file that cannot be created (never an existing input)."""
    if path.is_dir():
        raise CliError(f"{flag} {path}: is a directory")
    try:
        with open(path, "a"):
            pass
    except OSError as exc:
        raise CliError(f"{flag} {path}: cannot write: {exc.strerror or exc}") from None




def _optimize_figures(outputs: Outputs, out: Path, compiled, result) -> None:
    from . import report
    from .simulate import Simulator

    name = compiled.model.name
    outputs.write("--plot", out / f"{name}_start_scan.png",
                  lambda path: report.plot_start_scan(result, compiled.model, path))
    if result.best is not None:
        b = result.best
        outputs.write("--plot", out / f"{name}_p0_motion.png", lambda path: report.plot_motion(
            report.sample(Simulator(compiled), b.shooting.control, b.T), compiled.model, path,
            title=f"{name} P0-control: T = {b.T:.4f} s"))


def cmd_table1(args) -> int:
    from . import report
    from .build import build_model
    from .models import get_model
    from .paper import PAPER_BEST_T, recompute_table1

    outputs = Outputs(args)
    csv_path = outputs.file("--csv", args.csv, (".csv",), "table1.csv")
    compiled = build_model(get_model("polar"))
    table = recompute_table1(compiled)
    opt = table.optimum.best
    if csv_path is not None and args.json:
        outputs.write("--csv", csv_path, lambda path: _table1_csv(table, path))
    if args.json:
        emit_json({
            "rows": [{"no": r.paper.no, "order": list(r.paper.order), "start": r.paper.start,
                      "paper": {"switch": r.paper.switch, "final": r.paper.final, "T": r.paper.T},
                      "ours": {"switch": r.ours.switch_values, "final": r.ours.final, "T": r.ours.T,
                               "status": r.ours.status.name.lower(), "residual": r.ours.max_residual},
                      "paper_switch_replayed": {"final": r.replay.final, "T": r.replay.T},
                      "T_rel_diff": r.T_rel_diff, "consistent": r.consistent, "note": r.note}
                     for r in table.rows],
            "optimum": report.order_json(opt) if opt else None,
            "paper_best_T": PAPER_BEST_T,
        })
        return outputs.finish(0)
    print("Table 1 of the paper (polar manipulator, eq. 10), recomputed: ours solved to |F - q^f| <= 1e-10")
    head = f"{'No':>2} {'order':>6} {'p':>6} | {'paper q^s':>14} {'paper F':>14} {'T':>6} | " \
           f"{'our q^s':>16} {'our F':>16} {'T':>7} {'dT %':>6}"
    print(head)
    print("-" * len(head))
    for r in table.rows:
        p = r.paper
        print(f"{p.no:>2} {str(p.order).replace(' ', ''):>6} {p.start:>6.3f} | {report.fmt(p.switch, 3):>14} "
              f"{report.fmt(p.final, 3):>14} {p.T:>6.3f} | {report.fmt(r.ours.switch_values, 4):>16} "
              f"{report.fmt(r.ours.final, 4):>16} {r.ours.T:>7.4f} {100 * r.T_rel_diff:>+6.2f}")
    print("notes:")
    for r in table.rows:
        replay = f"paper's q^s replayed: F = {report.fmt(r.replay.final, 3)}, T = {r.replay.T:.3f}"
        print(f"  row {r.paper.no}: {r.note}; {replay}")
    if opt:
        print(f"P0 optimum: order ({','.join(str(k + 1) for k in opt.order)}), start p = {opt.start_values[0]:.4f}, "
              f"q^s = {report.fmt(opt.switch_values)}, F = {report.fmt(opt.final, 10)}, T = {opt.T:.4f} s "
              f"(paper's best row: {PAPER_BEST_T:.3f} s)")
        print(f"  certified by: {opt.certificate}")
        print(f"  search: {table.optimum.simulations} simulations, {table.optimum.seconds * 1e3:.1f} ms")
    if csv_path is not None and outputs.write("--csv", csv_path, lambda path: _table1_csv(table, path)):
        print(f"table: {csv_path}")
    return outputs.finish(0)


def _table1_csv(table, path: Path) -> None:
    import csv

    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["no", "order", "start", "paper_qs1", "paper_qs2", "paper_F1", "paper_F2", "paper_T",
                    "qs1", "qs2", "F1", "F2", "T", "T_rel_diff"])
        for r in table.rows:
            p = r.paper
            w.writerow([p.no, " ".join(map(str, p.order)), p.start, *p.switch, *p.final, p.T,
                        *(f"{v:.12g}" for v in r.ours.switch_values), *(f"{v:.12g}" for v in r.ours.final),
                        f"{r.ours.T:.12g}", f"{r.T_rel_diff:.6g}"])


# ---------------------------------------------------------------------- crosscheck, bench

def cmd_crosscheck(args) -> int:
    from . import report
    from .crosscheck import CrosscheckConfig, crosscheck
    from .errors import CrosscheckError
    from .simulate import Simulator
    from .synthesize import synthesize

    outputs = Outputs(args)
    plot_dir = outputs.directory("--plot", args.plot)
    try:
        config = CrosscheckConfig(intervals=args.intervals)
    except CrosscheckError as exc:
        raise CliError(str(exc).replace("`intervals`", "--intervals")) from None
    compiled = build(args.model)
    model = compiled.model
    synthesis = synthesize(compiled, config=_synthesis_config(args, compiled))
    best = synthesis.best
    p0 = best.shooting.control if best else None
    p0_result = best.shooting.simulation if best else None
    rep = crosscheck(model, compiled.functions, p0, p0_result, config=config)

    def figures():
        if plot_dir is not None:
            def draw(path):
                traj = None if best is None else report.sample(Simulator(compiled), p0, best.T).trajectory
                units = [(u, f"{u}/s", f) for u, f in (report._unit(model, i) for i in range(model.n))]
                report.plot_crosscheck(rep, traj, path, units=units)
            outputs.write("--plot", plot_dir / f"{model.name}_crosscheck.png", draw)
        return outputs.written
    doc = rep.to_dict()
    doc["synthesis_seconds"] = synthesis.seconds
    _emit(args, doc, figures, lambda: _print_crosscheck(rep, synthesis))
    ok = rep.free is not None and rep.free.success and (rep.fixed is None or rep.fixed.success)
    return outputs.finish(0 if ok else EXIT_FAILED)


def _print_crosscheck(rep, synthesis) -> None:
    from .crosscheck import NlpStatus

    def line(label, res):
        if res is None:
            return f"{label:<34} -"
        T = f"{res.T:.9f} s" if res.T is not None else "no result"
        if res.status is NlpStatus.NO_MOTION:
            return f"{label:<34} {T:>16}  {res.message}"
        return (f"{label:<34} {T:>16}  IPOPT {res.status}, {res.iterations} iterations, "
                f"{res.solve_time:.3f} s")

    T_sh = f"{rep.T_shooting:.9f} s" if rep.T_shooting is not None else "-"
    print(f"{'T by shooting (P0-control)':<34} {T_sh:>16}  synthesis {synthesis.seconds * 1e3:.1f} ms")
    print(line("T by fixed-structure NLP", rep.fixed))
    if rep.fixed_start is not None:
        print(line("  same, start values fixed", rep.fixed_start))
    print(line("T of the free time-optimal NLP", rep.free))
    if rep.fixed_reason:
        print(f"fixed-structure NLP: null ({rep.fixed_reason})")
    if rep.rel_diff_fixed is not None:
        print(f"fixed NLP - shooting: {rep.rel_diff_fixed:+.2e} (relative)")
    if rep.gap_free_percent is not None:
        print(f"P0 - free optimum gap: {rep.gap_free_percent:.3f} % of T_P0")
    for c in rep.control_switches:
        d = c.to_dict()
        times = ", ".join(f"{t:.4f}" for t in d.get("switch_times", []))
        kind = "bang-bang" if d.get("bang_bang") else "not bang-bang (interior arcs)"
        print(f"  free optimum R{d.get('joint')}: {d.get('sign_changes')} sign change(s) at t = [{times}] s, {kind}")


def _bench_suite():
    """The benchmark suite: ``dyngen.benchmarks`` in an installed wheel, else the top-level
    ``benchmarks/`` folder of a source checkout (put on sys.path, so that the processes the
    suite spawns import it too)."""
    try:
        from .benchmarks import suite
    except ModuleNotFoundError as exc:
        if exc.name != f"{__package__}.benchmarks":
            raise CliError(f"the benchmark suite cannot be imported ({exc})") from None
        root = Path(__file__).resolve().parent.parent
        if not (root / "benchmarks" / "suite.py").is_file():
            raise CliError("the benchmark suite is not installed (dyngen.benchmarks is missing)") from None
        if str(root) not in sys.path:
            sys.path.insert(0, str(root))
        from benchmarks import suite
    return suite


def cmd_bench(args) -> int:
    bench_main = _bench_suite().main
    _check_writable_directory("--output", args.output)
    argv = ["--output", args.output] + (["--quick"] if args.quick else [])
    if args.select:
        argv += ["--select", args.select]
    return bench_main(argv)


def _check_writable_directory(flag: str, value: str) -> None:
    """Create ``value`` if needed and write a probe file into it, before a long run."""
    import tempfile

    path = Path(value).expanduser()
    if path.exists() and not path.is_dir():
        raise CliError(f"{flag} {value!r} is a file, expected a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise CliError(f"{flag} {value!r}: directory is not writable ({exc.strerror or exc})") from None


# --------------------------------------------------------------------------------- parser

COMMANDS = {"derive": cmd_derive, "simulate": cmd_simulate, "shoot": cmd_shoot,
            "optimize": cmd_optimize, "table1": cmd_table1,
            "crosscheck": cmd_crosscheck, "bench": cmd_bench, "batch": cmd_batch}


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block) and exit status 2."""

    def error(self, message):
        hint = ""
        if "expected one argument" in message and any(f in message for f in ("--start", "--switch", "--order")):
            hint = " (for negative values write the flag with '=', e.g. --switch=-0.6,1.1)"
        print(f"{self.prog}: error: {message}{hint}", file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="dyngen", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name: str, help_text: str, model: bool = True) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        if model:
            p.add_argument("model", help="built-in model name or path to a TOML model file")
        p.add_argument("--json", action="store_true", help="one JSON document on stdout")
        return p

    p = add("derive", "derive, generate and compile a model")
    p.add_argument("--output", metavar="DIR", help="also write the generated C sources to DIR")
    p.add_argument("--full", action="store_true", help="print M and N even when they are large")
    _extend_parser(add)
    return parser


def _campaign_flags(p) -> None:
    """optimize's flags for large searches (docs/DESIGN.md section 3)."""
    p.add_argument("--max-orders", type=int, default=None,
                   help="refuse searches with more orders than this (default 5040 = 7!)")
    p.add_argument("--time-limit", type=float, metavar="S", help="stop after S seconds with the best so far")
    p.add_argument("--stream", metavar="FILE", help="write each order as one JSON line to FILE as it ends")
    p.add_argument("--resume", metavar="FILE", help="continue the search stopped in this stream file")
    p.add_argument("--progress", action="store_true", help="show the progress bar even when stderr is not a terminal")
    p.add_argument("--dask", metavar="ADDRESS", help="run orders on a Dask scheduler (host:port) or 'local'")
    p.add_argument("--no-verify", action="store_true",
                   help="skip the check of the best order by the fixed-structure NLP (IPOPT)")
    p.add_argument("--verify-budget", type=float, default=60.0, metavar="S",
                   help="IPOPT wall-time budget of that check in s (default 60); beyond it the check is inconclusive")


def _extend_parser(add) -> None:
    """Subcommands of the later stages."""

    def integrator(p):
        p.add_argument("--rtol", type=float, default=1e-10, help="integrator relative tolerance (default 1e-10)")
        p.add_argument("--atol", type=float, default=1e-10, help="integrator absolute tolerance (default 1e-10)")
        p.add_argument("--t-max", type=float, default=100.0, help="time horizon in s (default 100)")

    p = add("simulate", "simulate one P-control motion")
    p.add_argument("--order", help="start order, joints numbered from 1, e.g. 1,2 (default: 1..n)")
    p.add_argument("--start", help="start values p, one per joint after the first, e.g. 1.011")
    p.add_argument("--switch", help="switching values q^s, one per joint, e.g. 1.151,0.326 "
                   "(negative values: --switch=-0.6,1.1)")
    p.add_argument("--plot", metavar="FILE", help="write q, qdot, R against t (PNG)")
    integrator(p)

    p = add("shoot", "solve F(q^s) = q^f (eq. 8) for the switching values")
    p.add_argument("--order", help="start order, joints numbered from 1 (default: 1..n)")
    p.add_argument("--start", help="start values p, one per joint after the first")
    p.add_argument("--method", choices=["newton", "bisection"], default="newton")
    p.add_argument("--tol", type=float, help="tolerance on |F - q^f| (newton: 1e-10; bisection: the task's eps)")
    p.add_argument("--max-iterations", type=int, default=60)
    p.add_argument("--plot", metavar="FILE", help="write the solved motion (PNG)")
    integrator(p)

    for name, text in (("optimize", "P0-control: search start orders and start values for minimum T"),
                       ("table1", "the paper's Table 1 recomputed beside its values, plus the P0 optimum")):
        p = add(name, text, model=(name == "optimize"))
        if name == "optimize":
            p.add_argument("--orders", nargs="+", metavar="ORDER", help="orders to search, e.g. 1,2 2,1")
            p.add_argument("--plot", metavar="DIR", help="write figures of the optimum and of T against p")
            p.add_argument("--workers", type=int, default=1, help="parallel processes over orders")
            p.add_argument("--scan-points", type=int, default=7, help="start values scanned per coordinate (default 7)")
            p.add_argument("--tol", type=float, help="shooting tolerance on |F - q^f| (default 1e-10)")
            _campaign_flags(p)
            integrator(p)
        p.add_argument("--csv", metavar="FILE", help="also write the table as CSV"
                       + (" (a row per order, written as it ends)" if name == "optimize" else ""))

    p = add("batch", "P0-control of every task (row) of TASKS.csv for one model")
    p.add_argument("tasks", metavar="TASKS.csv", help="columns start, target (space-separated values in "
                   "coordinate order) and optionally upper, lower")
    p.add_argument("--output", metavar="FILE", help="write the records to FILE (.csv, .jsonl or .ndjson)")
    p.add_argument("--workers", type=int, default=1, help="parallel processes over tasks")
    p.add_argument("--dask", metavar="ADDRESS", help="run on a Dask scheduler (host:port) or 'local'")
    p.add_argument("--max-orders", type=int, default=None, help="refuse tasks with more orders (default 5040)")
    p.add_argument("--progress", action="store_true", help="show the progress bar even when stderr is not a terminal")
    p.add_argument("--scan-points", type=int, default=7, help="start values scanned per coordinate (default 7)")
    p.add_argument("--tol", type=float, help="shooting tolerance on |F - q^f| (default 1e-10)")
    integrator(p)

    p = add("crosscheck", "cross-check the P0-control by direct optimization (CasADi + IPOPT)")
    p.add_argument("--orders", nargs="+", metavar="ORDER", help="orders searched by the synthesis")
    p.add_argument("--intervals", type=int, default=200, help="control intervals of the free NLP (default 200)")
    p.add_argument("--plot", metavar="DIR", help="overlay the three motions (PNG)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--scan-points", type=int, default=7, help="start values scanned per coordinate (default 7)")
    p.add_argument("--tol", type=float)
    integrator(p)

    from .cli_export import add_parsers as add_export_parsers

    COMMANDS.update(add_export_parsers(add))

    p = add("bench", "run the benchmark suite", model=False)
    p.add_argument("--quick", action="store_true", help="a short run (under a minute)")
    p.add_argument("--output", default="bench-report", metavar="DIR", help="report directory")
    p.add_argument("--select", metavar="REGEX", help="only benchmarks whose name matches")


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    try:
        check_flags(args)
        return COMMANDS[args.command](args)
    except DyngenError as exc:
        if args.debug:
            raise
        print(f"dyngen {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # e.g. piped into head
        return 0
    except KeyboardInterrupt:
        print("dyngen: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
