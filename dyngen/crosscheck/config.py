"""Settings of the cross-check NLPs, validated at construction."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..errors import CrosscheckError

__all__ = ["CrosscheckConfig"]


@dataclass(frozen=True)
class CrosscheckConfig:
    """Settings of both NLPs.

    ``transcription``: the name of the transcription in
    :data:`dyngen.crosscheck.transcription.TRANSCRIPTIONS` (both problems use it).
    ``substeps``: RK4 substeps K per phase of the fixed-structure NLP; ``refine``: solve
    again with 2K substeps to estimate the discretization error. ``intervals``: control
    intervals N of the free NLP, ``free_substeps``: RK4 substeps per interval;
    ``free_refine``: also solve with N/2 intervals, |T_{N/2} - T_N| estimates the error.
    ``event_time_tol``: events closer than this (s) to t = 0 define the initial modes.
    ``solve_fixed_start``: also solve the fixed-structure NLP with the start values fixed
    to the P-control's (the shooting equation; its T should equal the shooting T).
    ``tol``/``max_iter``/``print_level``/``ipopt_options``: passed to IPOPT.
    ``bang_tol``: relative distance to a bound counted as "at the bound" (control analysis).

    Raises
    ------
    CrosscheckError
        When a count or tolerance is out of range (every problem in one message).
    """

    substeps: int = 40
    refine: bool = True
    intervals: int = 200
    free_substeps: int = 2
    free: bool = True
    free_refine: bool = True
    solve_fixed_start: bool = True
    holding_constraints: bool = True
    event_time_tol: float = 1e-9
    tol: float = 1e-10
    max_iter: int = 3000
    print_level: int = 0
    max_swaps: int = 6
    swap_window: float = 0.02
    ipopt_options: Mapping[str, Any] = field(default_factory=dict)
    bang_tol: float = 0.02
    transcription: str = "multiple-shooting-rk4"

    def __post_init__(self) -> None:
        from .transcription import TRANSCRIPTIONS

        problems = [f"`{k}` must be an integer >= {lo}, got {getattr(self, k)!r}"
                    for k, lo in (("substeps", 1), ("intervals", 2), ("free_substeps", 1),
                                  ("max_iter", 1), ("max_swaps", 0))
                    if not (isinstance(getattr(self, k), int) and getattr(self, k) >= lo)]
        problems += [f"`{k}` must be a finite number > 0, got {getattr(self, k)!r}"
                     for k in ("tol", "event_time_tol", "swap_window", "bang_tol")
                     if not (isinstance(getattr(self, k), (int, float))
                             and 0 < getattr(self, k) < math.inf)]
        if self.transcription not in TRANSCRIPTIONS:
            problems.append(f"`transcription` must be one of {', '.join(sorted(TRANSCRIPTIONS))}, "
                            f"got {self.transcription!r}")
        if problems:
            raise CrosscheckError("; ".join(problems))
