"""The P0 search at scale: which orders run where, and nothing found is lost.

:func:`run_search` is the body of :func:`dyngen.synthesize.synthesize`. The per-order kernel
stays :func:`dyngen.synthesize.optimize_order`; around it this module

1. counts the orders (m! for m moving joints, or the ``orders`` given) and refuses, in one
   line, a search above ``max_orders``; orders are generated lazily, never listed;
2. checks the static holding forces of the task first (:mod:`dyngen.feasibility`): a pose
   that cannot be held ends the search at once with status ``infeasible_static``;
3. streams each finished order as one JSON line (``stream``) and one CSV row (``csv``),
   flushed as it ends, and continues a stopped search from such a stream (``resume``; the
   new orders are appended to it unless another ``stream`` is given);
4. stops at ``time_limit`` (checked as each order, or each chunk of orders, ends) or on
   Ctrl-C with the best order so far (status ``time_limit`` or ``interrupted``);
5. runs orders in worker processes (``SynthesisConfig.workers``) or on a Dask cluster
   (``dask``: a scheduler address or ``"local"``), in chunks of orders sized to take about
   :data:`CHUNK_SECONDS` each. Workers simulate with their own Simulator; the model travels
   as its picklable :class:`~dyngen.model.ManipulatorModel`, never a ctypes handle.

Results do not depend on where an order ran: every order is searched by the same
deterministic kernel, and ``orders`` is returned in enumeration order. Joints are 0-based.
"""
from __future__ import annotations

import dataclasses
import enum
import hashlib
import itertools
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from ._json import jsonable
from .errors import DyngenError
from .feasibility import StaticCheck, static_check
from .synthesize import (OrderResult, OrderStatus, SynthesisConfig, SynthesisResult, moving_joints,
                         optimize_order)

DEFAULT_MAX_ORDERS = 5040  # 7! orders; a larger search must be asked for (max_orders)
CHUNK_SECONDS = 0.25  # target duration of one chunk of orders sent to a worker (s)
MAX_CHUNK = 64
STREAM_VERSION = 1


class CampaignError(DyngenError, ValueError):
    """Bad search settings or a stream file that does not belong to this search."""


class SearchStatus(enum.Enum):
    """Outcome of a whole search; the value is the fix-it message."""

    OPTIMAL = "every order was searched; best is the P0-control"
    INFEASIBLE = "every order was searched and none has a valid P-control (see each order's message)"
    INFEASIBLE_STATIC = ("a joint cannot hold the start or target pose at rest: raise its bound or change "
                         "the task")
    TIME_LIMIT = "the time limit ended the search: best is the best of the orders done (--resume continues)"
    INTERRUPTED = "interrupted: best is the best of the orders done (--resume continues)"


@dataclass(frozen=True)
class CampaignConfig:
    """How a search runs (not what it finds).

    ``max_orders``: refuse searches with more orders; ``time_limit`` (s, None: none);
    ``stream``/``csv``: files written as each order ends; ``resume``: a stream file of a
    stopped run of the same search; ``dask``: scheduler address or ``"local"``;
    ``static_check``: check holding forces first; ``chunk``: orders per worker task (None:
    sized to about :data:`CHUNK_SECONDS`).
    """

    max_orders: int = DEFAULT_MAX_ORDERS
    time_limit: float | None = None
    stream: str | Path | None = None
    csv: str | Path | None = None
    resume: str | Path | None = None
    dask: str | None = None
    static_check: bool = True
    chunk: int | None = None

    def __post_init__(self):
        problems = []
        if isinstance(self.max_orders, bool) or not isinstance(self.max_orders, int) or self.max_orders < 1:
            problems.append(f"`max_orders` must be an integer >= 1, got {self.max_orders!r}")
        if self.time_limit is not None and not (isinstance(self.time_limit, (int, float))
                                                and 0 < self.time_limit < math.inf):
            problems.append(f"`time_limit` must be a finite number of seconds > 0, got {self.time_limit!r}")
        if self.chunk is not None and (not isinstance(self.chunk, int) or self.chunk < 1):
            problems.append(f"`chunk` must be an integer >= 1, got {self.chunk!r}")
        if problems:
            raise CampaignError("; ".join(problems))


@dataclass(frozen=True)
class CampaignResult(SynthesisResult):
    """A :class:`SynthesisResult` with how the search ended.

    ``status`` is a :class:`SearchStatus` name in lower case; ``orders_done`` counts the
    orders finished (resumed ones included) of ``orders_total``; ``static`` is the static
    check (None if skipped); ``resumed`` the orders read from the resume file;
    ``output_error`` names a ``stream``/``csv`` write that failed (the search went on).
    """

    status: str = "optimal"
    message: str = ""
    orders_done: int = 0
    orders_total: int = 0
    static: StaticCheck | None = None
    resumed: int = 0
    output_error: str = ""


# ------------------------------------------------------------------------------ orders

def count_orders(model, config: SynthesisConfig) -> int:
    """Number of orders a search visits: the ``orders`` given, else m! (m moving joints)."""
    if config.orders:
        return len(config.orders)
    return math.factorial(len(moving_joints(model)))


def iter_orders(model, config: SynthesisConfig) -> Iterator[tuple[int, ...]]:
    """The orders in enumeration order, generated lazily (itertools.permutations)."""
    if config.orders:
        return iter(tuple(o) for o in config.orders)
    return itertools.permutations(moving_joints(model))


def check_order_count(model, config: SynthesisConfig, max_orders: int = DEFAULT_MAX_ORDERS) -> int:
    """The order count; :class:`CampaignError` (one line) above ``max_orders``."""
    total = count_orders(model, config)
    if total > max_orders:
        m = len(moving_joints(model))
        raise CampaignError(
            f"{model.name}: {total:,} orders ({m} moving joints, {m}! orders) exceed the limit of {max_orders:,}; "
            "give fewer orders (--orders), move fewer joints, or raise the limit with --max-orders "
            f"{total} (each order costs thousands of simulations)")
    return total


# --------------------------------------------------------------------- identity, records

def search_settings(config: SynthesisConfig) -> dict:
    """The settings that change a search's result (``workers`` does not)."""
    settings = dataclasses.asdict(config)
    settings.pop("workers", None)
    return json.loads(json.dumps(settings, default=str))


def search_identity(compiled, config: SynthesisConfig) -> dict:
    """Model, task and settings of a search, as stored in a stream file's header."""
    from .cache import model_fingerprint

    model = compiled.model
    # the dynamics' identity: the cache key when compiled (no regeneration of the sources)
    model_hash = compiled.key or hashlib.sha256(model_fingerprint(model).encode()).hexdigest()
    return {"model": model.name, "model_hash": model_hash,
            "task": {"start": list(model.task.start), "target": list(model.task.target),
                     "upper": list(model.bounds.upper), "lower": list(model.bounds.lower),
                     "limits": None if model.limits is None else [list(model.limits.lower),
                                                                   list(model.limits.upper)]},
            "settings": search_settings(config)}


def fingerprint(identity: dict) -> str:
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]


def order_record(index: int, res: OrderResult) -> dict:
    """One stream line: ``index`` (enumeration position) and the ``optimize --json`` order keys."""
    from .report import order_json

    return jsonable({"index": index, **order_json(res)})


def order_from_record(record: dict, compiled, config: SynthesisConfig) -> OrderResult:
    """Rebuild an :class:`OrderResult` from a stream line (joints from 1 in the record)."""
    from .shoot import ShootingResult, ShootingStatus

    def floats(values):
        return None if values is None else np.array([math.nan if v is None else float(v) for v in values])

    order = tuple(int(k) - 1 for k in record["order"])
    start = tuple(float(v) for v in record["start"])
    T = math.inf if record["T"] is None else float(record["T"])
    switch, final = floats(record["switch"]), floats(record["final"])
    shooting = None
    if switch is not None:
        qf = np.asarray(compiled.model.task.target, float)
        converged = record["status"] == "optimal"
        shooting = ShootingResult(
            status=ShootingStatus.CONVERGED if converged else ShootingStatus.NO_CONVERGENCE,
            message=record["message"], method=config.shoot.method, order=order, start_values=start,
            switch_values=switch, final=final, residual=final - qf, T=T, iterations=0, simulations=0,
            seconds=0.0, simulation=None)
    return OrderResult(order=order, start_values=start, shooting=shooting, T=T,
                       status=OrderStatus[str(record["status"]).upper()],
                       message=record["message"], certificate=record["certificate"], scan=(),
                       shoots=int(record["shoots"]), simulations=int(record["simulations"]),
                       seconds=float(record["seconds"]))


def read_stream(path, compiled, config: SynthesisConfig) -> dict[int, OrderResult]:
    """Finished orders of a stream file, after checking it belongs to this search.

    A last line cut short (a killed run) is ignored. Raises :class:`CampaignError`.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise CampaignError(f"--resume {path}: cannot read: {exc.strerror or exc}") from None
    if not lines:
        raise CampaignError(f"--resume {path}: the file is empty (not a stream of dyngen optimize --stream)")
    try:
        header = json.loads(lines[0])
    except json.JSONDecodeError:
        header = None
    if not isinstance(header, dict) or header.get("dyngen_stream") != STREAM_VERSION:
        raise CampaignError(f"--resume {path}: not a stream file of dyngen optimize --stream (bad first line)")
    ours = search_identity(compiled, config)
    for key, what in (("model", "model"), ("model_hash", "model dynamics"), ("task", "task or bounds"),
                      ("settings", "search settings")):
        if header.get(key) != ours[key]:
            where, theirs, here = _difference(header.get(key), ours[key], key)
            raise CampaignError(f"--resume {path}: the stream belongs to another {what} ({where} is {_short(theirs)} "
                                f"in the file, {_short(here)} here); use the same model, task and flags, or start "
                                "without --resume")
    done: dict[int, OrderResult] = {}
    for k, line in enumerate(lines[1:], start=2):
        try:
            record = json.loads(line)
            done[int(record["index"])] = order_from_record(record, compiled, config)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            if k == len(lines):
                break  # a line cut short by a killed run
            raise CampaignError(f"--resume {path}: line {k} is not an order record") from None
    return done


def _difference(a, b, where: str):
    """The first place where two JSON values differ: (path, a's value, b's value)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                return _difference(a.get(k), b.get(k), f"{where}.{k}")
    return where, a, b


def _short(value) -> str:
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 80 else text[:77] + "..."


class _Sink:
    """The stream and CSV files, one line per finished order, flushed at once."""

    CSV_COLUMNS = ["order", "start", "switch", "final", "T", "status"]
    error = ""

    def __init__(self, campaign: CampaignConfig, header: dict, resumed: dict[int, OrderResult]):
        self.stream = self.csv = self._writer = None
        try:
            self._open(campaign, header, resumed)
        except OSError as exc:
            self.close()
            flag, name = ("--csv", campaign.csv) if self.stream is not None or campaign.stream is None \
                else ("--stream", campaign.stream)
            raise CampaignError(f"{flag} {name}: cannot write: {exc.strerror or exc}") from None

    def _open(self, campaign: CampaignConfig, header: dict, resumed: dict[int, OrderResult]) -> None:
        if campaign.stream is not None:
            path = Path(campaign.stream)
            same = campaign.resume is not None and _same_file(path, Path(campaign.resume))
            if same:
                _trim_partial_line(path)
                self.stream = open(path, "a")
            else:
                self.stream = open(path, "w")
                self.stream.write(json.dumps(header) + "\n")
                for i in sorted(resumed):
                    self.stream.write(json.dumps(order_record(i, resumed[i])) + "\n")
            self.stream.flush()
        if campaign.csv is not None:
            import csv

            self.csv = open(campaign.csv, "w", newline="")
            self._writer = csv.writer(self.csv)
            self._writer.writerow(self.CSV_COLUMNS)
            for i in sorted(resumed):
                self._writer.writerow(csv_row(resumed[i]))
            self.csv.flush()

    def write(self, index: int, res: OrderResult) -> None:
        """Write one order; a failed write (e.g. a full disk) is kept in ``error`` and that
        file is not written again, so the search and its printed result go on."""
        for fh, line in ((self.stream, lambda: json.dumps(order_record(index, res)) + "\n"),
                         (self.csv, None)):
            if fh is None or fh.closed:
                continue
            try:
                if line is not None:
                    fh.write(line())
                else:
                    self._writer.writerow(csv_row(res))
                fh.flush()
            except OSError as exc:
                self.error = self.error or f"{fh.name}: writing failed: {exc.strerror or exc}"
                fh.close()

    def close(self) -> None:
        for fh in (self.stream, self.csv):
            if fh is not None and not fh.closed:
                try:
                    fh.close()
                except OSError as exc:
                    self.error = self.error or f"{fh.name}: writing failed: {exc.strerror or exc}"


def csv_row(o: OrderResult) -> list[str]:
    """The CSV row of an order (columns :attr:`_Sink.CSV_COLUMNS`, joints from 1)."""
    def join(values):
        return " ".join(f"{v:.12g}" for v in (values if values is not None else []))

    return [" ".join(str(k + 1) for k in o.order), join(o.start_values), join(o.switch_values),
            join(o.final), f"{o.T:.12g}", o.status]


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve()
    except OSError:
        return False


def _trim_partial_line(path: Path) -> None:
    """Cut a last line without its newline (a run killed while writing it)."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)


# -------------------------------------------------------------------------------- search

def run_search(compiled, config: SynthesisConfig = SynthesisConfig(),
               campaign: CampaignConfig = CampaignConfig(),
               progress: Callable | None = None) -> CampaignResult:
    """The P0-control search over orders (module docstring).

    Parameters
    ----------
    compiled : CompiledModel
        The model and its task.
    config : SynthesisConfig
        What is searched (orders, start-value search, shooting); ``workers`` > 1 runs orders
        in that many processes.
    campaign : CampaignConfig
        Limits, output files, resume, Dask.
    progress : callable, optional
        ``progress(done, total, order_result)`` after each finished order.

    Raises
    ------
    CampaignError
        Too many orders, or a resume file of another search (one-line message).
    """
    t0 = time.perf_counter()
    model = compiled.model
    total = check_order_count(model, config, campaign.max_orders)
    identity = search_identity(compiled, config)
    done = read_stream(campaign.resume, compiled, config) if campaign.resume is not None else {}
    resumed = len(done)
    header = {"dyngen_stream": STREAM_VERSION, **identity, "orders_total": total}
    if campaign.resume is not None and campaign.stream is None:  # a resumed stream keeps growing
        campaign = dataclasses.replace(campaign, stream=campaign.resume)
    static = static_check(compiled) if campaign.static_check else None
    sink = _Sink(campaign, header, done)  # files exist (header only) even when nothing is searched
    if static is not None and static.violation is not None:
        sink.close()
        return CampaignResult(best=None, orders=(), simulations=0, seconds=time.perf_counter() - t0,
                              status="infeasible_static", message=static.violation.message(model),
                              orders_done=0, orders_total=total, static=static)
    pending = ((i, o) for i, o in enumerate(iter_orders(model, config)) if i not in done)
    deadline = None if campaign.time_limit is None else t0 + campaign.time_limit
    status = None
    runner = _runner(compiled, config, campaign, pending, total - resumed)
    try:
        if deadline is not None and time.perf_counter() >= deadline:
            status = SearchStatus.TIME_LIMIT
        else:
            for batch in runner:
                for index, res in batch:
                    done[index] = res
                    sink.write(index, res)
                    if progress:
                        progress(len(done), total, res)
                if deadline is not None and time.perf_counter() >= deadline and len(done) < total:
                    status = SearchStatus.TIME_LIMIT
                    break
    except KeyboardInterrupt:
        status = SearchStatus.INTERRUPTED
    finally:
        runner.close()
        sink.close()
    orders = tuple(done[i] for i in sorted(done))
    feasible = [r for r in orders if r.success]
    best = min(feasible, key=lambda r: r.T) if feasible else None
    if status is None:
        status = SearchStatus.OPTIMAL if best is not None else SearchStatus.INFEASIBLE
    return CampaignResult(best=best, orders=orders, simulations=sum(r.simulations for r in orders),
                          seconds=time.perf_counter() - t0, status=status.name.lower(), message=status.value,
                          orders_done=len(done), orders_total=total, static=static, resumed=resumed,
                          output_error=sink.error)


def _runner(compiled, config, campaign, pending, remaining) -> Iterator[list[tuple[int, OrderResult]]]:
    """Batches of finished (index, order result), as they end."""
    if campaign.dask is not None:
        from .distributed import dask_runner

        return dask_runner(compiled, config, campaign, pending, remaining)
    if config.workers > 1 and remaining > 1:
        from .distributed import pool_runner

        return pool_runner(compiled, config, campaign, pending, remaining)
    return _serial_runner(compiled, config, pending)


def _serial_runner(compiled, config, pending) -> Iterator[list[tuple[int, OrderResult]]]:
    from .simulate import Simulator

    sim = Simulator(compiled, config.shoot.simulate)
    for index, order in pending:
        yield [(index, optimize_order(compiled, order, config, sim))]
