"""jinja2 environment for the C templates shipped with dyngen.

Templates are named ``<OUT>.<ext>.jinja``; the UPPERCASE stem ``MODEL`` is replaced by the
model name in the output file name. The directory is found next to the installed package
(``dyngen/templates`` in a wheel) or at the top of a source checkout (``templates/``).
"""
from __future__ import annotations

import functools
import logging
from pathlib import Path

import jinja2

from .errors import CodegenError

logger = logging.getLogger(__name__)


def _template_dir() -> Path:
    here = Path(__file__).resolve().parent
    for candidate in (here / "templates", here.parent / "templates"):
        if (candidate / "c").is_dir():
            return candidate
    raise CodegenError("dyngen's templates are missing: reinstall the package")


TEMPLATE_DIR = _template_dir()


def _raise(message: str):
    raise CodegenError(message)


@functools.lru_cache(maxsize=None)
def environment() -> jinja2.Environment:
    """The (cached) jinja2 environment: strict undefined, trimmed blocks."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATE_DIR)),
                             undefined=jinja2.StrictUndefined, trim_blocks=True,
                             lstrip_blocks=True, keep_trailing_newline=True)
    env.globals["raise"] = _raise
    return env


def render_template(template_name: str, context: dict) -> str:
    """Render ``template_name`` (relative to TEMPLATE_DIR) with ``context``."""
    logger.debug("rendering %s", template_name)
    try:
        return environment().get_template(template_name).render(template_name=template_name, **context)
    except CodegenError:
        raise
    except jinja2.TemplateError as exc:
        raise CodegenError(f"template {template_name}: {exc}") from exc


def output_name(template_name: str, model_name: str) -> str:
    """``c/MODEL_casadi.h.jinja`` -> ``polar_casadi.h``; a name without MODEL is kept."""
    return Path(template_name).name.removesuffix(".jinja").replace("MODEL", model_name)
