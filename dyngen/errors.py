"""Exception tree of dyngen.

Input-validation errors also subclass :class:`ValueError`. Every message is one line that
names the file or field and the offending value, so the CLI can print it as it is.
"""
from __future__ import annotations


class DyngenError(Exception):
    """Base class of all dyngen errors."""


class ModelError(DyngenError, ValueError):
    """A model description is invalid (file, field and problem in the message)."""


class DerivationError(DyngenError):
    """The equations of motion could not be derived."""


class CodegenError(DyngenError):
    """Code generation (CasADi or jinja) failed."""


class CompileError(DyngenError):
    """The C compiler failed; carries the command line and the tail of stderr."""

    def __init__(self, message: str, command: list[str] | None = None, stderr: str = ""):
        super().__init__(message)
        self.command = command or []
        self.stderr = stderr


class SimulationError(DyngenError, ValueError):
    """Invalid input to a P-control simulation (order, start or switch values)."""


class ShootingError(DyngenError, ValueError):
    """Invalid input to the shooting solve."""


class CrosscheckError(DyngenError):
    """The cross-check NLP could not be built."""
