"""The binary interface between Python and the compiled simulator, defined once.

:data:`IO_FIELDS` is the layout of the C struct ``dyngen_sim_io``; :class:`SimIO` (ctypes)
and the header ``dyngen_abi.h`` (rendered from ``templates/c/dyngen_abi.h.jinja``) are both
built from it, together with the status codes, modes and event kinds of
:mod:`dyngen.pcontrol.types`. Change a table here and bump :data:`ABI_VERSION`; nothing
else is synced by hand. Matrices are row-major [rows][NQ]; joints are 0-based.
"""
from __future__ import annotations

import ctypes

from .types import PIVOT_RATIO_MIN, STATUS_CODES, EventKind, Mode

#: Bumped whenever IO_FIELDS or an enum changes; a library of another version is rebuilt.
ABI_VERSION = 2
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


class SimIO(ctypes.Structure):
    """ctypes mirror of ``dyngen_sim_io``, built from :data:`IO_FIELDS`."""

    _fields_ = [(name, _CTYPES[ctype]) for ctype, name, _ in IO_FIELDS]


def status_enum() -> list[tuple[str, int]]:
    """(C name, code) of every driver status: ``ST_SUCCESS = 0``, ..."""
    return ([(f"ST_{s.name}", code) for code, s in enumerate(STATUS_CODES)]
            + [(f"ST_{name}", code) for name, code in EXTRA_CODES.items()])


def abi_context() -> dict:
    """Template context of ``dyngen_abi.h.jinja``."""
    fields = [{"ctype": c, "name": n, "comment": d, "output": False} for c, n, d in IO_FIELDS]
    first = [f["name"] for f in fields].index(FIRST_OUTPUT)
    for f in fields[first:]:
        f["output"] = True
    return {
        "abi_version": ABI_VERSION,
        "pivot_ratio_min": repr(PIVOT_RATIO_MIN),
        "statuses": status_enum(),
        "modes": [(f"MODE_{m.name}", int(m)) for m in Mode],
        "event_kinds": [(f"EV_{k.name}", int(k)) for k in EventKind],
        "fields": fields,
    }
