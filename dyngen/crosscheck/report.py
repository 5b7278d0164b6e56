"""The cross-check report: both NLPs beside the shooting result, and its JSON document.

JSON numbers joints from 1; the keys are those of docs/DESIGN.md section 3 (``T_shooting``,
``T_nlp_fixed``, ``T_free`` and the solver stats). Figures are in :mod:`dyngen.report`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from .._json import jsonable
from .free import ControlSwitches
from .ipopt import NlpResult

__all__ = ["CrosscheckReport", "relative_difference"]


def relative_difference(value: float | None, reference: float | None) -> float | None:
    """(value - reference) / reference; None when either is missing, and 0.0 when both are
    exactly 0 (a task with no motion: both routes give T = 0)."""
    if value is None or reference is None:
        return None
    if reference == 0.0:
        return 0.0 if value == 0.0 else None
    return (value - reference) / reference


@dataclass(frozen=True)
class CrosscheckReport:
    """Both cross-checks of one P-control.

    ``T_shooting``: the P-control's T from the simulation (None without a P-control);
    ``fixed``: the fixed-structure NLP with free start and switching values (None with
    ``fixed_reason``); ``fixed_start``: the same with the start values fixed;
    ``rel_diff_fixed`` = (T_fixed - T_shooting) / T_shooting; ``gap_free_percent`` =
    100 (T_P0 - T_free) / T_P0 with T_P0 = T_shooting; ``control_switches`` of the free
    optimum. With no moving joint every T is 0 and the differences are 0.
    """

    model: str
    T_shooting: float | None
    fixed: NlpResult | None
    free: NlpResult | None
    fixed_reason: str | None
    rel_diff_fixed: float | None
    gap_free_percent: float | None
    control_switches: tuple[ControlSwitches, ...]
    fixed_start: NlpResult | None = None
    rel_diff_fixed_start: float | None = None

    @property
    def T_nlp_fixed(self) -> float | None:
        return None if self.fixed is None else self.fixed.T

    @property
    def T_free(self) -> float | None:
        return None if self.free is None else self.free.T

    def to_dict(self) -> dict[str, Any]:
        """The JSON document (joints from 1)."""
        d: dict[str, Any] = {
            "model": self.model,
            "T_shooting": self.T_shooting,
            "T_nlp_fixed": self.T_nlp_fixed,
            "T_free": self.T_free,
            "rel_diff_fixed": self.rel_diff_fixed,
            "gap_free_percent": self.gap_free_percent,
            "fixed": None if self.fixed is None else self.fixed.stats(),
            "free": None if self.free is None else self.free.stats(),
            "control_switches": [c.to_dict() for c in self.control_switches],
        }
        if self.fixed is not None and self.fixed.event_values:
            d["fixed"]["events"] = [{"joint": j + 1, "kind": k, "value": v}
                                    for j, k, v in self.fixed.event_values]
        if self.fixed_start is not None:
            d["T_nlp_fixed_start"] = self.fixed_start.T
            d["rel_diff_fixed_start"] = self.rel_diff_fixed_start
            d["fixed_start"] = self.fixed_start.stats()
        for key, res in (("fixed", self.fixed), ("fixed_start", self.fixed_start)):
            if res is not None and d.get(key) is not None:
                d[key]["sequence"] = [{"joint": j + 1, "kind": k} for j, k in res.sequence]
                d[key]["swaps"] = res.swaps
        if self.fixed_reason is not None:
            d["reason"] = self.fixed_reason
        return d

    def to_json(self, **kwargs: Any) -> str:
        return json.dumps(jsonable(self.to_dict()), **kwargs)
