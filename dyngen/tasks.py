"""Batches of tasks: the P0-control of many tasks of one model (``dyngen batch``).

``TASKS.csv`` has the columns ``start`` and ``target`` (space-separated values in the model's
coordinate order) and optionally ``upper`` and ``lower`` (actuator bounds of that task). Each
task is the model with that task (and those bounds); the dynamics and their compiled library
are shared, so a worker loads the model once for all its tasks. Each record holds the keys of
``optimize --json``'s ``best`` plus ``task`` (its row, start, target and bounds) and the
search's ``search_status``; tasks without a P-control have null order values. Rows are
numbered from 1 (the first row under the header).
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from .campaign import DEFAULT_MAX_ORDERS, CampaignConfig, CampaignError, jsonable, run_search
from .synthesize import SynthesisConfig

COLUMNS = ("start", "target", "upper", "lower")
OUTPUT_KINDS = {".csv": "csv", ".jsonl": "jsonl", ".ndjson": "jsonl"}


@dataclass(frozen=True)
class BatchTask:
    """One row of TASKS.csv: start and target (rad or m), optional bounds (N m or N)."""

    row: int
    start: tuple[float, ...]
    target: tuple[float, ...]
    upper: tuple[float, ...] | None = None
    lower: tuple[float, ...] | None = None

    def as_json(self) -> dict:
        doc = {"row": self.row, "start": list(self.start), "target": list(self.target)}
        for key in ("upper", "lower"):
            if getattr(self, key) is not None:
                doc[key] = list(getattr(self, key))
        return doc


def read_tasks(path, model) -> tuple[BatchTask, ...]:
    """Read and validate TASKS.csv against ``model`` (one-line :class:`CampaignError`)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read the task file: {exc.strerror or exc}") from None
    reader = csv.DictReader(text.splitlines())
    header = [h.strip() for h in (reader.fieldnames or [])]
    missing = [c for c in ("start", "target") if c not in header]
    unknown = [c for c in header if c not in COLUMNS]
    if missing or unknown:
        raise CampaignError(f"{path}: columns must be start, target and optionally upper, lower; "
                            f"{'missing ' + ', '.join(missing) if missing else 'unknown ' + ', '.join(unknown)}")
    tasks = []
    for row, raw in enumerate(reader, start=1):
        values = {k.strip(): (v or "").strip() for k, v in raw.items() if k is not None}
        parsed = {}
        for column in COLUMNS:
            text_value = values.get(column, "")
            if column in ("upper", "lower") and not text_value:
                parsed[column] = None
                continue
            parsed[column] = _floats(text_value, path, row, column, model.n)
        task = BatchTask(row=row, **parsed)
        task_model(model, task, path)  # validates
        tasks.append(task)
    if not tasks:
        raise CampaignError(f"{path}: no tasks (a header line start,target and one row per task)")
    return tuple(tasks)


def _floats(text: str, path, row: int, column: str, n: int) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        values = ()
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise CampaignError(f"{path}: row {row}, column {column}: expected {n} finite numbers separated by "
                            f"spaces, got {text[:200]!r}")
    return values


def task_model(model, task: BatchTask, path="tasks"):
    """``model`` with the task's start, target and bounds (validated)."""
    from .errors import ModelError
    from .model import ActuatorBounds, Task, validate_model

    new = dataclasses.replace(
        model, task=Task(start=task.start, target=task.target, tolerance=model.task.tolerance),
        bounds=ActuatorBounds(upper=task.upper or model.bounds.upper, lower=task.lower or model.bounds.lower),
        source=f"{path} row {task.row}")
    try:
        validate_model(new)
    except ModelError as exc:
        raise CampaignError(str(exc)) from None
    return new


def task_record(task: BatchTask, result) -> dict:
    """The output record of one task (JSON-ready)."""
    from .report import order_json

    if result.best is not None:
        doc = order_json(result.best)
    else:
        doc = {"order": None, "start": None, "switch": None, "final": None, "T": None,
               "status": result.status, "message": result.message, "certificate": "",
               "shoots": sum(o.shoots for o in result.orders), "simulations": result.simulations,
               "seconds": result.seconds}
    doc = {"task": task.as_json(), **doc, "search_status": result.status, "search_seconds": result.seconds}
    if result.status == "infeasible_static":
        doc.update({k: v for k, v in result.static.violation.as_json().items() if k in ("joint", "needed", "bound")})
    return jsonable(doc)


def solve_task(compiled, task: BatchTask, config: SynthesisConfig, max_orders: int = DEFAULT_MAX_ORDERS) -> dict:
    """The P0 search of one task (serial over orders) -> its record."""
    one = dataclasses.replace(compiled, model=task_model(compiled.model, task))
    result = run_search(one, dataclasses.replace(config, workers=1), CampaignConfig(max_orders=max_orders))
    return task_record(task, result)


def batch_chunk(model, config: SynthesisConfig, max_orders: int, chunk) -> list[tuple[int, dict]]:
    """Solve a chunk of tasks on a worker -> [(row, record)]."""
    from .distributed import worker_compiled

    compiled, _ = worker_compiled(model)
    return [(task.row, solve_task(compiled, task, config, max_orders)) for task in chunk]


def run_batch(compiled, tasks, config: SynthesisConfig = SynthesisConfig(), *,
              max_orders: int = DEFAULT_MAX_ORDERS, dask: str | None = None,
              progress: Callable | None = None) -> list[dict]:
    """Records of every task, in task order: serially, in ``config.workers`` processes, or on
    Dask (``dask``: an address or ``"local"``). ``progress(done, total)`` after each task."""
    from .campaign import check_order_count

    for task in tasks:  # refuse before any work
        check_order_count(task_model(compiled.model, task), config, max_orders)
    records: dict[int, dict] = {}
    for batch in _batches(compiled, tasks, config, max_orders, dask):
        for row, record in batch:
            records[row] = record
            if progress:
                progress(len(records), len(tasks))
    return [records[t.row] for t in tasks]


def _batches(compiled, tasks, config, max_orders, dask) -> Iterator[list[tuple[int, dict]]]:
    from .distributed import dask_chunks, pool_chunks

    seconds = lambda item: item[1]["search_seconds"]  # noqa: E731
    if dask is not None:
        return dask_chunks(dask, config.workers, batch_chunk, compiled.model, (config, max_orders), iter(tasks),
                           len(tasks), None, seconds)
    if config.workers > 1 and len(tasks) > 1:
        return pool_chunks(compiled, config.workers, batch_chunk, (config, max_orders), iter(tasks), len(tasks),
                           None, seconds)
    return ([(t.row, solve_task(compiled, t, config, max_orders))] for t in tasks)


CSV_FIELDS = ("task_row", "task_start", "task_target", "task_upper", "task_lower", "order", "start", "switch",
              "final", "T", "status", "message", "certificate", "shoots", "simulations", "seconds",
              "search_status", "search_seconds", "joint", "needed", "bound")


def output_kind(path) -> str:
    """``csv`` or ``jsonl`` from the file's extension (one-line error otherwise)."""
    kind = OUTPUT_KINDS.get(Path(path).suffix.lower())
    if kind is None:
        raise CampaignError(f"--output {path}: unknown extension (use .csv, .jsonl or .ndjson)")
    return kind


def write_records(records: list[dict], path) -> Path:
    """Write the records as CSV (lists space-separated) or JSON Lines, by extension."""
    path = Path(path)
    kind = output_kind(path)
    with open(path, "w", newline="") as fh:
        if kind == "jsonl":
            for record in records:
                fh.write(json.dumps(record) + "\n")
            return path
        writer = csv.writer(fh)
        writer.writerow(CSV_FIELDS)
        for r in records:
            task = r["task"]
            flat = {"task_row": task["row"], "task_start": task["start"], "task_target": task["target"],
                    "task_upper": task.get("upper"), "task_lower": task.get("lower"), **r}
            writer.writerow([_cell(flat.get(k)) for k in CSV_FIELDS])
    return path


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, list):
        return " ".join(_cell(v) for v in value)
    if isinstance(value, float):
        return f"{value:.12g}"
    return str(value)
