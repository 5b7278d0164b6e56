"""Time budgets for long stages (derivation): a clear error instead of an endless wait.

:func:`time_budget` is a context manager (and :func:`budgeted` a decorator) that raises
:class:`BudgetExceeded` when the wrapped code runs longer than its budget. In the main thread
of a POSIX process it uses ``SIGALRM`` (an interval timer), which interrupts pure-Python work
such as sympy; elsewhere (another thread, no ``SIGALRM``, a timer already set by an outer
budget) nothing is interrupted and the code runs to its end: the fallback is the old
behaviour, never a wrong result. A long computation inside one C call is interrupted when it
returns to Python.

Budgets are in seconds and are read from an environment variable at each call, so a user can
raise them without code: ``DYNGEN_DERIVE_BUDGET=1200 dyngen derive big.toml``; ``0`` or
``inf`` switches a budget off.
"""
from __future__ import annotations

import contextlib
import functools
import math
import os
import signal
import threading

from .errors import DerivationError

DERIVE_BUDGET_ENV = "DYNGEN_DERIVE_BUDGET"
DERIVE_BUDGET_DEFAULT = 600.0  # s


class BudgetExceeded(DerivationError):
    """A stage ran longer than its time budget (the message names the budget and its variable)."""


def budget_seconds(env: str, default: float) -> float:
    """The budget (s) from environment variable ``env``; ``default`` when unset; inf when off.

    Raises :class:`BudgetExceeded`'s base :class:`DerivationError` for a value that is not a
    number >= 0 (one line naming the variable)."""
    text = os.environ.get(env, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        raise DerivationError(f"{env}={text!r}: expected a number of seconds (0 = no limit)") from None
    if math.isnan(value) or value < 0:
        raise DerivationError(f"{env}={text!r}: expected a number of seconds >= 0 (0 = no limit)")
    return math.inf if value == 0 else value


def _can_interrupt() -> bool:
    return (hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
            and signal.getitimer(signal.ITIMER_REAL)[0] == 0.0)


@contextlib.contextmanager
def time_budget(seconds: float, what: str, env: str | None = None):
    """Raise :class:`BudgetExceeded` if the body runs longer than ``seconds``.

    ``what`` names the stage in the message (e.g. ``"derivation of polar"``), ``env`` the
    environment variable that raises the budget."""
    if not math.isfinite(seconds) or not _can_interrupt():
        yield
        return
    how = f"; raise it with {env}=<seconds> (0 = no limit)" if env else ""

    def on_alarm(signum, frame):
        raise BudgetExceeded(f"{what} exceeded its time budget of {seconds:g} s{how}")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def budgeted(what: str, env: str, default: float):
    """Decorator: run the function under :func:`time_budget` (budget from ``env``).

    ``what`` may use ``{name}``, filled with the ``name`` attribute of the first argument
    (e.g. the model)."""
    def wrap(function):
        @functools.wraps(function)
        def run(*args, **kwargs):
            label = what
            if "{name}" in what:
                label = what.format(name=getattr(args[0], "name", "?") if args else "?")
            with time_budget(budget_seconds(env, default), label, env):
                return function(*args, **kwargs)
        return run
    return wrap


derive_budget = functools.partial(budgeted, "derivation of {name}", DERIVE_BUDGET_ENV, DERIVE_BUDGET_DEFAULT)
