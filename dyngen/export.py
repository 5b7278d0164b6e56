"""Export a P-control as a dependency-free C controller (the paper's section 4 end use).

A P-control is a few thresholds on measured positions: a start value per joint after the first
and a switching value per joint. :func:`export_controller` writes ``<model>_pcontrol.h`` and
``<model>_pcontrol.c`` (C99, no allocation, only ``<math.h>``) plus the model's CasADi-generated
held dynamics (``<model>_pcontrol_dynamics.c/.h``, one function), from which the controller
takes the holding forces of the joints that wait or have stopped. Every C name is prefixed with the model name, so the
controllers of two models link side by side.

The law is documented in the generated header and in docs/DESIGN.md ("Exported controller").
Joint indices are 0-based in this module.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import DyngenError

logger = logging.getLogger(__name__)

#: Default bandwidth of the hold correction (rad/s): kp = M_ii(q0) w^2, kd = 2 M_ii(q0) w.
HOLD_BANDWIDTH = 30.0
TEMPLATES = ("c/MODEL_pcontrol.h.jinja", "c/MODEL_pcontrol.c.jinja")


class ExportError(DyngenError, ValueError):
    """The control cannot be exported (it does not simulate to rest, bad output directory)."""


@dataclass(frozen=True)
class ControllerSpec:
    """Everything the exported controller fixes as constants.

    ``order``, ``start_values`` and ``switch_values`` are the P-control (0-based joints;
    p in units of the previous joint's coordinate, q^s in units of each joint's coordinate).
    ``T`` (s) and ``final`` (F) are the predicted P0 motion; ``t_start``, ``t_switch`` and
    ``t_stop`` the predicted event times of each joint (s, -1 for a joint with zero travel).
    ``kp``, ``kd`` are the default hold gains (N m/rad, N m s/rad or N/m, N s/m).
    """

    model_name: str
    order: tuple[int, ...]
    start_values: tuple[float, ...]
    switch_values: tuple[float, ...]
    T: float
    final: tuple[float, ...]
    t_start: tuple[float, ...]
    t_switch: tuple[float, ...]
    t_stop: tuple[float, ...]
    kp: tuple[float, ...]
    kd: tuple[float, ...]

    @property
    def control(self):
        from .simulate import PControl

        return PControl(self.order, self.start_values, self.switch_values)


@dataclass(frozen=True)
class ExportResult:
    """Files written by :func:`export_controller` (paths in write order) and the spec."""

    directory: Path
    files: tuple[Path, ...]
    spec: ControllerSpec


def controller_spec(compiled, control, *, simulate_config=None,
                    bandwidth: float = HOLD_BANDWIDTH) -> ControllerSpec:
    """Simulate ``control`` (the prediction) and fix the constants of its controller.

    Raises
    ------
    ExportError
        The control does not bring every joint to rest (its status names why).
    """
    from .simulate import SimulateConfig, Simulator

    if not (math.isfinite(bandwidth) and bandwidth > 0):
        raise ExportError(f"`bandwidth` must be a finite number > 0 (rad/s), got {bandwidth!r}")
    model = compiled.model
    result = Simulator(compiled, simulate_config or SimulateConfig()).run(control)
    if not result.success:
        raise ExportError(f"{model.name}: the control does not reach rest ({result.status.name.lower()}: "
                          f"{result.message}); export a control that simulates successfully")
    n = model.n
    times = {kind: [-1.0] * n for kind in ("start", "switch", "stop")}
    for e in result.events:
        if times[e.kind][e.joint] < 0:
            times[e.kind][e.joint] = float(e.t)
    diag = np.diag(np.atleast_2d(compiled.native("mass_matrix")(list(model.task.start))))
    kp = tuple(float(m * bandwidth ** 2) for m in diag)
    kd = tuple(float(2.0 * m * bandwidth) for m in diag)
    return ControllerSpec(model_name=model.name, order=tuple(int(k) for k in control.order),
                          start_values=tuple(float(v) for v in control.start_values),
                          switch_values=tuple(float(v) for v in control.switch_values),
                          T=float(result.T), final=tuple(float(v) for v in result.final),
                          t_start=tuple(times["start"]), t_switch=tuple(times["switch"]),
                          t_stop=tuple(times["stop"]), kp=kp, kd=kd)


def _literal(value: float) -> str:
    """A C double literal that reads back to exactly ``value``."""
    text = repr(float(value))
    return text if any(c in text for c in ".e") else text + ".0"


def controller_sources(compiled, spec: ControllerSpec) -> dict[str, str]:
    """File name -> text of the controller and the generated dynamics it includes."""
    from ._templating import output_name, render_template

    model = compiled.model
    held = held_dynamics = controller_held_dynamics(compiled)
    kinds = model.joint_kinds or ("revolute",) * model.n
    units = {"revolute": ("rad", "N m"), "prismatic": ("m", "N")}
    q0, qf = model.task.start, model.task.target
    signs = np.sign(np.asarray(qf) - np.asarray(q0))
    joints = [{"index": i, "name": c, "kind": kinds[i], "unit": units[kinds[i]][0],
               "force_unit": units[kinds[i]][1], "q0": _literal(q0[i]), "qf": _literal(qf[i]),
               "switch": _literal(spec.switch_values[i]), "lower": _literal(model.bounds.lower[i]),
               "upper": _literal(model.bounds.upper[i]), "moving": bool(signs[i] != 0)}
              for i, c in enumerate(model.coordinates)]
    lit = lambda values: [_literal(v) for v in values]  # noqa: E731
    context = {
        "name": model.name, "NAME": model.name.upper(), "n": model.n, "joints": joints,
        "order": list(spec.order), "start_values": lit(spec.start_values),
        "start_len": max(len(spec.start_values), 1),
        "start_literals": lit(spec.start_values) or ["0.0"],
        "switch_literals": lit(spec.switch_values), "q0_literals": lit(q0), "qf_literals": lit(qf),
        "upper_literals": lit(model.bounds.upper), "lower_literals": lit(model.bounds.lower),
        "t_start_literals": lit(spec.t_start), "t_switch_literals": lit(spec.t_switch),
        "t_stop_literals": lit(spec.t_stop), "sign_literals": lit(signs),
        "kp_literals": lit(spec.kp), "kd_literals": lit(spec.kd), "bandwidth": _literal(HOLD_BANDWIDTH),
        "T_predicted": f"{spec.T:.9g}", "held_function": held.name(),
        "sz_iw": int(held.sz_iw()), "sz_w": int(held.sz_w()),
        "casadi_header": f"{model.name}_pcontrol_dynamics.h",
    }
    files = {output_name(t, model.name): render_template(t, context) for t in TEMPLATES}
    files.update(_dynamics_sources(held_dynamics, f"{model.name}_pcontrol_dynamics"))
    return files


def controller_held_dynamics(compiled):
    """The model's held dynamics renamed ``<model>_pcontrol_held_dynamics``, so the controller
    links beside the model's full generated library without a symbol clash."""
    import casadi as ca

    held = compiled.functions.held_dynamics
    inputs = held.sx_in()
    return ca.Function(f"{compiled.model.name}_pcontrol_held_dynamics", inputs, held.call(inputs),
                       [held.name_in(i) for i in range(held.n_in())],
                       [held.name_out(i) for i in range(held.n_out())], {"cse": True})


def _dynamics_sources(function, stem: str) -> dict[str, str]:
    """CasADi's C (``<stem>.c``, ``<stem>.h``) of one function."""
    import tempfile

    import casadi as ca

    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{stem}.c", {"with_header": True, "indent": 2})
        cg.add(function)
        cg.generate(tmp + "/")
        files = {stem + suffix: (Path(tmp) / (stem + suffix)).read_text() for suffix in (".c", ".h")}
    files[stem + ".c"] = _UNUSED_PARAMETERS + files[stem + ".c"]
    return files


# CasADi's calling convention passes work arrays that a small function does not use; this keeps
# the file warning-free under -Wall -Wextra -Werror -pedantic.
_UNUSED_PARAMETERS = ("/* dyngen: CasADi's calling convention has parameters a function may not use. */\n"
                      "#if defined(__GNUC__)\n#pragma GCC diagnostic ignored \"-Wunused-parameter\"\n#endif\n")


def export_controller(compiled, control, output_dir: Path, *, simulate_config=None) -> ExportResult:
    """Write the controller of ``control`` for ``compiled``'s model and task into ``output_dir``.

    Parameters
    ----------
    compiled : CompiledModel
    control : PControl
        Order, start values and switching values (0-based joints), e.g. the P0-control.
    output_dir : Path
        Created if missing; existing files of the same names are replaced.

    Raises
    ------
    ExportError
        The control does not reach rest, or ``output_dir`` cannot be written.
    """
    spec = controller_spec(compiled, control, simulate_config=simulate_config)
    files = controller_sources(compiled, spec)
    output_dir = Path(output_dir)
    written = []
    try:
        output_dir.mkdir(parents=True, exist_ok=True)
        for fname in sorted(files):
            path = output_dir / fname
            path.write_text(files[fname])
            written.append(path)
    except OSError as exc:
        raise ExportError(f"--output {output_dir}: cannot write: {exc.strerror or exc}") from None
    logger.debug("exported %s", [str(p) for p in written])
    return ExportResult(directory=output_dir, files=tuple(written), spec=spec)
