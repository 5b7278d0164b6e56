"""URDF robots as body trees: the ``.urdf`` model form and the ``[urdf]`` section of a TOML model.

Parsing uses yourdfpy (a small, pure-Python URDF library on lxml; meshes are never loaded,
so ``package://`` URIs need not resolve). This module turns the parsed robot into a
:class:`dyngen.bodytree.BodyTree`:

- Coordinates are the revolute, continuous and prismatic joints that are not locked, in
  depth-first order from the root link with the children of a link taken in the order of
  their joint names (urdfdom's order, so Pinocchio numbers the joints the same way).
  Continuous joints are revolute coordinates without position limits.
- Fixed joints, and joints in ``lock`` (held at ``lock_values``, default 0), are merged
  into their parent body (masses, centres of mass and inertias combined exactly).
- A joint name becomes a coordinate name as it is, or, if it is not a valid name
  (letters, digits and ``_``, not starting with a digit, not a function name such as
  ``sin``), with every other character replaced by ``_`` (``j_`` in front of a leading
  digit, ``_`` after a function name). ``lock`` and the per-joint tables use URDF names.
- Gravity is (0, 0, -9.81) m/s^2 in the root link's frame unless given.
- Per joint: ``armature`` (kg m^2 or kg, default 0), ``damping`` and ``friction``
  (defaults from ``<dynamics damping friction>``, else 0), effort limits
  (``<limit effort>``) and position limits (``<limit lower upper>``; continuous joints
  and joints without both limits are unbounded).

Refused, each with a one-line :class:`dyngen.errors.ModelError`: a file that does not parse
as XML or as a URDF, a floating or planar joint (floating base), a mimic joint that is not
locked, no moving joint, a model with no ``<inertial>`` at all (mesh-only), a negative mass,
an inertia with a negative eigenvalue, unknown or non-moving joints in ``lock`` or in the
per-joint tables, and coordinate names that collide after sanitizing. A moving body
without any ``<inertial>`` is massless; that is allowed when the mass matrix at q = 0 is
positive definite (a massless body between two joints), else refused naming the body.
"""
from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .bodytree import Body, BodyTree, snapped
from .errors import ModelError

MOVING = ("revolute", "continuous", "prismatic")
FLOATING = ("floating", "planar")
JOINT_TERMS = ("armature", "damping", "friction")
RESERVED = {"sin", "cos", "tan", "exp", "log", "sqrt", "pi", "E", "I"}


@dataclass(frozen=True)
class UrdfRobot:
    """A URDF reduced to its moving joints: the body tree and the per-coordinate data.

    ``joints`` are the URDF names of the coordinates (in ``coordinates`` order, which may
    differ from the names only by sanitizing); ``kinds`` revolute/prismatic; ``effort`` the
    ``<limit effort>`` (nan where missing); ``lower``/``upper`` the position limits (rad or m,
    +-inf where unbounded).
    """

    name: str
    tree: BodyTree
    coordinates: tuple[str, ...]
    joints: tuple[str, ...]
    kinds: tuple[str, ...]
    effort: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]


def coordinate_name(joint: str) -> str:
    """The coordinate name of a URDF joint (see module docstring)."""
    from .expressions import MAX_NAME_LENGTH, RESERVED_NAMES

    # The rules of dyngen.expressions.name_problem: no "__", no leading "_", at most 64 characters.
    name = re.sub(r"_{2,}", "_", re.sub(r"\W", "_", joint, flags=re.ASCII)).lstrip("_")[:MAX_NAME_LENGTH - 3]
    if not name or name[0].isdigit():
        name = "j_" + name
    if name in RESERVED | RESERVED_NAMES:
        name += "_"
    return name


def read_urdf(path: str | Path, *, lock: Sequence[str] = (), lock_values: Sequence[float] | None = None,
              gravity: Sequence[float] | None = None, terms: Mapping[str, Mapping[str, float]] | None = None,
              where: str | None = None) -> UrdfRobot:
    """Parse a URDF file into a :class:`UrdfRobot`.

    Parameters
    ----------
    path : path
        The URDF file.
    lock : sequence of str
        URDF joint names held fixed at ``lock_values`` (rad or m, default 0 each).
    gravity : 3 floats, optional
        Gravity in the root link's frame (m/s^2); (0, 0, -9.81) by default.
    terms : mapping, optional
        ``{"armature"|"damping"|"friction": {joint name: value}}``, overriding the URDF.
    where : str, optional
        The label errors start with (default: the path).

    Raises
    ------
    ModelError
        One line naming the file and the problem (module docstring).
    """
    src = where or str(path)
    robot = _parse(Path(path), src)
    joints_by_name = {j.name: j for j in robot.joints}
    lock = list(lock)
    values = [0.0] * len(lock) if lock_values is None else [float(v) for v in lock_values]
    if len(values) != len(lock):
        raise ModelError(f"{src}: lock_values: expected {len(lock)} values (one per locked joint), got {len(values)}")
    moving_names = [j.name for j in robot.joints if j.type in MOVING]
    bad = [name for name in lock if name not in joints_by_name or joints_by_name[name].type not in MOVING]
    if bad:
        raise ModelError(f"{src}: lock: {bad} are not moving joints of the URDF (moving joints: {moving_names})")
    locked = dict(zip(lock, values))
    terms = {k: dict(v) for k, v in (terms or {}).items()}
    for key, table in terms.items():
        unknown = sorted(set(table) - set(moving_names) | (set(table) & set(locked)))
        if unknown:
            raise ModelError(f"{src}: {key}: {unknown} are not unlocked moving joints (moving joints: {moving_names})")
    for j in robot.joints:
        if j.type in FLOATING:
            raise ModelError(f"{src}: joint {j.name!r} is {j.type}: floating bases are not supported "
                             "(the root link is fixed; remove the joint)")
        if j.type not in MOVING + ("fixed",):
            raise ModelError(f"{src}: joint {j.name!r} has unknown type {j.type!r}")
        if j.mimic is not None and j.type in MOVING and j.name not in locked:
            raise ModelError(f"{src}: joint {j.name!r} mimics {j.mimic.joint!r}: mimic joints are not supported "
                             "(lock it with [urdf].lock)")
    if not any(link.inertial is not None for link in robot.links):
        raise ModelError(f"{src}: no link has an <inertial>: a mesh-only model has no dynamics")
    links = {link.name: link for link in robot.links}
    children: dict[str, list] = {}
    child_links = set()
    for j in robot.joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise ModelError(f"{src}: joint {j.name!r} names an unknown link {end!r}")
        if j.child in child_links:
            raise ModelError(f"{src}: link {j.child!r} is the child of more than one joint")
        child_links.add(j.child)
        children.setdefault(j.parent, []).append(j)
    roots = [name for name in links if name not in child_links]
    if len(roots) != 1:
        raise ModelError(f"{src}: expected one root link, found {roots or 'none (a loop)'}")
    return _build(robot.name, roots[0], links, children, locked, terms, gravity, src)


def _parse(path: Path, src: str):
    """yourdfpy's robot, after a strict XML parse (yourdfpy alone would recover broken XML)."""
    from lxml import etree
    import yourdfpy

    if not path.is_file():
        raise ModelError(f"{src}: no such URDF file")
    try:
        root = etree.parse(str(path), etree.XMLParser(remove_blank_text=True)).getroot()
    except (etree.XMLSyntaxError, OSError) as exc:
        raise ModelError(f"{src}: not valid XML: {_one_line(exc)}") from None
    if root.tag != "robot":
        raise ModelError(f"{src}: not a URDF (the root element is <{root.tag}>, expected <robot>)")
    logger = logging.getLogger("yourdfpy")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, build_collision_scene_graph=False,
                                  load_meshes=False, load_collision_meshes=False)
    except KeyError as exc:
        raise ModelError(f"{src}: not a valid URDF: an element lacks the attribute {exc}") from None
    except Exception as exc:  # noqa: BLE001 - any parser failure is a bad file
        raise ModelError(f"{src}: not a valid URDF: {_one_line(exc)}") from None
    finally:
        logger.setLevel(level)
    return urdf.robot


def _one_line(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _number(value, what: str, src: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"{src}: {what}: expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ModelError(f"{src}: {what}: must be finite, got {x}")
    return x


def _origin(T) -> np.ndarray:
    return np.eye(4) if T is None else np.asarray(T, dtype=float)


def _motion(joint, value: float) -> np.ndarray:
    """The joint's motion by ``value`` about/along its unit axis, 4x4."""
    axis = _axis(joint)
    T = np.eye(4)
    if joint.type == "prismatic":
        T[:3, 3] = axis * value
    else:
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        T[:3, :3] = np.eye(3) + math.sin(value) * K + (1 - math.cos(value)) * K @ K
    return T


def _axis(joint) -> np.ndarray:
    axis = np.array([1.0, 0.0, 0.0]) if joint.axis is None else np.asarray(joint.axis, dtype=float)
    norm = float(np.linalg.norm(axis))
    return axis / norm if norm > 0 else axis


@dataclass
class _Rigid:
    """Mass, centre of mass and inertia about it, accumulated in one body frame."""

    mass: float = 0.0
    first: np.ndarray = None  # sum m c
    second: np.ndarray = None  # sum (I_c + m (|c|^2 1 - c c^T)) about the frame origin
    has_inertial: bool = False

    def __post_init__(self):
        self.first = np.zeros(3)
        self.second = np.zeros((3, 3))

    def add(self, link, T: np.ndarray, src: str) -> None:
        """Add ``link``'s <inertial>, the link frame being T in this body's frame."""
        inertial = link.inertial
        if inertial is None:
            return
        self.has_inertial = True
        m = _number(inertial.mass if inertial.mass is not None else 0.0, f"link {link.name!r} <mass>", src)
        inertia = np.zeros((3, 3)) if inertial.inertia is None else np.asarray(inertial.inertia, dtype=float)
        if m < 0:
            raise ModelError(f"{src}: link {link.name!r}: mass must be >= 0, got {m}")
        if not np.all(np.isfinite(inertia)):
            raise ModelError(f"{src}: link {link.name!r}: inertia must be finite")
        eig = np.linalg.eigvalsh(inertia)
        if eig.min() < -1e-12 * max(1.0, abs(eig).max()):
            raise ModelError(f"{src}: link {link.name!r}: inertia is not positive semi-definite "
                             f"(eigenvalues {[float(f'{e:.6g}') for e in eig]})")
        Ti = T @ _origin(inertial.origin)
        R, c = Ti[:3, :3], Ti[:3, 3]
        Ic = R @ inertia @ R.T
        self.mass += m
        self.first += m * c
        self.second += Ic + m * (float(c @ c) * np.eye(3) - np.outer(c, c))

    def body_data(self) -> tuple[float, tuple, tuple]:
        """(mass, com, inertia about the com) in the body frame."""
        if self.mass == 0:
            com = np.zeros(3)
        else:
            com = self.first / self.mass
        Ic = self.second - self.mass * (float(com @ com) * np.eye(3) - np.outer(com, com))
        Ic = (Ic + Ic.T) / 2
        return (float(self.mass), tuple(float(x) + 0.0 for x in com),
                tuple(tuple(float(x) + 0.0 for x in row) for row in Ic))


def _build(name, root, links, children, locked, terms, gravity, src) -> UrdfRobot:
    """Depth-first walk from the root: moving joints start bodies, others merge."""
    bodies: list[dict] = []
    rigid: list[_Rigid] = []
    # preorder depth-first walk; a link's children are visited in the order of their joint names
    stack: list = [("link", root, -1, np.eye(4))]
    while stack:
        item = stack.pop()
        if item[0] == "link":
            _, link_name, body, T = item
            if body >= 0:
                rigid[body].add(links[link_name], T, src)
            for joint in sorted(children.get(link_name, []), key=lambda j: j.name, reverse=True):
                stack.append(("joint", joint, body, T @ _origin(joint.origin)))
            continue
        _, joint, body, T_joint = item
        if joint.type in MOVING and joint.name not in locked:
            bodies.append({"joint": joint, "parent": body, "placement": T_joint})
            rigid.append(_Rigid())
            stack.append(("link", joint.child, len(bodies) - 1, np.eye(4)))
        else:
            motion = _motion(joint, locked[joint.name]) if joint.type in MOVING else np.eye(4)
            stack.append(("link", joint.child, body, T_joint @ motion))
    if not bodies:
        raise ModelError(f"{src}: the URDF has no moving joint (every joint is fixed or locked)")
    coords, kinds, effort, lower, upper, out = [], [], [], [], [], []
    for b, r in zip(bodies, rigid):
        j = b["joint"]
        kind = "prismatic" if j.type == "prismatic" else "revolute"
        mass, com, inertia = r.body_data()
        values = {}
        for key in JOINT_TERMS:
            default = 0.0
            if key != "armature" and j.dynamics is not None and getattr(j.dynamics, key) is not None:
                default = _number(getattr(j.dynamics, key), f"joint {j.name!r} <dynamics {key}>", src)
            values[key] = float(terms.get(key, {}).get(j.name, default))
            if not math.isfinite(values[key]) or values[key] < 0:
                raise ModelError(f"{src}: {key} of joint {j.name!r}: must be finite and >= 0, got {values[key]}")
        P = b["placement"]
        out.append(Body(name=j.name, parent=b["parent"], joint=kind, rotation=snapped(P[:3, :3]),
                        translation=tuple(float(x) + 0.0 for x in P[:3, 3]), mass=mass, com=com,
                        inertia=inertia, axis=tuple(float(x) for x in _axis(j)), **values))
        coords.append(coordinate_name(j.name))
        kinds.append(kind)
        lim = j.limit
        eff = float("nan") if lim is None or lim.effort is None else float(lim.effort)
        effort.append(eff)
        lo = None if lim is None or j.type == "continuous" else lim.lower
        up = None if lim is None or j.type == "continuous" else lim.upper
        if lo is None or up is None or not float(lo) < float(up):
            lo, up = -math.inf, math.inf
        lower.append(float(lo))
        upper.append(float(up))
    clash = sorted({c for c in coords if coords.count(c) > 1})
    if clash:
        raise ModelError(f"{src}: joint names {[b['joint'].name for b, c in zip(bodies, coords) if c in clash]} "
                         f"all become the coordinate name(s) {clash}; rename the joints")
    g = (0.0, 0.0, -9.81) if gravity is None else tuple(float(x) for x in gravity)
    tree = BodyTree(tuple(out), g)
    problems = tree.problems()
    if problems:
        raise ModelError(f"{src}: " + "; ".join(problems))
    massless = [(b["joint"].child, b["joint"].name) for b, r in zip(bodies, rigid) if not r.has_inertial]
    if massless:
        _check_positive_definite(tree, massless, src)
    return UrdfRobot(name=name, tree=tree, coordinates=tuple(coords),
                     joints=tuple(b["joint"].name for b in bodies), kinds=tuple(kinds),
                     effort=tuple(effort), lower=tuple(lower), upper=tuple(upper))


def _check_positive_definite(tree: BodyTree, massless, src: str) -> None:
    """A tree with massless moving bodies must still have a positive definite M at q = 0."""
    import casadi as ca

    from .featherstone import crba

    M = np.array(ca.evalf(crba(tree, [0.0] * tree.n)), dtype=float)
    eig = np.linalg.eigvalsh((M + M.T) / 2)
    if eig.min() <= 1e-12 * max(1.0, eig.max()):
        names = ", ".join(f"{link!r} (moved by {joint!r})" for link, joint in massless)
        raise ModelError(f"{src}: link {names} has no <inertial> and the mass matrix at q = 0 is singular "
                         "(add an <inertial> or lock the joint)")


# --- URDF robots as models -----------------------------------------------------------

URDF_KEYS = ("file", "lock", "lock_values", "gravity") + JOINT_TERMS
TOML_SECTIONS = ("model", "urdf", "actuators", "limits", "task")


def home_posture(robot: UrdfRobot) -> tuple[float, ...]:
    """q = 0, or the middle of the position limits for a joint whose limits exclude 0."""
    return tuple(0.0 if lo <= 0.0 <= up else (lo + up) / 2 for lo, up in zip(robot.lower, robot.upper))


def urdf_model(path: str | Path):
    """The model of a bare URDF file (a ``.urdf`` MODEL argument).

    Actuator bounds are +-``<limit effort>``, position limits the URDF's, and the task is
    at rest at the home posture (:func:`home_posture`): start = target, no joint moves.
    Commands that synthesize a motion need a TOML model with ``[urdf]`` and ``[task]``.
    """
    path = Path(path)
    robot = read_urdf(path)
    return _model(robot, name=_model_name(robot.name, path), src=str(path), section=None, where_effort="<limit effort>")


def model_from_toml(data: dict, path: Path):
    """A model from a parsed TOML file with a ``[urdf]`` section (docs/DESIGN.md)."""
    src = str(path)
    extra = sorted(set(data) - set(TOML_SECTIONS))
    if extra:
        raise ModelError(f"{src}: {['[' + k + ']' for k in extra]} cannot be combined with [urdf] "
                         f"(allowed: {['[' + k + ']' for k in TOML_SECTIONS]})")
    sec = data["urdf"]
    if not isinstance(sec, dict):
        raise ModelError(f"{src}: [urdf] must be a table")
    unknown = sorted(set(sec) - set(URDF_KEYS))
    if unknown:
        raise ModelError(f"{src}: [urdf]: unknown key(s) {unknown} (known: {list(URDF_KEYS)})")
    file = sec.get("file")
    if not isinstance(file, str) or not file:
        raise ModelError(f"{src}: [urdf].file: expected the path of a URDF file (relative to this file), got {file!r}")
    lock = sec.get("lock", [])
    if not isinstance(lock, list) or not all(isinstance(x, str) for x in lock):
        raise ModelError(f"{src}: [urdf].lock: expected a list of joint names, got {lock!r}")
    lock_values = _floats(sec.get("lock_values", [0.0] * len(lock)), "[urdf].lock_values", len(lock), src)
    gravity = _floats(sec.get("gravity", [0.0, 0.0, -9.81]), "[urdf].gravity", 3, src)
    terms = {}
    for key in JOINT_TERMS:
        table = sec.get(key, {})
        if not isinstance(table, dict):
            raise ModelError(f"{src}: [urdf].{key}: expected a table of joint name = value")
        terms[key] = {k: _floats([v], f"[urdf].{key}.{k}", 1, src)[0] for k, v in table.items()}
    urdf_path = (path.parent / file)
    robot = read_urdf(urdf_path, lock=lock, lock_values=lock_values, gravity=gravity, terms=terms,
                      where=f"{src}: [urdf].file {file}")
    m = data.get("model", {})
    if not isinstance(m, dict):
        raise ModelError(f"{src}: [model] must be a table")
    name = m.get("name", _model_name(robot.name, path))
    if not isinstance(name, str) or not name.isidentifier():
        raise ModelError(f"{src}: [model].name must be an identifier, got {name!r}")
    coords = m.get("coordinates")
    if coords is not None and list(coords) != list(robot.coordinates):
        raise ModelError(f"{src}: [model].coordinates: the URDF's coordinates are {list(robot.coordinates)}, "
                         f"got {coords!r} (leave the field out)")
    return _model(robot, name=name, src=src, section=data, description=str(m.get("description", "")),
                  where_effort="<limit effort>")


def _model(robot: UrdfRobot, *, name: str, src: str, section: dict | None, where_effort: str,
           description: str = ""):
    from .model import make_model

    n = len(robot.coordinates)
    data = section or {}
    act = _table(data, "actuators", src)
    if act:
        upper = _floats(act.get("upper"), "[actuators].upper", n, src)
        lower = _floats(act.get("lower"), "[actuators].lower", n, src)
    else:
        missing = [j for j, e in zip(robot.joints, robot.effort) if not e > 0]
        if missing:
            raise ModelError(f"{src}: joints {missing} have no {where_effort} > 0; give [actuators] "
                             "upper/lower in a TOML model with [urdf]")
        upper = robot.effort
        lower = tuple(-e for e in robot.effort)
    lim = _table(data, "limits", src)
    lower_lim = _floats(lim.get("lower", list(robot.lower)), "[limits].lower", n, src, allow_inf=True)
    upper_lim = _floats(lim.get("upper", list(robot.upper)), "[limits].upper", n, src, allow_inf=True)
    task = _table(data, "task", src)
    home = list(home_posture(robot))
    if task:
        start = _floats(task.get("start"), "[task].start", n, src)
        target = _floats(task.get("target"), "[task].target", n, src)
        tol = task.get("tolerance")
        tol = None if tol is None else _floats(tol, "[task].tolerance", n, src)
    else:
        start = target = home
        tol = None
        description = description or ("no [task]: start = target = the home posture, no joint moves; "
                                      "give [task] in a TOML model with [urdf] to synthesize a motion")
    return make_model(name, list(robot.coordinates), body_tree=robot.tree, upper=upper, lower=lower,
                      start=start, target=target, tolerance=tol, limits=(lower_lim, upper_lim),
                      joint_types=list(robot.kinds), description=description, source=src)


def _table(data: dict, key: str, src: str) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise ModelError(f"{src}: [{key}] must be a table")
    return value


def _floats(value, field: str, n: int, src: str, allow_inf: bool = False) -> tuple[float, ...]:
    """A list of n numbers (``inf``/``-inf``, also as strings, where ``allow_inf``)."""
    if not isinstance(value, (list, tuple)):
        raise ModelError(f"{src}: {field}: expected a list of {n} numbers, got {value!r}")
    out = []
    for v in value:
        if allow_inf and isinstance(v, str) and v.strip() in ("inf", "+inf", "-inf"):
            v = float(v)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v) or (
                not allow_inf and math.isinf(v)):
            kind = "numbers or inf/-inf" if allow_inf else "finite numbers"
            raise ModelError(f"{src}: {field}: expected {kind}, got {value!r}")
        out.append(float(v))
    if len(out) != n:
        raise ModelError(f"{src}: {field}: expected {n} values (one per coordinate), got {len(out)}")
    return tuple(out)


def _model_name(robot_name: str, path: Path) -> str:
    name = coordinate_name(robot_name or path.stem)
    return name if name.isidentifier() else "robot"
