"""The paper's Table 1 (polar model, eq. 10), recomputed beside the printed values.

Each row fixes an order and a start value; the paper gives its switching values q^s
(solved to eps = 0.01 by bisection), the reached F and T. We solve the same row to 1e-10
by Newton, and also replay the paper's own q^s through our simulator, which tells whether
the printed numbers are consistent with eq. (10).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .shoot import ShootConfig, ShootingResult, shoot
from .simulate import PControl, SimulationResult, Simulator
from .synthesize import SynthesisConfig, SynthesisResult, synthesize

T_TOLERANCE = 0.01  # relative agreement of T asked of every row (1 %)


@dataclass(frozen=True)
class PaperRow:
    """One printed row: order (1-based as printed), start value, q^s, F, T (s)."""

    no: int
    order: tuple[int, ...]
    start: float
    switch: tuple[float, float]
    final: tuple[float, float]
    T: float


TABLE1 = (
    PaperRow(1, (1, 2), 0.000, (1.150, 0.325), (1.998, 1.009), 2.796),
    PaperRow(2, (2, 1), 1.000, (1.000, 0.500), (2.000, 1.000), 4.295),
    PaperRow(3, (1, 2), 2.000, (1.000, 0.500), (2.000, 1.000), 3.232),
    PaperRow(4, (1, 2), 0.655, (1.237, 0.213), (1.991, 1.002), 2.228),
    PaperRow(5, (1, 2), 1.114, (1.120, 0.365), (2.001, 1.000), 2.180),
    PaperRow(6, (1, 2), 0.912, (1.182, 0.294), (2.003, 1.006), 2.155),
    PaperRow(7, (1, 2), 1.011, (1.151, 0.326), (2.002, 0.998), 2.121),
)
PAPER_BEST_T = min(r.T for r in TABLE1)


@dataclass(frozen=True)
class RowComparison:
    """Our solution of one row, the replay of the paper's q^s, and the verdict."""

    paper: PaperRow
    ours: ShootingResult
    replay: SimulationResult
    T_rel_diff: float
    consistent: bool
    note: str


@dataclass(frozen=True)
class Table1Result:
    rows: tuple[RowComparison, ...]
    optimum: SynthesisResult


def _note(row: PaperRow, ours: ShootingResult, replay: SimulationResult, eps: np.ndarray,
          bounds) -> tuple[bool, str]:
    """Is the printed row consistent with eq. (10)? Explain when it is not."""
    replay_miss = np.abs(replay.final - np.asarray(row.final))
    notes = []
    consistent = True
    if np.any(replay_miss > eps):
        consistent = False
        notes.append("the paper's q^s, simulated with eq. (10), reach F = "
                     f"({replay.final[0]:.3f}, {replay.final[1]:.3f}), not the printed "
                     f"({row.final[0]:.3f}, {row.final[1]:.3f})")
    switch_start = row.order == (1, 2) and row.switch[0] < row.start < 2.0
    if switch_start:
        notes.append(f"joint 2 starts at q1 = {row.start:.3f}, after joint 1 switches at "
                     f"q^s_1 = {row.switch[0]:.3f}, i.e. while joint 1 decelerates")
    if ours.simulation is not None and not ours.simulation.holding_within_bounds:
        bound = np.minimum(np.abs(bounds.upper), np.abs(bounds.lower))
        worst = ", ".join(f"joint {i + 1} needs {v:.1f} (bound {b:g})"
                          for i, (v, b) in enumerate(zip(ours.simulation.holding_max, bound)) if v > b)
        notes.append(f"consistent with eq. (10), but a held joint's force leaves its bounds ({worst}); "
                     "the paper does not consider holding forces: infeasible as a P-control here")
    if abs(ours.T - row.T) / row.T > T_TOLERANCE:
        consistent = False
        notes.append(f"T differs by {100 * (ours.T - row.T) / row.T:+.2f} % from the printed value")
    if not notes:
        notes.append("consistent with eq. (10) within the paper's eps = 0.01")
    return consistent, "; ".join(notes)


def recompute_table1(compiled, *, shoot_config: ShootConfig = ShootConfig(),
                     synthesis_config: SynthesisConfig = SynthesisConfig()) -> Table1Result:
    """Recompute every row of Table 1 and the P0 optimum on the ``polar`` model."""
    sim = Simulator(compiled, shoot_config.simulate)
    eps = np.asarray(compiled.model.task.tolerance)
    rows = []
    for row in TABLE1:
        order = tuple(k - 1 for k in row.order)
        ours = shoot(compiled, order, (row.start,), config=shoot_config, simulator=sim)
        replay = sim.run(PControl(order, (row.start,), row.switch))
        consistent, note = _note(row, ours, replay, eps, compiled.model.bounds)
        rows.append(RowComparison(paper=row, ours=ours, replay=replay, T_rel_diff=(ours.T - row.T) / row.T,
                                  consistent=consistent, note=note))
    optimum = synthesize(compiled, config=synthesis_config)
    return Table1Result(rows=tuple(rows), optimum=optimum)
