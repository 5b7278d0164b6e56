"""The binary interface between Python and the compiled simulator, defined once.

:data:`IO_FIELDS` is the layout of the C struct ``dyngen_sim_io`` (one simulation) and
:data:`SHOOT_FIELDS` that of ``dyngen_shoot_io`` (one shooting solve, ``dyngen_shoot``);
:class:`SimIO` and :class:`ShootIO` (ctypes) and the header ``dyngen_abi.h`` (rendered from
``templates/c/dyngen_abi.h.jinja``) are all built from them, together with the status
codes, modes and event kinds of :mod:`dyngen.pcontrol.types`, the shooting methods of
:data:`SHOOT_METHODS` and the shooting statuses of :class:`dyngen.shoot.ShootingStatus`.
Change a table here and bump :data:`ABI_VERSION`; nothing else is synced by hand. Matrices
are row-major [rows][NQ] (or [rows][m] over the m moving joints); joints are 0-based.
"""
from __future__ import annotations

import ctypes

from .types import PIVOT_RATIO_MIN, STATUS_CODES, EventKind, Mode

#: Bumped whenever IO_FIELDS or an enum changes; a library of another version is rebuilt.
ABI_VERSION = 3
#: Codes of the driver outside SimulationStatus.
EXTRA_CODES = {"BAD_INPUT": -1, "RUNNING": 100}

_CTYPES = {
    "int": ctypes.c_int, "double": ctypes.c_double, "long long": ctypes.c_longlong,
    "const int *": ctypes.POINTER(ctypes.c_int), "int *": ctypes.POINTER(ctypes.c_int),
    "const double *": ctypes.POINTER(ctypes.c_double), "double *": ctypes.POINTER(ctypes.c_double),
}

#: (C type, name, comment) of each field of ``dyngen_sim_io``, in order.
IO_FIELDS: tuple[tuple[str, str, str], ...] = (
    # inputs
    ("int", "n", "number of joints; must equal NQ"),
    ("int", "n_order", "number of moving joints"),
    ("const int *", "order", "[n_order] start order"),
    ("const double *", "start_values", "[n_order - 1] p: q[order[i]] at which order[i+1] starts"),
    ("const double *", "switch_values", "[NQ] q^s"),
    ("const double *", "q0", "[NQ] task start"),
    ("const double *", "qf", "[NQ] task target (its sign w.r.t. q0, and start-at-stop values)"),
    ("const double *", "upper", "[NQ] R^a"),
    ("const double *", "lower", "[NQ] R^d"),
    ("const double *", "limit_lower", "[NQ] position limits, or NULL"),
    ("const double *", "limit_upper", "[NQ] position limits, or NULL"),
    ("double", "rtol", "integrator relative tolerance"),
    ("double", "atol", "integrator absolute tolerance"),
    ("double", "t_max", "s, time horizon"),
    ("double", "event_tol", "s, event location tolerance"),
    ("long long", "max_steps", "step budget"),
    ("int", "n_samples", "dense-output samples (0: none)"),
    ("const double *", "sample_t", "[n_samples] nondecreasing, >= 0"),
    ("double *", "sample_q", "[n_samples][NQ]"),
    ("double *", "sample_qdot", "[n_samples][NQ]"),
    ("double *", "sample_R", "[n_samples][NQ] actuator or holding force"),
    ("int", "max_events", "capacity of the event arrays"),
    # outputs
    ("int", "status", "a ST_* code"),
    ("int", "n_events", "events recorded"),
    ("double", "T", "s, max stop time"),
    ("double *", "final", "[NQ] F: q at each joint's stop"),
    ("double *", "t_stop", "[NQ] s"),
    ("double *", "holding_min", "[NQ] min R_full while held (+inf: never held)"),
    ("double *", "holding_max", "[NQ] max R_full while held (-inf: never held)"),
    ("int *", "event_joint", "[max_events]"),
    ("int *", "event_kind", "[max_events] EV_START, EV_SWITCH, EV_STOP"),
    ("double *", "event_t", "[max_events] s"),
    ("double *", "event_q", "[max_events][NQ]"),
    ("double *", "event_qdot", "[max_events][NQ]"),
    ("long long", "steps", "accepted steps"),
    ("long long", "rejected", "rejected steps"),
    ("long long", "nfev", "right-hand side evaluations"),
)
#: First output field (everything before it is an input).
FIRST_OUTPUT = "status"

#: Shooting methods of ``dyngen_shoot`` (C: ``SHOOT_<NAME>`` = index); dyngen.shoot.METHODS.
SHOOT_METHODS: tuple[str, ...] = ("newton", "bisection")

#: (C type, name, comment) of each field of ``dyngen_shoot_io``, in order. The unknowns are
#: the normalised switching values x_k = (q^s - q^0) / (q^f - q^0) of the moving joints
#: moving[k], k < m (dyngen.shoot).
SHOOT_FIELDS: tuple[tuple[str, str, str], ...] = (
    # inputs
    ("dyngen_sim_io *", "sim", "one simulation's io: task, bounds, order, start values, integrator "
                               "settings and output buffers (its switch_values are the solve's)"),
    ("int", "method", "a SHOOT_* method"),
    ("int", "m", "number of moving joints (= sim->n_order)"),
    ("const int *", "moving", "[m] the moving joints, increasing"),
    ("const double *", "tol", "[m] tolerance on |F - q^f| / |q^f - q^0|"),
    ("const double *", "guess", "[m] constant-inertia guess (bisection's start, Newton's retreat)"),
    ("int", "max_iterations", "Newton iterations or bisection sweeps"),
    ("double", "fd_step", "forward-difference step in x (Newton)"),
    ("int", "max_backtracks", "line-search halvings of a Newton step"),
    ("int", "max_halvings", "bisection halvings of one switching value"),
    ("int", "n_retreats", "Newton: failed starts answered by x = (x + guess) / 2"),
    ("int", "n_restarts", "Newton: further failed starts answered by the rows of restarts"),
    ("const double *", "restarts", "[n_restarts][m] fixed restart points"),
    ("double *", "x", "[m] in: Newton's start; out: the solution"),
    # outputs
    ("int", "status", "a SH_* code"),
    ("int", "iterations", "Newton iterations or bisection sweeps done"),
    ("int", "simulations", "simulations, the last one at the solution (its results stay in sim)"),
    ("double *", "switch_values", "[NQ] q^s of the solution"),
)
#: First output field of ``dyngen_shoot_io``.
SHOOT_FIRST_OUTPUT = "status"


class SimIO(ctypes.Structure):
    """ctypes mirror of ``dyngen_sim_io``, built from :data:`IO_FIELDS`."""

    _fields_ = [(name, _CTYPES[ctype]) for ctype, name, _ in IO_FIELDS]


_CTYPES["dyngen_sim_io *"] = ctypes.POINTER(SimIO)


class ShootIO(ctypes.Structure):
    """ctypes mirror of ``dyngen_shoot_io``, built from :data:`SHOOT_FIELDS`."""

    _fields_ = [(name, _CTYPES[ctype]) for ctype, name, _ in SHOOT_FIELDS]


def status_enum() -> list[tuple[str, int]]:
    """(C name, code) of every driver status: ``ST_SUCCESS = 0``, ..."""
    return ([(f"ST_{s.name}", code) for code, s in enumerate(STATUS_CODES)]
            + [(f"ST_{name}", code) for name, code in EXTRA_CODES.items()])


def shoot_status_enum() -> list[tuple[str, int]]:
    """(C name, code) of every shooting status: ``SH_CONVERGED = 0``, ... (the index in
    :class:`dyngen.shoot.ShootingStatus`)."""
    from ..shoot import SHOOTING_CODES  # the shooting module imports this package

    return [(f"SH_{s.name}", code) for code, s in enumerate(SHOOTING_CODES)]


def _fields(table, first_output: str) -> list[dict]:
    fields = [{"ctype": c, "name": n, "comment": d, "output": False} for c, n, d in table]
    first = [f["name"] for f in fields].index(first_output)
    for f in fields[first:]:
        f["output"] = True
    return fields


def abi_context() -> dict:
    """Template context of ``dyngen_abi.h.jinja``."""
    return {
        "abi_version": ABI_VERSION,
        "pivot_ratio_min": repr(PIVOT_RATIO_MIN),
        "statuses": status_enum(),
        "modes": [(f"MODE_{m.name}", int(m)) for m in Mode],
        "event_kinds": [(f"EV_{k.name}", int(k)) for k in EventKind],
        "fields": _fields(IO_FIELDS, FIRST_OUTPUT),
        "shoot_methods": [(f"SHOOT_{name.upper()}", code) for code, name in enumerate(SHOOT_METHODS)],
        "shoot_statuses": shoot_status_enum(),
        "shoot_fields": _fields(SHOOT_FIELDS, SHOOT_FIRST_OUTPUT),
    }
