"""The validated input spec of a manipulator: coordinates, parameters, energies or equations,
actuator bounds, task and position limits.

Conventions: coordinates are named strings (``q1``); their velocities are the symbols
``<name>_dot``. Joints are 0-based in Python APIs, 1-based in the CLI and JSON. Units are SI
(rad or m for coordinates, N m or N for forces).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Mapping

import numpy as np
import sympy as sp

if TYPE_CHECKING:
    from .bodytree import BodyTree


@dataclass(frozen=True)
class ActuatorBounds:
    """Force/torque bounds per joint: ``lower`` = R^d < ``upper`` = R^a (N m or N)."""

    upper: tuple[float, ...]
    lower: tuple[float, ...]


@dataclass(frozen=True)
class Task:
    """Point-to-point task at rest: q^0 -> q^f (eqs. 2-3), tolerance eps of eq. (9)."""

    start: tuple[float, ...]
    target: tuple[float, ...]
    tolerance: tuple[float, ...]

    @property
    def signs(self) -> np.ndarray:
        """sign_i = sign(q^f_i - q^0_i) (eq. 4); 0 for a joint with zero travel."""
        return np.sign(np.asarray(self.target) - np.asarray(self.start))


@dataclass(frozen=True)
class PositionLimits:
    """Position bounds per coordinate (rad or m); ``inf`` where a side is unbounded."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]


@dataclass(frozen=True)
class SerialLink:
    """One link of a serial arm in standard Denavit-Hartenberg convention.

    The joint variable adds to ``theta`` (revolute) or ``d`` (prismatic). ``com`` is the
    centre of mass in the link frame (m), ``inertia`` the 3x3 inertia tensor about the
    centre of mass in the link frame (kg m^2), ``mass`` in kg.
    """

    joint: str  # "revolute" | "prismatic"
    a: float
    alpha: float
    d: float
    theta: float
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[tuple[float, float, float], ...]
    motor_inertia: float = 0.0  # reflected rotor inertia G^2 Jm added to M_ii (kg m^2)


@dataclass(frozen=True)
class SerialArm:
    """A serial arm from a DH table; gravity vector in the base frame (m/s^2)."""

    links: tuple[SerialLink, ...]
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    convention: str = "standard"  # "standard" | "modified" DH


@dataclass(frozen=True)
class ManipulatorModel:
    """A manipulator: exactly one of (``kinetic``), (``mass_matrix``, ``bias``),
    (``serial_arm``) or (``body_tree``, e.g. from a URDF) describes the dynamics.

    ``kinetic``/``potential`` are sympy expressions in the coordinate symbols, velocity
    symbols ``<q>_dot`` and parameter symbols; ``generalized_forces`` are non-conservative
    forces Q (e.g. viscous friction ``-b*q1_dot``) so that M qddot + N = R with
    N = (dM/dt) qdot - dT/dq + dV/dq - Q.
    """

    name: str
    coordinates: tuple[str, ...]
    parameters: Mapping[str, float]
    bounds: ActuatorBounds
    task: Task
    kinetic: sp.Expr | None = None
    potential: sp.Expr | None = None
    generalized_forces: tuple[sp.Expr, ...] | None = None
    mass_matrix: sp.Matrix | None = None
    bias: tuple[sp.Expr, ...] | None = None
    serial_arm: SerialArm | None = None
    body_tree: "BodyTree | None" = None
    limits: PositionLimits | None = None
    joint_types: tuple[str, ...] | None = None
    description: str = ""
    source: str = "<python>"

    @property
    def joint_kinds(self) -> tuple[str, ...] | None:
        """``revolute``/``prismatic`` per coordinate (given, or from the DH table); None if unknown."""
        if self.joint_types is not None:
            return self.joint_types
        if self.serial_arm is not None:
            return tuple(link.joint for link in self.serial_arm.links)
        if self.body_tree is not None:
            return tuple(b.joint for b in self.body_tree.bodies)
        return None

    @property
    def static_friction(self) -> tuple[float, ...]:
        """Coulomb friction per coordinate (N m or N): at rest it holds a joint up to this force
        (docs/DESIGN.md, "Joint friction"); 0 where the model has none."""
        if self.body_tree is not None:
            return tuple(float(b.friction) for b in self.body_tree.bodies)
        return (0.0,) * self.n

    @property
    def tree(self) -> "BodyTree | None":
        """The body tree of a DH table or URDF model (:mod:`dyngen.bodytree`); None otherwise."""
        if self.body_tree is not None:
            return self.body_tree
        if self.serial_arm is not None:
            from .bodytree import from_serial_arm

            return from_serial_arm(self.serial_arm)
        return None

    @property
    def n(self) -> int:
        """Number of degrees of freedom."""
        return len(self.coordinates)

    @property
    def q(self) -> tuple[sp.Symbol, ...]:
        """Coordinate symbols."""
        return tuple(sp.Symbol(c, real=True) for c in self.coordinates)

    @property
    def u(self) -> tuple[sp.Symbol, ...]:
        """Velocity symbols ``<q>_dot``."""
        return tuple(sp.Symbol(f"{c}_dot", real=True) for c in self.coordinates)

    @property
    def parameter_symbols(self) -> dict[sp.Symbol, float]:
        """Parameter symbol -> value."""
        return {sp.Symbol(k, real=True): float(v) for k, v in self.parameters.items()}


# --------------------------------------------------------------------------------------
# Construction from Python and from TOML
# --------------------------------------------------------------------------------------

def _names(coordinates: tuple[str, ...], parameters: Mapping[str, float]) -> dict[str, sp.Symbol]:
    """Name -> symbol for every name an expression may use."""
    names = {c: sp.Symbol(c, real=True) for c in coordinates}
    names.update({f"{c}_dot": sp.Symbol(f"{c}_dot", real=True) for c in coordinates})
    names.update({p: sp.Symbol(p, real=True) for p in parameters})
    return names


def _short(value: object, limit: int = 200) -> str:
    """``repr`` of a value for a message, at most about ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"


def _as_floats(value: object, field_name: str, n: int | None, problems: list[str]) -> tuple[float, ...]:
    """Validate a list of finite numbers (of length n when given)."""
    if not isinstance(value, (list, tuple)) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        problems.append(f"{field_name}: expected a list of numbers, got {_short(value)}")
        return ()
    values = tuple(float(v) for v in value)
    if not all(np.isfinite(values)):
        problems.append(f"{field_name}: values must be finite, got {_short(list(values))}")
    if n is not None and len(values) != n:
        problems.append(f"{field_name}: expected {n} values (one per coordinate), got {len(values)}")
    return values


def _limit_floats(value: object, field_name: str, n: int, problems: list[str]) -> tuple[float, ...]:
    """Position limits: numbers, ``inf``/``-inf`` (TOML literals or strings) for an unbounded side."""
    if isinstance(value, (list, tuple)):
        value = [float(v) if isinstance(v, str) and v.strip() in ("inf", "+inf", "-inf") else v for v in value]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) and not np.isnan(v) for v in value):
            if len(value) != n:
                problems.append(f"{field_name}: expected {n} values (one per coordinate), got {len(value)}")
            return tuple(float(v) for v in value)
    problems.append(f"{field_name}: expected a list of numbers or inf/-inf, got {value!r}")
    return ()


def validate_model(model: ManipulatorModel) -> None:
    """Check the model's consistency; raise one :class:`ModelError` listing every problem."""
    from .errors import ModelError

    problems = name_problems(model.name, model.coordinates, model.parameters)
    if problems:  # the checks below assume valid names
        raise ModelError(f"{model.source}: " + "; ".join(problems))
    n = model.n
    for k, v in model.parameters.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v):
            problems.append(f"[parameters].{k}: expected a finite number, got {v!r}")
    b, t = model.bounds, model.task
    for key, values in (("[actuators].upper", b.upper), ("[actuators].lower", b.lower), ("[task].start", t.start),
                        ("[task].target", t.target), ("[task].tolerance", t.tolerance)):
        if not all(np.isfinite(values)):
            problems.append(f"{key}: values must be finite, got {_short(list(values))}")
    for key, values in (("upper", b.upper), ("lower", b.lower)):
        if len(values) != n:
            problems.append(f"[actuators].{key}: expected {n} values (one per coordinate), got {len(values)}")
    for i, (lo, up) in enumerate(zip(b.lower, b.upper)):
        if not lo < up:
            problems.append(f"[actuators]: joint {i + 1} needs lower < upper (R^d < R^a), got lower={lo}, upper={up}")
    t = model.task
    for key, values in (("start", t.start), ("target", t.target), ("tolerance", t.tolerance)):
        if len(values) != n:
            problems.append(f"[task].{key}: expected {n} values (one per coordinate), got {len(values)}")
    if any(not e > 0 for e in t.tolerance):
        problems.append(f"[task].tolerance: values must be > 0, got {list(t.tolerance)}")
    if model.limits is not None:
        lim = model.limits
        if len(lim.lower) != n or len(lim.upper) != n:
            problems.append(f"[limits]: lower and upper need {n} values each")
        else:
            for i, (lo, up) in enumerate(zip(lim.lower, lim.upper)):
                if not lo < up:
                    problems.append(f"[limits]: coordinate {model.coordinates[i]} needs lower < upper, got {lo}, {up}")
                for key, q in (("start", t.start), ("target", t.target)):
                    if i < len(q) and not lo <= q[i] <= up:
                        problems.append(f"[task].{key}: {model.coordinates[i]} = {q[i]} is outside [limits] [{lo}, {up}]")
    forms = sum(x is not None for x in (model.kinetic, model.mass_matrix, model.serial_arm, model.body_tree))
    if forms != 1:
        problems.append("exactly one of [energy], [equations], [serial_arm] or [urdf] must describe the dynamics"
                        f" (found {forms})")
    if model.body_tree is not None and model.body_tree.n != n:
        problems.append(f"body tree: expected {n} bodies (one per coordinate), got {model.body_tree.n}")
    if model.mass_matrix is not None:
        if model.mass_matrix.shape != (n, n):
            problems.append(f"[equations].mass_matrix: expected {n}x{n}, got {model.mass_matrix.shape[0]}x{model.mass_matrix.shape[1]}")
        if model.bias is None or len(model.bias) != n:
            problems.append(f"[equations].bias: expected {n} expressions")
    if model.generalized_forces is not None and len(model.generalized_forces) != n:
        problems.append(f"[energy].generalized_forces: expected {n} expressions, got {len(model.generalized_forces)}")
    if model.joint_types is not None:
        if len(model.joint_types) != n:
            problems.append(f"[model].joints: expected {n} entries (one per coordinate), got {len(model.joint_types)}")
        bad = [j for j in model.joint_types if j not in ("revolute", "prismatic")]
        if bad:
            problems.append(f"[model].joints: expected 'revolute' or 'prismatic', got {bad}")
    if model.serial_arm is not None and len(model.serial_arm.links) != n:
        problems.append(f"[serial_arm].links: expected {n} links (one per coordinate), got {len(model.serial_arm.links)}")
    allowed = set(_names(model.coordinates, model.parameters).values())
    for label, exprs in _expressions(model):
        unknown = sorted(str(s) for s in exprs.free_symbols if s not in allowed)
        if unknown:
            problems.append(f"{label}: unknown names {_short(unknown)}")
    if problems:
        raise ModelError(f"{model.source}: " + "; ".join(problems))


def name_problems(name: object, coordinates, parameters) -> list[str]:
    """Every problem with the model's names (the rules of :func:`dyngen.expressions.name_problem`).

    Besides each name on its own, a coordinate or parameter must not collide with another
    name or with a derived name: the velocity ``<q>_dot`` of a coordinate (a parameter
    ``q1_dot`` would replace the velocity of ``q1`` in the compiled code). The model name
    becomes C symbols and file names, so it must not start with ``casadi`` or ``dyngen``.
    """
    from .expressions import name_problem

    problems: list[str] = []
    why = name_problem(name)
    if why:
        problems.append(f"[model].name: {why}")
    elif name.lower().startswith(("casadi", "dyngen")):
        problems.append(f"[model].name: {name!r}: names starting with 'casadi' or 'dyngen' are reserved "
                        "for the generated code")
    if not isinstance(coordinates, (list, tuple)):
        return problems + [f"[model].coordinates: expected a list of names, got {coordinates!r}"[:300]]
    if not isinstance(parameters, Mapping):
        return problems + [f"[parameters]: expected a table of name = value, got {type(parameters).__name__}"]
    if not coordinates:
        problems.append("[model].coordinates: at least one coordinate is required")
    for label, names in (("[model].coordinates", coordinates), ("[parameters]", list(parameters))):
        for c in names:
            why = name_problem(c)
            if why:
                problems.append(f"{label}: {why}")
    if problems:
        return problems
    if len(set(coordinates)) != len(coordinates):
        problems.append(f"[model].coordinates: duplicate names in {list(coordinates)}")
    velocities = {f"{c}_dot": c for c in coordinates}
    for c in coordinates:
        if c in velocities:
            problems.append(f"[model].coordinates: {c!r} is the name of the velocity of coordinate "
                            f"{velocities[c]!r}; rename it")
    for p in parameters:
        if p in coordinates:
            problems.append(f"[parameters]: {p!r} is also a coordinate")
        elif p in velocities:
            problems.append(f"[parameters]: {p!r} is the name of the velocity of coordinate "
                            f"{velocities[p]!r}; rename the parameter")
    return problems


def _expressions(model: ManipulatorModel):
    """(field label, expression) pairs of every symbolic field of the model."""
    if model.kinetic is not None:
        yield "[energy].kinetic", sp.sympify(model.kinetic)
    if model.potential is not None:
        yield "[energy].potential", sp.sympify(model.potential)
    for i, e in enumerate(model.generalized_forces or ()):
        yield f"[energy].generalized_forces[{i}]", sp.sympify(e)
    if model.mass_matrix is not None:
        for e in model.mass_matrix:
            yield "[equations].mass_matrix", e
    for i, e in enumerate(model.bias or ()):
        yield f"[equations].bias[{i}]", sp.sympify(e)


def make_model(name: str, coordinates: list[str] | tuple[str, ...], *, parameters: Mapping[str, float] | None = None,
               upper, lower, start, target, tolerance=None, kinetic=None, potential=None,
               generalized_forces=None, mass_matrix=None, bias=None, serial_arm: SerialArm | None = None,
               body_tree=None, limits: tuple[list[float], list[float]] | None = None, joint_types=None,
               description: str = "", source: str = "<python>") -> ManipulatorModel:
    """Build and validate a model from Python values (sympy expressions or strings).

    String expressions are parsed with :func:`dyngen.expressions.parse_expression`.
    ``limits`` is ``(lower, upper)`` (``inf`` for an unbounded side); ``joint_types`` is ``revolute``/``prismatic`` per
    coordinate (units rad or m, N m or N in reports). Raises :class:`dyngen.errors.ModelError`.
    """
    from .errors import ModelError
    from .expressions import ExpressionError, parse_expression

    parameters = dict(parameters or {})
    problems = name_problems(name, coordinates, parameters)
    if problems:  # before any expression is parsed against the names
        raise ModelError(f"{source}: " + "; ".join(problems))
    coordinates = tuple(coordinates)
    names = _names(coordinates, parameters)
    n = len(coordinates)

    def expr(value, label):
        if value is None:
            return None
        if isinstance(value, sp.Basic):
            return value
        try:
            return parse_expression(value, names)
        except ExpressionError as exc:
            raise ModelError(f"{source}: {label}: {exc}") from None

    def numbers(values, label) -> tuple[float, ...]:
        try:
            return tuple(float(v) for v in values)
        except (TypeError, ValueError):
            raise ModelError(f"{source}: {label}: expected a list of numbers, got {_short(values)}") from None

    kinetic_e = expr(kinetic, "[energy].kinetic")
    potential_e = expr(potential, "[energy].potential") if kinetic is not None else None
    if kinetic_e is not None and potential_e is None:
        potential_e = sp.Integer(0)
    q_forces = None if generalized_forces is None else tuple(
        expr(g, f"[energy].generalized_forces[{i}]") for i, g in enumerate(generalized_forces))
    mm = None
    if mass_matrix is not None:
        rows = [[expr(e, f"[equations].mass_matrix[{i}][{j}]") for j, e in enumerate(row)]
                for i, row in enumerate(mass_matrix)]
        if any(len(r) != len(rows) for r in rows):
            raise ModelError(f"{source}: [equations].mass_matrix: expected a square matrix ({n}x{n})")
        mm = sp.Matrix(rows)
    bias_e = None if bias is None else tuple(expr(e, f"[equations].bias[{i}]") for i, e in enumerate(bias))
    tol = tuple(tolerance) if tolerance is not None else tuple(1e-2 for _ in range(n))
    model = ManipulatorModel(
        name=name, coordinates=coordinates, parameters=parameters,
        bounds=ActuatorBounds(upper=numbers(upper, "[actuators].upper"), lower=numbers(lower, "[actuators].lower")),
        task=Task(start=numbers(start, "[task].start"), target=numbers(target, "[task].target"),
                  tolerance=numbers(tol, "[task].tolerance")),
        kinetic=kinetic_e, potential=potential_e, generalized_forces=q_forces, mass_matrix=mm, bias=bias_e,
        serial_arm=serial_arm, body_tree=body_tree,
        limits=None if limits is None else PositionLimits(lower=numbers(limits[0], "[limits].lower"),
                                                          upper=numbers(limits[1], "[limits].upper")),
        joint_types=None if joint_types is None else tuple(joint_types),
        description=description, source=source)
    validate_model(model)
    return model


def load_model(path: str | "os.PathLike[str]") -> ManipulatorModel:
    """Read a model TOML file (format in docs/DESIGN.md section 3) or a URDF file (``.urdf``,
    :func:`dyngen.urdf.urdf_model`) and validate it.

    Raises :class:`dyngen.errors.ModelError` with a one-line message naming file, field and
    problem.
    """
    import tomllib
    from pathlib import Path

    from .errors import ModelError

    path = Path(path)
    src = str(path)
    if path.suffix.lower() == ".urdf":
        from .urdf import urdf_model

        return urdf_model(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ModelError(f"{src}: no such model file") from None
    except OSError as exc:
        raise ModelError(f"{src}: cannot read: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ModelError(f"{src}: not valid TOML: {exc}") from None

    def section(key: str, required: bool = True) -> dict:
        value = data.get(key)
        if value is None:
            if required:
                raise ModelError(f"{src}: missing section [{key}]")
            return {}
        if not isinstance(value, dict):
            raise ModelError(f"{src}: [{key}] must be a table")
        return value

    def get(sec: dict, sec_name: str, key: str, required: bool = True):
        if key not in sec:
            if required:
                raise ModelError(f"{src}: missing field [{sec_name}].{key}")
            return None
        return sec[key]

    if "urdf" in data:
        from .urdf import model_from_toml

        return model_from_toml(data, path)
    known = {"model", "parameters", "energy", "equations", "serial_arm", "actuators", "task", "limits", "urdf"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ModelError(f"{src}: unknown section(s) {['[' + u + ']' for u in unknown]} (known: {sorted(known)})")
    m = section("model")
    name = get(m, "model", "name")
    coords = get(m, "model", "coordinates")
    if not isinstance(coords, list) or not all(isinstance(c, str) for c in coords):
        raise ModelError(f"{src}: [model].coordinates must be a list of names, got {coords!r}"[:400])
    names_wrong = name_problems(name, coords, section("parameters", required=False))
    if names_wrong:
        raise ModelError(f"{src}: " + "; ".join(names_wrong))
    n = len(coords)
    problems: list[str] = []
    joints = m.get("joints")
    if joints is not None and (not isinstance(joints, list) or not all(isinstance(j, str) for j in joints)):
        raise ModelError(f"{src}: [model].joints must be a list of 'revolute'/'prismatic', got {joints!r}")
    params = section("parameters", required=False)
    for k, v in params.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            problems.append(f"[parameters].{k}: expected a finite number, got {v!r}"[:300])
    act = section("actuators")
    upper = _as_floats(get(act, "actuators", "upper"), "[actuators].upper", n, problems)
    lower = _as_floats(get(act, "actuators", "lower"), "[actuators].lower", n, problems)
    task = section("task")
    start = _as_floats(get(task, "task", "start"), "[task].start", n, problems)
    target = _as_floats(get(task, "task", "target"), "[task].target", n, problems)
    tol_raw = get(task, "task", "tolerance", required=False)
    tol = None if tol_raw is None else _as_floats(tol_raw, "[task].tolerance", n, problems)
    limits = None
    if "limits" in data:
        lim = section("limits")
        limits = (_limit_floats(get(lim, "limits", "lower"), "[limits].lower", n, problems),
                  _limit_floats(get(lim, "limits", "upper"), "[limits].upper", n, problems))
    if problems:
        raise ModelError(f"{src}: " + "; ".join(problems))
    forms = [k for k in ("energy", "equations", "serial_arm") if k in data]
    if len(forms) != 1:
        raise ModelError(f"{src}: exactly one of [energy], [equations] or [serial_arm] must describe the dynamics"
                         f" (found {['[' + f + ']' for f in forms] or 'none'})")
    kwargs: dict = {}
    if forms[0] == "energy":
        e = section("energy")
        kwargs["kinetic"] = get(e, "energy", "kinetic")
        kwargs["potential"] = get(e, "energy", "potential", required=False) or "0"
        kwargs["generalized_forces"] = get(e, "energy", "generalized_forces", required=False)
    elif forms[0] == "equations":
        e = section("equations")
        kwargs["mass_matrix"] = get(e, "equations", "mass_matrix")
        kwargs["bias"] = get(e, "equations", "bias")
        if not isinstance(kwargs["mass_matrix"], list) or not all(isinstance(r, list) for r in kwargs["mass_matrix"]):
            raise ModelError(f"{src}: [equations].mass_matrix must be a list of rows")
        if not isinstance(kwargs["bias"], list):
            raise ModelError(f"{src}: [equations].bias must be a list of expressions")
    else:
        kwargs["serial_arm"] = _serial_arm_from_toml(section("serial_arm"), src)
    return make_model(name, coords, parameters={k: float(v) for k, v in params.items()},
                      upper=upper, lower=lower, start=start, target=target, tolerance=tol,
                      limits=limits, joint_types=joints, description=str(m.get("description", "")),
                      source=src, **kwargs)


def _serial_arm_from_toml(sec: dict, src: str) -> SerialArm:
    """``[serial_arm]`` with ``gravity``, ``convention`` and ``[[serial_arm.links]]`` tables.

    Each link: ``joint`` (revolute|prismatic), ``a``, ``alpha``, ``d``, ``theta`` (m, rad),
    ``mass`` (kg), ``com`` (3 values, m), ``inertia`` (3x3 rows or [Ixx, Iyy, Izz, Ixy, Iyz, Ixz],
    kg m^2, about the centre of mass), optional ``motor_inertia`` (kg m^2).
    """
    from .errors import ModelError

    links_raw = sec.get("links")
    if not isinstance(links_raw, list) or not links_raw:
        raise ModelError(f"{src}: [serial_arm].links: expected an array of link tables [[serial_arm.links]]")
    links = []
    for i, lk in enumerate(links_raw):
        where = f"[serial_arm].links[{i}]"
        if not isinstance(lk, dict):
            raise ModelError(f"{src}: {where}: expected a table")
        joint = lk.get("joint", "revolute")
        if joint not in ("revolute", "prismatic"):
            raise ModelError(f"{src}: {where}.joint: expected 'revolute' or 'prismatic', got {joint!r}")
        problems: list[str] = []
        vals = {k: _as_floats([lk.get(k, 0.0)], f"{where}.{k}", 1, problems)
                for k in ("a", "alpha", "d", "theta", "mass", "motor_inertia")}
        com = _as_floats(lk.get("com", [0.0, 0.0, 0.0]), f"{where}.com", 3, problems)
        inertia_raw = lk.get("inertia", [0.0] * 6)
        if isinstance(inertia_raw, list) and len(inertia_raw) == 3 and all(isinstance(r, list) for r in inertia_raw):
            rows = [_as_floats(r, f"{where}.inertia", 3, problems) for r in inertia_raw]
        else:
            v = _as_floats(inertia_raw, f"{where}.inertia", 6, problems)
            rows = [(v[0], v[3], v[5]), (v[3], v[1], v[4]), (v[5], v[4], v[2])] if len(v) == 6 else []
        if problems:
            raise ModelError(f"{src}: " + "; ".join(problems))
        if vals["mass"][0] < 0:
            raise ModelError(f"{src}: {where}.mass: must be >= 0, got {vals['mass'][0]}")
        links.append(SerialLink(joint=joint, a=vals["a"][0], alpha=vals["alpha"][0], d=vals["d"][0],
                                theta=vals["theta"][0], mass=vals["mass"][0], com=com,
                                inertia=tuple(tuple(r) for r in rows), motor_inertia=vals["motor_inertia"][0]))
    problems = []
    gravity = _as_floats(sec.get("gravity", [0.0, 0.0, -9.81]), "[serial_arm].gravity", 3, problems)
    convention = sec.get("convention", "standard")
    if convention not in ("standard", "modified"):
        problems.append(f"[serial_arm].convention: expected 'standard' or 'modified', got {convention!r}")
    if problems:
        raise ModelError(f"{src}: " + "; ".join(problems))
    return SerialArm(links=tuple(links), gravity=gravity, convention=convention)
