"""Timing primitives: calibrated blocks, interleaved repeats, medians and ratios.

Every figure of the suite is a median over ``repeats`` blocks with its min-max spread.
Contenders that are compared are measured *interleaved*: repeat r runs one block of every
contender back to back (in a rotating order) before repeat r + 1 starts, and a ratio is
the median over r of the per-repeat ratios. Slow drifts of a shared, noisy machine (another
process, frequency scaling) then hit both sides of a ratio alike.
"""
from __future__ import annotations

import os
import platform
import statistics
import time
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

#: A block runner: ``block(k)`` performs k calls and returns seconds per call.
Block = Callable[[int], float]

MAX_CALLS = 1 << 26  # calibration stops doubling here


@dataclass(frozen=True)
class Sample:
    """Per-call times (s) of one contender, one value per repeat."""

    values: tuple[float, ...]
    calls: int  # calls per block

    @property
    def median(self) -> float:
        return statistics.median(self.values)

    @property
    def min(self) -> float:
        return min(self.values)

    @property
    def max(self) -> float:
        return max(self.values)

    def as_dict(self, scale: float = 1.0) -> dict:
        """Median, min, max (times ``scale``), repeats and calls per block."""
        return {"median": self.median * scale, "min": self.min * scale, "max": self.max * scale,
                "repeats": len(self.values), "calls_per_block": self.calls}


@dataclass(frozen=True)
class Ratio:
    """numerator / denominator: median and min-max over paired repeats."""

    name: str
    numerator: str
    denominator: str
    median: float
    min: float
    max: float
    meaning: str = ""

    def as_dict(self) -> dict:
        return {"name": self.name, "numerator": self.numerator, "denominator": self.denominator,
                "median": self.median, "min": self.min, "max": self.max, "meaning": self.meaning}


def python_block(fn: Callable[[], object]) -> Block:
    """A block runner for a zero-argument callable, timed with ``perf_counter_ns``."""

    def block(k: int) -> float:
        t0 = time.perf_counter_ns()
        for _ in range(k):
            fn()
        return (time.perf_counter_ns() - t0) * 1e-9 / k

    return block


def calibrate(block: Block, target: float) -> int:
    """Smallest power-of-two call count whose block lasts at least ``target`` seconds.

    A block that reaches the target is run once more and kept only if that run lasts at
    least half the target too: on a shared machine one preempted block would otherwise
    stop the calibration early and leave blocks too short to time.
    """
    k = 1
    while k < MAX_CALLS:
        if block(k) * k >= target and block(k) * k >= target / 2:
            return k
        k *= 2
    return k


def interleaved(contenders: Mapping[str, Block], repeats: int, target: float,
                calls: Mapping[str, int] | None = None) -> dict[str, Sample]:
    """Time every contender ``repeats`` times, one block of each per round.

    Parameters
    ----------
    contenders : mapping of str to Block
        Name -> block runner.
    repeats : int
        Rounds; each round runs every contender once.
    target : float
        Seconds a calibrated block should last.
    calls : mapping of str to int, optional
        Fixed calls per block for some contenders (no calibration), e.g. 1 for a slow one.

    Returns
    -------
    dict of str to Sample
    """
    names = list(contenders)
    k = {name: (calls or {}).get(name) or calibrate(contenders[name], target) for name in names}
    values: dict[str, list[float]] = {name: [] for name in names}
    for r in range(repeats):
        for name in names[r % len(names):] + names[:r % len(names)]:
            values[name].append(contenders[name](k[name]))
    return {name: Sample(tuple(values[name]), k[name]) for name in names}


def ratio(name: str, samples: Mapping[str, Sample], numerator: str, denominator: str,
          meaning: str = "") -> Ratio:
    """Paired ratio numerator / denominator over the repeats of :func:`interleaved`."""
    a, b = samples[numerator].values, samples[denominator].values
    pairs = [x / y for x, y in zip(a, b)]
    return Ratio(name, numerator, denominator, statistics.median(pairs), min(pairs), max(pairs), meaning)


def ratio_of_values(name: str, numerator: str, denominator: str, a: Sequence[float],
                    b: Sequence[float], meaning: str = "") -> Ratio:
    """Ratio of two unpaired measurements: median / median, spread min/max and max/min."""
    return Ratio(name, numerator, denominator, statistics.median(a) / statistics.median(b),
                 min(a) / max(b), max(a) / min(b), meaning)


def machine() -> dict:
    """Cores, CPU model, OS and Python of this machine."""
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cores": os.cpu_count(), "cpu": cpu, "system": f"{platform.system()} {platform.release()}",
            "python": platform.python_version()}


def versions() -> dict:
    """Versions of the libraries whose speed is measured."""
    from importlib import metadata

    out = {}
    for name, dist in (("dyngen", "dyngen"), ("casadi", "casadi"), ("sympy", "sympy"), ("numpy", "numpy"),
                       ("scipy", "scipy"), ("pinocchio", "pin")):
        try:
            out[name] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out
