"""The ranges of every numeric setting, in one table, checked the same way from Python and the CLI.

Config dataclasses (:class:`dyngen.shoot.ShootConfig`) check their fields at construction with
:func:`check_setting`; the command line checks every
numeric flag with the same rule before anything runs (``dyngen.cli.FLAG_SETTINGS`` maps each
flag to its setting), so a new flag needs one line there and, if it is new, one row here.

Units: tolerances on positions in rad or m, times in s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Setting:
    """A numeric setting: integer or real, closed range [low, high], why the range."""

    kind: type
    low: float
    high: float
    meaning: str

    def describe(self) -> str:
        kind = "an integer" if self.kind is int else "a number"
        return f"{kind} in [{self.low:g}, {self.high:g}] ({self.meaning})"


SETTINGS: dict[str, Setting] = {
    "tol": Setting(float, 1e-14, 1.0, "tolerance on |F - q^f| in rad or m; below 1e-14 it is under the "
                                      "resolution of the simulation"),
    "rtol": Setting(float, 1e-15, 1e-3, "integrator relative tolerance; looser tolerances give visibly wrong T"),
    "atol": Setting(float, 1e-16, 1e-3, "integrator absolute tolerance; below 1e-16 it is under the resolution "
                                        "of a double"),
    "t_max": Setting(float, 1e-6, 1e6, "time horizon in s"),
    "max_iterations": Setting(int, 1, 10_000, "iterations or bisection sweeps"),
    "scan_points": Setting(int, 2, 10_001, "start values scanned per coordinate (at least both ends)"),
    "workers": Setting(int, 1, 256, "parallel processes"),
    "intervals": Setting(int, 2, 100_000, "control intervals of the NLP"),
    "start_tol": Setting(float, 1e-14, 1.0, "tolerance on the start values"),
    "time_limit": Setting(float, 1e-3, 1e7, "wall-time limit of a search in s"),
    "max_orders": Setting(int, 1, 10**12, "largest number of start orders a search may visit"),
    "verify_budget": Setting(float, 1e-3, 1e6, "IPOPT wall-time budget of the NLP check in s"),
    "period": Setting(float, 1e-7, 1.0, "control period in s"),
    "substeps": Setting(int, 1, 100_000, "plant integration steps per control period"),
}


def setting_problem(name: str, value: object, label: str | None = None) -> str | None:
    """Why ``value`` is not valid for setting ``name`` (message starting with ``label``), or None."""
    rule = SETTINGS[name]
    label = label or f"`{name}`"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return f"{label}: expected {rule.describe()}, got {value!r}"[:300]
    if rule.kind is int and not isinstance(value, (int, np.integer)):
        return f"{label}: expected {rule.describe()}, got {value!r}"
    if not math.isfinite(value) or not rule.low <= value <= rule.high:
        return f"{label}: expected {rule.describe()}, got {value!r}"
    return None


def check_setting(name: str, value: object, error: type[Exception], label: str | None = None) -> None:
    """Raise ``error`` with a one-line message if ``value`` is not valid for setting ``name``."""
    problem = setting_problem(name, value, label)
    if problem:
        raise error(problem)
