"""The P-control's rules (DESIGN.md section 2), written once for every simulator and solver.

- the direction of motion sign_i = sign(q_i^f - q_i^0) and the moving joints (sign_i != 0);
- the valid orders (permutations of the moving joints) and the one validator of a control,
  used by the simulators, shooting and the CLI (:class:`ControlNames` maps the field names
  to flags and the joint numbering);
- the relay force of a joint in a mode: regime I pushes with the bound in its direction of
  motion (R^a if sign_i > 0, R^d if sign_i < 0), regime II with the opposite bound, held
  joints get no command (their holding force follows from the dynamics);
- the ``moving`` argument of ``held_dynamics``: sign_i for a moving joint, 0 for a held one.

Joint indices are 0-based.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np

from ..errors import SimulationError
from .types import Mode, PControl


def signs(model) -> np.ndarray:
    """sign_i = sign(q_i^f - q_i^0) (eq. 4), shape (n,); 0 for a joint with zero travel."""
    return np.sign(np.asarray(model.task.target, float) - np.asarray(model.task.start, float))


def moving_joints(model) -> tuple[int, ...]:
    """0-based indices of the joints with nonzero travel, ascending."""
    return tuple(int(i) for i in np.flatnonzero(signs(model)))


def is_valid_order(model, order: Sequence[int]) -> bool:
    """``order`` is a permutation of the moving joints (of integers)."""
    return (all(isinstance(k, (int, np.integer)) for k in order)
            and sorted(int(k) for k in order) == list(moving_joints(model)))


def orders(model) -> Iterator[tuple[int, ...]]:
    """Every valid order, lazily, in lexicographic order."""
    return itertools.permutations(moving_joints(model))


def relay_force(mode: Mode | int, sign: float, upper: float, lower: float) -> float:
    """The commanded force of one joint (N m or N): regime I pushes with the bound in the
    direction of motion, regime II with the opposite one; 0 for a waiting or stopped joint."""
    if mode == Mode.REGIME_I:
        return upper if sign > 0 else lower
    if mode == Mode.REGIME_II:
        return lower if sign > 0 else upper
    return 0.0


def relay_forces(modes: Sequence[int], sign: np.ndarray, upper: Sequence[float],
                 lower: Sequence[float]) -> np.ndarray:
    """:func:`relay_force` of every joint, shape (n,)."""
    mode = np.asarray(modes)
    up, lo = np.asarray(upper, float), np.asarray(lower, float)
    toward, away = np.where(sign > 0, up, lo), np.where(sign > 0, lo, up)
    return np.where(mode == Mode.REGIME_I, toward, np.where(mode == Mode.REGIME_II, away, 0.0))


def moving_argument(modes: Sequence[int], sign: np.ndarray) -> np.ndarray:
    """The ``moving`` argument of ``held_dynamics``: sign_i in regime I or II, else 0."""
    mode = np.asarray(modes)
    return np.where((mode == Mode.REGIME_I) | (mode == Mode.REGIME_II), sign, 0.0)


@dataclass(frozen=True)
class ControlNames:
    """How :func:`validate_control` names the fields and numbers the joints in its messages.

    ``order``, ``start_values``, ``switch_values``: the field's name (an argument in
    backticks, or a CLI flag); ``base``: the number of the first joint and entry (0 in
    Python APIs, 1 in the CLI and JSON).
    """

    order: str = "`order`"
    start_values: str = "`start_values`"
    switch_values: str = "`switch_values`"
    base: int = 0

    def _flag(self, field: str) -> bool:
        return getattr(self, field).startswith("-")

    def wrong(self, field: str, shown, text: str) -> str:
        """A message about the whole field (``shown`` is what the user gave)."""
        name = getattr(self, field)
        return f"{name} {shown}: {text}" if self._flag(field) else f"{name} {shown} {text}"

    def count(self, field: str, got: int, text: str) -> str:
        name = getattr(self, field)
        if self._flag(field):
            return f"{name}: got {got} values, {text}"
        return f"{name} has {got} values, {text}"

    def entry(self, field: str, k: int, joint: int, value, problem: str) -> str:
        """A message about entry k (of joint ``joint``, both 0-based) of a field."""
        name = getattr(self, field)
        if self._flag(field):
            return f"{name}: value {value} of joint {joint + self.base} {problem}"
        return f"{name[:-1]}[{k + self.base}]` = {value} {problem} (joint {joint + self.base})"


API_NAMES = ControlNames()


def validate_control(model, control: PControl, *, names: ControlNames = API_NAMES,
                     error: type[Exception] = SimulationError, check_switch: bool = True) -> None:
    """Check a P-control against the model's task (the one validator).

    Parameters
    ----------
    model : ManipulatorModel
        Its task gives q^0 and q^f.
    control : PControl
        0-based order, start values, switching values.
    names : ControlNames
        Field names and joint numbering of the messages.
    error : exception class
        Raised with a one-line message (a :class:`~dyngen.errors.SimulationError` by default).
    check_switch : bool
        Also check ``switch_values`` (shooting computes them and passes False).

    Raises
    ------
    error
        ``order`` is not a permutation of the moving joints, a count is wrong, or a value
        is non-finite or outside the travel [min(q0, qf), max(q0, qf)] of its joint.
    """
    base = names.base
    moving = moving_joints(model)
    order = tuple(control.order)
    if not is_valid_order(model, order):
        shown = tuple(k + base if isinstance(k, (int, np.integer)) else k for k in order)
        raise error(names.wrong("order", shown, f"must be a permutation of the moving joints "
                                f"{tuple(k + base for k in moving)} (joints numbered from {base})"))
    expected = max(len(order) - 1, 0)
    if len(control.start_values) != expected:
        raise error(names.count("start_values", len(control.start_values),
                                f"expected {expected} (one per joint after the first in the order)"))
    checks = [("start_values", k, int(order[k]), v) for k, v in enumerate(control.start_values)]
    if check_switch:
        if len(control.switch_values) != model.n:
            raise error(names.count("switch_values", len(control.switch_values),
                                    f"expected {model.n} values (one per joint)"))
        checks += [("switch_values", j, j, control.switch_values[j]) for j in moving]
    q0, qf = model.task.start, model.task.target
    for field, k, joint, value in checks:
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise error(names.entry(field, k, joint, repr(value), "is not a number")) from None
        if not math.isfinite(number):
            raise error(names.entry(field, k, joint, number, "is not finite"))
        lo, hi = sorted((float(q0[joint]), float(qf[joint])))
        if not lo <= number <= hi:
            raise error(names.entry(field, k, joint, number,
                                    f"must lie in the travel [{lo}, {hi}]"))
