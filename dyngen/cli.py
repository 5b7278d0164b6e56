"""Command line: ``dyngen derive|simulate|shoot|optimize|table1|crosscheck|bench``.

A thin layer: flags -> config dataclasses -> stage verbs -> text or ``--json``. Joints are
numbered from 1 here, as in the paper. Bad input gives one line on stderr and exit 2.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path

import numpy as np

from .errors import DyngenError

EXIT_BAD_INPUT = 2
EXIT_FAILED = 1


class CliError(DyngenError, ValueError):
    """Bad command-line input."""


# ---------------------------------------------------------------------------------- utils

def _jsonable(obj):
    """Convert numpy types and non-finite floats (-> null) for JSON output."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def emit_json(document: dict) -> None:
    json.dump(_jsonable(document), sys.stdout, indent=2)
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
    return tuple(j - 1 for j in joints)


def load(spec: str):
    from .models import resolve_model

    return resolve_model(spec)


def build(spec: str):
    from .build import build_model

    return build_model(load(spec))


# -------------------------------------------------------------------------------- derive

def cmd_derive(args) -> int:
    from .derive import expression_strings

    compiled = build(args.model)
    eom = compiled.eom
    if args.output:
        compiled.sources.write(Path(args.output))
    instructions = {f.name().removeprefix(eom.model.name + "_"): int(f.n_instructions())
                    for f in compiled.functions.all()}
    doc = {
        "model": eom.model.name,
        "coordinates": list(eom.model.coordinates),
        "velocities": [str(u) for u in eom.u],
        "method": eom.method,
        "mass_matrix": expression_strings(eom.mass_matrix),
        "bias": expression_strings(eom.bias),
        "parameters": dict(eom.model.parameters),
        "library": str(compiled.library) if compiled.library else None,
        "fallback": compiled.fallback_reason or None,
        "operation_counts": {"casadi_instructions": instructions},
        "timings": compiled.timings.as_dict(),
    }
    if args.json:
        emit_json(doc)
        return 0
    print(f"model {doc['model']} ({eom.method}): coordinates {', '.join(doc['coordinates'])}")
    if doc["parameters"]:
        print("parameters: " + ", ".join(f"{k} = {v:g}" for k, v in doc["parameters"].items()))
    print("M(q) qddot + N(q, qdot) = R")
    big = max(len(s) for row in _rows(doc["mass_matrix"]) for s in row)
    if big > 2000 and not args.full:
        print(f"  (M and N are large: longest entry {big} characters; use --full or --json to print them)")
    else:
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
    return 0


def _rows(mass_matrix):
    return mass_matrix if isinstance(mass_matrix[0], list) else [[s] for s in mass_matrix]


# --------------------------------------------------------------------------------- parser

COMMANDS = {"derive": cmd_derive}


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dyngen", description=__doc__.splitlines()[0])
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


def _extend_parser(add) -> None:
    """Subcommands of the later stages (simulate, shoot, optimize, ...)."""
    try:
        from . import cli_stages
    except ImportError:  # pragma: no cover
        return
    cli_stages.add_commands(add, COMMANDS)


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    try:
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
