"""Code generation: sympy equations -> CasADi SX functions -> C sources.

CasADi's code generator writes the function bodies (``<model>_casadi.c/.h``); jinja2
templates in ``templates/c/`` write the glue (the P-control simulator, a model header).
Sources are produced in memory as :class:`GeneratedSources` and are byte-deterministic,
so the checked-in copies in ``generated/<model>/`` can be compared exactly.
"""
from __future__ import annotations

import hashlib
import json
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from ._templating import TEMPLATE_DIR, output_name, render_template
from .dynamics import Dynamics as EquationsOfMotion
from .dynamics import casadi_functions, closed_form_functions  # noqa: F401 (re-exported)
from .errors import CodegenError
from .functions import ModelFunctions
from .translate import sympy_to_casadi  # noqa: F401 (re-exported)
from .pcontrol.abi import abi_context
from .pcontrol.integrators import DEFAULT_METHOD, INTEGRATORS

GENERATOR_VERSION = "2"  # bump when the generated code changes for the same model
#: Per-model templates (sizes and function names only, never the task).
TEMPLATES = ("c/dyngen_model.h.jinja",)
#: The static P-control driver, copied as it is into every build.
DRIVER = "c/dyngen_pcontrol.c"
#: Static sources built with the driver: the shooting solver (one call per solve).
STATIC_SOURCES = (DRIVER, "c/dyngen_shoot.c")

@dataclass(frozen=True)
class GeneratedSources:
    """C sources of one model, in memory: file name -> text.

    ``files`` are the model's own (CasADi code, ``dyngen_model.h``, manifest; checked in
    under ``generated/<model>/``); ``runtime`` the model-independent simulator sources (the
    static driver and the headers rendered from Python tables, :func:`runtime_sources`).
    """

    name: str
    files: dict[str, str]
    casadi_version: str
    seconds: float
    runtime: dict[str, str] = field(default_factory=dict)

    def _all(self) -> dict[str, str]:
        return {**self.runtime, **self.files}

    @property
    def content_hash(self) -> str:
        """sha256 over file names and contents (identifies the generated code; the build
        cache is keyed by the model instead, see :mod:`dyngen.cache`)."""
        h = hashlib.sha256()
        every = self._all()
        for fname in sorted(every):
            h.update(fname.encode() + b"\0" + every[fname].encode() + b"\0")
        return h.hexdigest()

    def write(self, directory: Path, runtime: bool = True) -> list[Path]:
        """Write the files into ``directory`` (created), with the runtime sources unless
        ``runtime`` is False (the golden copy); returns the paths."""
        directory.mkdir(parents=True, exist_ok=True)
        paths = []
        every = self._all() if runtime else self.files
        for fname in sorted(every):
            path = directory / fname
            path.write_text(every[fname])
            paths.append(path)
        return paths

    @property
    def c_files(self) -> list[str]:
        return sorted(f for f in self._all() if f.endswith(".c"))


def generate(eom: EquationsOfMotion, functions: ModelFunctions) -> GeneratedSources:
    """Generate the C sources of a model (CasADi bodies + rendered templates)."""
    t0 = time.perf_counter()
    name = eom.model.name
    files: dict[str, str] = {}
    stem = f"{name}_casadi"
    with tempfile.TemporaryDirectory() as tmp:
        try:
            cg = ca.CodeGenerator(f"{stem}.c", {"with_header": True, "indent": 2})
            for f in functions.all():
                cg.add(f)
            cg.generate(tmp + "/")
        except RuntimeError as exc:
            raise CodegenError(f"CasADi code generation failed for {name}: {exc}") from exc
        for suffix in (".c", ".h"):
            files[stem + suffix] = (Path(tmp) / (stem + suffix)).read_text()
    context = _template_context(eom, functions)
    for template in TEMPLATES:
        files[output_name(template, name)] = render_template(template, context)
    files["manifest.json"] = json.dumps(_manifest(eom, functions), indent=2, sort_keys=True) + "\n"
    return GeneratedSources(name=name, files=files, casadi_version=ca.__version__,
                            seconds=time.perf_counter() - t0, runtime=runtime_sources())


def runtime_sources(method: str = DEFAULT_METHOD) -> dict[str, str]:
    """The model-independent simulator sources: the ABI header and the integrator header,
    rendered from the Python tables of :mod:`dyngen.pcontrol`, and the static driver and
    shooting solver."""
    integrator = INTEGRATORS[method]
    return {
        "dyngen_abi.h": render_template("c/dyngen_abi.h.jinja", abi_context()),
        "dyngen_integrator.h": render_template(integrator.template, integrator.context()),
        **{Path(f).name: (TEMPLATE_DIR / f).read_text() for f in STATIC_SOURCES},
    }


def _template_context(eom: EquationsOfMotion, functions: ModelFunctions) -> dict:
    """Context of the per-model templates: sizes and function names (no task, no bounds)."""
    model = eom.model
    prefix = f"{model.name}_"
    return {
        "name": model.name,
        "n": eom.n,
        "coordinates": list(model.coordinates),
        "casadi_header": f"{model.name}_casadi.h",
        "held_function": functions.held_dynamics.name(),
        "mass_function": functions.mass_matrix.name(),
        "functions": [{"name": f.name(), "macro": f.name().removeprefix(prefix).upper(),
                       "sz_arg": int(f.sz_arg()), "sz_res": int(f.sz_res()),
                       "sz_iw": int(f.sz_iw()), "sz_w": int(f.sz_w())} for f in functions.all()],
    }


def _manifest(eom: EquationsOfMotion, functions: ModelFunctions) -> dict:
    return {
        "model": eom.model.name,
        "n": eom.n,
        "coordinates": list(eom.model.coordinates),
        "method": eom.method,
        "dynamics_form": functions.form,
        "casadi_version": ca.__version__,
        "generator_version": GENERATOR_VERSION,
        "functions": {f.name(): {"inputs": [f.name_in(i) for i in range(f.n_in())],
                                 "outputs": [f.name_out(i) for i in range(f.n_out())],
                                 "instructions": int(f.n_instructions())}
                      for f in functions.all()},
    }
