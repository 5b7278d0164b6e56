"""The P-control of the paper's section 2, held once (DESIGN.md section 2).

- :mod:`~dyngen.pcontrol.types`: :class:`PControl`, :class:`Mode`, :class:`EventKind`,
  :class:`Event`, :class:`SimulationStatus`, :class:`SimulationResult`, :class:`FinalState`;
- :mod:`~dyngen.pcontrol.semantics`: moving joints, valid orders, relay forces and the one
  validator of a control;
- :mod:`~dyngen.pcontrol.events`: pure event helpers (armed events, sign changes, the
  earliest event on an interpolant);
- :mod:`~dyngen.pcontrol.backend`: the simulator protocol, :class:`SimulateConfig` and the
  registry of backends;
- :mod:`~dyngen.pcontrol.abi` and :mod:`~dyngen.pcontrol.integrators`: the Python tables
  the C simulator is generated from.

Joint indices are 0-based.
"""
from .backend import BACKENDS as BACKENDS
from .backend import SimulateConfig as SimulateConfig
from .backend import Simulator as Simulator
from .semantics import API_NAMES as API_NAMES
from .semantics import ControlNames as ControlNames
from .semantics import moving_argument as moving_argument
from .semantics import moving_joints as moving_joints
from .semantics import orders as orders
from .semantics import relay_force as relay_force
from .semantics import relay_forces as relay_forces
from .semantics import signs as signs
from .semantics import validate_control as validate_control
from .types import COMPLETE as COMPLETE
from .types import PIVOT_RATIO_MIN as PIVOT_RATIO_MIN
from .types import STATUS_CODES as STATUS_CODES
from .types import Event as Event
from .types import EventKind as EventKind
from .types import FinalState as FinalState
from .types import Mode as Mode
from .types import PControl as PControl
from .types import SimulationResult as SimulationResult
from .types import SimulationStatus as SimulationStatus
from .types import Trajectory as Trajectory
