"""dyngen: compiled manipulator dynamics and time-optimal P-control synthesis.

Pipeline (one module per stage, data flowing one way)::

    model -> derive -> codegen -> build -> simulate -> shoot -> synthesize -> crosscheck

Python APIs number joints from 0; the command line and JSON from 1, as the paper does.
The stage verbs live in their modules (``dyngen.derive.derive``, ``dyngen.simulate.simulate``,
``dyngen.shoot.shoot``, ``dyngen.synthesize.synthesize``, ``dyngen.crosscheck.crosscheck``).

``import dyngen`` is cheap: the public names below are imported from their modules on first
use (module ``__getattr__``), so sympy, CasADi, scipy and jinja2 load only when needed.
"""
from __future__ import annotations

import importlib
import logging
from typing import TYPE_CHECKING

__version__ = "0.1.0"

#: public name -> module that defines it
_EXPORTS = {
    "CompileConfig": "build", "CompiledModel": "build", "build_model": "build",
    "EquationsOfMotion": "derive",
    "DyngenError": "errors", "ModelError": "errors",
    "ManipulatorModel": "model", "load_model": "model", "make_model": "model",
    "get_model": "models",
    "ShootConfig": "shoot", "ShootingResult": "shoot",
    "PControl": "simulate", "SimulateConfig": "simulate", "SimulationResult": "simulate",
    "Simulator": "simulate",
    "SynthesisConfig": "synthesize", "SynthesisResult": "synthesize",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'dyngen' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted([*globals(), *_EXPORTS])


if TYPE_CHECKING:  # pragma: no cover
    from .build import CompileConfig, CompiledModel, build_model
    from .derive import EquationsOfMotion
    from .errors import DyngenError, ModelError
    from .model import ManipulatorModel, load_model, make_model
    from .models import get_model
    from .shoot import ShootConfig, ShootingResult
    from .simulate import PControl, SimulateConfig, SimulationResult, Simulator
    from .synthesize import SynthesisConfig, SynthesisResult

logging.getLogger(__name__).addHandler(logging.NullHandler())
