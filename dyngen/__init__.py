"""dyngen: compiled manipulator dynamics and time-optimal P-control synthesis.

Pipeline (one module per stage, data flowing one way)::

    model -> derive -> codegen -> build -> simulate -> shoot -> synthesize -> crosscheck

Python APIs number joints from 0; the command line and JSON from 1, as the paper does.
The stage verbs live in their modules (``dyngen.derive.derive``, ``dyngen.simulate.simulate``,
``dyngen.shoot.shoot``, ``dyngen.synthesize.synthesize``, ``dyngen.crosscheck.crosscheck``).
"""
from __future__ import annotations

import logging

from .build import CompileConfig as CompileConfig
from .build import CompiledModel as CompiledModel
from .build import build_model as build_model
from .derive import EquationsOfMotion as EquationsOfMotion
from .errors import DyngenError as DyngenError
from .errors import ModelError as ModelError
from .model import ManipulatorModel as ManipulatorModel
from .model import load_model as load_model
from .model import make_model as make_model
from .models import get_model as get_model
from .shoot import ShootConfig as ShootConfig
from .shoot import ShootingResult as ShootingResult
from .simulate import PControl as PControl
from .simulate import SimulateConfig as SimulateConfig
from .simulate import SimulationResult as SimulationResult
from .simulate import Simulator as Simulator
from .synthesize import SynthesisConfig as SynthesisConfig
from .synthesize import SynthesisResult as SynthesisResult

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())
