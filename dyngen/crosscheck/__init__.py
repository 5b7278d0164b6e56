"""Cross-check of the P-control synthesis by direct optimization (CasADi + IPOPT).

Two NLPs, independent of the shooting route of eq. (8), both built on one transcription:

- :mod:`.structure`: the switching structure of a P-control (modes per phase, events).
- :mod:`.transcription`: how a segment of the motion becomes NLP expressions; the
  contract is :class:`~.transcription.AbstractTranscription`, and
  :class:`~.transcription.MultipleShootingRK4` is the first implementation. A direct
  collocation transcription goes there too: a subclass and one entry in
  ``TRANSCRIPTIONS``; both problems take it through ``CrosscheckConfig.transcription``.
- :mod:`.fixed`: the fixed-switching-structure NLP (the best P-control with the event
  sequence; with start values fixed, the shooting equation).
- :mod:`.free`: the free time-optimal NLP (a lower bound for every P-control) and the
  switching analysis of its controls.
- :mod:`.ipopt`: IPOPT options, one solve, :class:`NlpStatus` and :class:`NlpResult`.
- :mod:`.report`: :class:`CrosscheckReport` and its JSON; :mod:`.check`: :func:`crosscheck`.
  The figure is :func:`dyngen.report.plot_crosscheck`.

Joints are 0-based in Python; the JSON report numbers them from 1.
"""
from __future__ import annotations

from ..report import plot_crosscheck as plot_crosscheck
from .check import crosscheck as crosscheck
from .config import CrosscheckConfig as CrosscheckConfig
from .fixed import solve_fixed_structure as solve_fixed_structure
from .free import ControlSwitches as ControlSwitches
from .free import control_switches as control_switches
from .free import solve_free as solve_free
from .ipopt import NlpResult as NlpResult
from .ipopt import NlpStatus as NlpStatus
from .report import CrosscheckReport as CrosscheckReport
from .structure import HELD as HELD
from .structure import REGIME_I as REGIME_I
from .structure import REGIME_II as REGIME_II
from .structure import Phase as Phase
from .structure import SwitchingStructure as SwitchingStructure
from .structure import structure_from_events as structure_from_events
from .transcription import AbstractTranscription as AbstractTranscription
from .transcription import MultipleShootingRK4 as MultipleShootingRK4

__all__ = [
    "CrosscheckConfig",
    "HELD",
    "REGIME_I",
    "REGIME_II",
    "Phase",
    "SwitchingStructure",
    "NlpResult",
    "NlpStatus",
    "ControlSwitches",
    "CrosscheckReport",
    "AbstractTranscription",
    "MultipleShootingRK4",
    "structure_from_events",
    "solve_fixed_structure",
    "solve_free",
    "control_switches",
    "crosscheck",
    "plot_crosscheck",
]
