"""The one conversion of result documents to JSON-ready values."""
from __future__ import annotations

import enum
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = ["jsonable"]


def jsonable(obj: Any, *, path: Callable[[Path], str] = str) -> Any:
    """``obj`` with numpy scalars and arrays as Python numbers and lists, non-finite floats
    as None (JSON null), dict keys as strings, paths through ``path`` (default: the full
    path) and enums and any other object as ``str(obj)``."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v, path=path) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, path=path) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist(), path=path)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, Path):
        return path(obj)
    if isinstance(obj, enum.Enum):
        return str(obj)
    return str(obj)
