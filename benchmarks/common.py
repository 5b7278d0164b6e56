"""What every benchmark shares: run settings, the model cache, the result record."""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .timing import Ratio, Sample


@dataclass(frozen=True)
class Settings:
    """Repetitions of one run: ``repeats`` blocks of at least ``target`` seconds each."""

    quick: bool
    repeats: int
    target: float
    output: Path
    workdir: Path

    @classmethod
    def make(cls, quick: bool, output: Path, workdir: Path) -> "Settings":
        return cls(quick=quick, repeats=5 if quick else 7, target=0.01 if quick else 0.05,
                   output=output, workdir=workdir)

    def describe(self) -> str:
        return (f"{self.repeats} interleaved repeats, each a block of calls lasting at least "
                f"{self.target * 1e3:.0f} ms (calls per block calibrated per contender, powers of two)")


class Unavailable(RuntimeError):
    """A benchmark (or one contender) cannot run here; the message says why."""


@dataclass(frozen=True)
class Table:
    """A Markdown table: column titles and rows of already formatted cells."""

    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class Headline:
    """One line of the report's headline table."""

    what: str
    dyngen: str
    baseline: str
    ratio: Ratio


@dataclass
class BenchResult:
    """Everything one benchmark reports (filled in while it runs)."""

    name: str
    kind: str
    title: str
    measures: str
    inputs: dict[str, Any]
    repetitions: str
    status: str = "ok"  # ok | partial | unavailable
    reason: str = ""
    tables: list[Table] = field(default_factory=list)
    ratios: list[Ratio] = field(default_factory=list)
    headlines: list[Headline] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0

    def unavailable(self, part: str, reason: str) -> None:
        """Record that ``part`` could not run; the benchmark becomes ``partial``."""
        self.notes.append(f"{part}: unavailable: {reason}")
        if self.status == "ok":
            self.status = "partial"

    def add_ratio(self, r: Ratio) -> Ratio | None:
        """Keep ``r`` if it is finite and positive (else note why it was dropped)."""
        if all(math.isfinite(v) and v > 0 for v in (r.median, r.min, r.max)):
            self.ratios.append(r)
            return r
        self.notes.append(f"ratio {r.name!r} dropped: not finite and positive ({r.median!r})")
        return None


class Context:
    """Compiled models shared by the benchmarks of one run, and progress output."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self._compiled: dict[str, Any] = {}
        self.t0 = time.perf_counter()

    def compiled(self, name: str):
        """The model ``name`` (a built-in name, a model file, or ``erd:<path>`` of a file of
        example-robot-data), built once per run (dyngen's usual build cache)."""
        if name not in self._compiled:
            from dyngen.build import build_model
            from dyngen.models import resolve_model

            from .harness import resolve_path

            try:
                self._compiled[name] = build_model(resolve_model(resolve_path(name)))
            except Exception as exc:  # noqa: BLE001 - any build failure makes the benchmark unavailable
                self._compiled[name] = exc
        value = self._compiled[name]
        if isinstance(value, Exception):
            raise Unavailable(f"model {name!r} does not build: {type(value).__name__}: {value}")
        return value

    def log(self, message: str) -> None:
        print(f"[{time.perf_counter() - self.t0:6.1f} s] {message}", file=sys.stderr, flush=True)


def fmt_time(seconds: float) -> str:
    """A duration with a unit chosen for 3-4 significant digits (ns, us, ms, s)."""
    if not math.isfinite(seconds):
        return "-"
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9)):
        if abs(seconds) >= scale or unit == "ns":
            return f"{seconds / scale:.3g} {unit}"
    return f"{seconds:.3g} s"


def fmt_sample(sample: Sample) -> str:
    """``median (min-max)`` per call."""
    return f"{fmt_time(sample.median)} ({fmt_time(sample.min)} - {fmt_time(sample.max)})"


def fmt_ratio(r: Ratio) -> str:
    return f"{_num(r.median)}x ({_num(r.min)} - {_num(r.max)})"


def _num(x: float) -> str:
    if x >= 100:
        return f"{x:,.0f}"
    if x >= 10:
        return f"{x:.1f}"
    return f"{x:.3g}"


def fmt_float(x: float | None, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}g}"
