"""Reading a robot description into validated parameters: planar TOML or spatial URDF.

Robot files live in ``codegen/robots/``; a scenario names one and may override its values.
This is the only place a robot file is parsed. Two kinds:

* ``<name>.toml`` with ``links = [...]`` - a planar arm, :class:`symbolic.ArmParameters`;
* ``<name>.toml`` with ``urdf = "<file>.urdf"`` (and ``tip``, optionally ``root``, ``g0``,
  ``name``, and a ``[friction]`` table as a planar file's, e.g. written by
  ``cosim identify``), or a ``<name>.urdf`` given directly - a fixed-base spatial arm,
  :class:`symbolic.spatial_parameters.SpatialParameters`: the chain of revolute joints from
  ``root`` to ``tip``. A URDF given directly uses a side file ``<name>.toml`` beside it if
  there is one, otherwise its only leaf link as the tip.

Every error names the field (``tip``, ``joint panda_joint4.type``,
``link panda_link3.inertial.mass``...) and the file.
"""

from __future__ import annotations

import math
import re
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from symbolic.parameters import ArmParameters, ParameterError, friction_of
from symbolic.spatial_parameters import SpatialLink, SpatialParameters

__all__ = ["DEFAULT_ROBOT", "ROBOTS_DIR", "bundled_robots", "load_robot", "read_toml", "robot_path"]

ROBOTS_DIR = Path(__file__).resolve().parent / "robots"
#: The robot of a scenario or a command that names none: the paper's arm.
DEFAULT_ROBOT = "arm2r"
SPATIAL_KEYS = ("name", "urdf", "root", "tip", "g0", "friction")
#: Joint types a chain may contain; anything else (prismatic, continuous, floating...) is refused.
CHAIN_JOINTS = ("revolute", "fixed")


def bundled_robots() -> list[str]:
    """Names of the robots shipped in :data:`ROBOTS_DIR` (one ``<name>.toml`` each), sorted."""
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.toml"))


def read_toml(path: Path) -> dict:
    """Parse a TOML file; a missing, unreadable or malformed file raises :class:`ParameterError`."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError("file", "does not exist", str(path)) from None
    except IsADirectoryError:
        raise ParameterError("file", "is a folder, not a TOML file", str(path)) from None
    except OSError as exc:
        raise ParameterError("file", f"cannot be read ({exc.strerror or exc})", str(path)) from None
    except UnicodeDecodeError as exc:  # TOML is UTF-8; a Latin-1 file fails here
        raise ParameterError("file", f"is not UTF-8 text (TOML must be): byte {exc.start} is "
                             f"0x{exc.object[exc.start]:02x}", str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("file", f"is not valid TOML ({exc})", str(path)) from None


def robot_path(name_or_path: str | Path) -> Path:
    """Path of a bundled robot by name (``arm2r``, ``panda``) or a ``.toml``/``.urdf`` path as given."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".toml", ".urdf"):
        return candidate
    toml, urdf = ROBOTS_DIR / f"{name_or_path}.toml", ROBOTS_DIR / f"{name_or_path}.urdf"
    return urdf if urdf.exists() and not toml.exists() else toml


#: Planar arms loaded in this process, by file and content (the parameters are frozen): the thousand
#: scenarios of a campaign check their robot file once, not once each (~0.3 ms a scenario).
_PLANAR: dict[tuple[str, bytes], ArmParameters] = {}


def _content(path: Path) -> tuple[str, bytes] | None:
    """``(path, its bytes)`` of a TOML file, ``None`` for another file or one that cannot be read (read_toml
    names why)."""
    try:
        return (str(path), path.read_bytes()) if path.suffix == ".toml" else None
    except OSError:
        return None


def load_robot(name_or_path: str | Path = DEFAULT_ROBOT) -> ArmParameters | SpatialParameters:
    """Load and validate a robot file; errors name the field and the file."""
    path = robot_path(name_or_path)
    key = _content(path)
    if key in _PLANAR:
        return _PLANAR[key]
    if path.suffix == ".urdf":
        side = path.with_suffix(".toml")
        data = read_toml(side) if side.exists() else {}
        _check_name(data.get("name", path.stem), str(side if side.exists() else path))
        return _spatial({**data, "urdf": path.name}, path.parent, str(side if side.exists() else path), path.stem)
    data = read_toml(path)
    _check_name(data.get("name", path.stem), str(path))
    if "urdf" in data:
        return _spatial(data, path.parent, str(path), path.stem)
    arm = ArmParameters.from_mapping(data, source=str(path), name=data.get("name", path.stem))
    if key is not None:
        _PLANAR[key] = arm
    return arm


def _check_name(name, source: str) -> None:
    """A robot's name prefixes every generated C symbol and built file: it must be a C identifier."""
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise ParameterError("name", f"must be a C identifier (it prefixes every generated symbol), got {name!r}",
                             source)


# --- spatial arms ---------------------------------------------------------------------
def _spatial(data: dict, folder: Path, source: str, stem: str) -> SpatialParameters:
    unknown = set(data) - set(SPATIAL_KEYS)
    if unknown:
        raise ParameterError(sorted(unknown)[0], f"is not a known spatial robot key ({', '.join(SPATIAL_KEYS)})",
                             source)
    for key in ("urdf", "root", "tip", "name"):
        if key in data and not isinstance(data[key], str):
            raise ParameterError(key, f"must be a string, got {type(data[key]).__name__}", source)
    urdf_path = (folder / data["urdf"]).resolve()
    try:
        text = urdf_path.read_text()
    except FileNotFoundError:
        raise ParameterError("urdf", f"names a file that does not exist ({urdf_path})", source) from None
    where = str(urdf_path)
    links, joints = _parse_urdf(text, where)
    parent_of = {j["child"]: j for j in joints.values()}
    roots = [name for name in links if name not in parent_of]
    if len(roots) != 1:
        raise ParameterError("robot", f"must be one tree with one root link, found roots {roots}", where)
    tip = data.get("tip") or _only_leaf(links, joints, source)
    if tip not in links:
        raise ParameterError("tip", f"names no link of {urdf_path.name} (links: {', '.join(links)})", source)
    path = _path_to(tip, parent_of)  # joints from the URDF root to the tip
    root = data.get("root", roots[0])
    if root not in links:
        raise ParameterError("root", f"names no link of {urdf_path.name} (links: {', '.join(links)})", source)
    children = [roots[0], *(j["child"] for j in path)]
    if root not in children:
        raise ParameterError("root", f"{root!r} is not on the path from {roots[0]!r} to the tip {tip!r}", source)
    above, chain = path[:children.index(root)], path[children.index(root):]
    for j in above:
        if j["type"] != "fixed":
            raise ParameterError(f"joint {j['name']}.type", f"must be fixed (it is above the root {root!r}), "
                                 f"got {j['type']}", where)
    on_path = {j["name"] for j in path}
    for j in joints.values():
        if j["type"] not in CHAIN_JOINTS:
            allowed = ", ".join(CHAIN_JOINTS)
            raise ParameterError(f"joint {j['name']}.type", f"must be one of {allowed}, got {j['type']}", where)
        if j["name"] not in on_path and j["type"] != "fixed":
            raise ParameterError(f"joint {j['name']}.type", f"must be fixed: it is off the chain {root} -> {tip}, "
                                 f"got {j['type']}", where)
    revolute = [j for j in chain if j["type"] == "revolute"]
    if not revolute:
        raise ParameterError("tip", f"the chain {root} -> {tip} has no revolute joint", source)
    moving = []
    for j in revolute:
        inertial, field = links[j["child"]], f"link {j['child']}.inertial"
        if inertial is None:
            raise ParameterError(field, "is missing (a moving link needs mass and inertia)", where)
        if not inertial[0] > 0:
            raise ParameterError(f"{field}.mass", f"must be > 0 on a moving link, got {inertial[0]}", where)
        eig = np.linalg.eigvalsh(_matrix(inertial[2]))
        if not eig[0] > 0:
            raise ParameterError(f"{field}.inertia", f"must be positive definite on a moving link, eigenvalues "
                                 f"{eig.tolist()}", where)
        moving.append(SpatialLink(j["child"], j["name"], *inertial))
    g0 = data.get("g0", 9.81)
    if isinstance(g0, bool) or not isinstance(g0, (int, float)) or not math.isfinite(g0) or g0 < 0:
        raise ParameterError("g0", f"must be a number >= 0, got {g0!r}", source)
    return SpatialParameters(urdf=text, root=root, tip=tip, links=tuple(moving), g0=float(g0),
                             joint_limits=tuple(j["limit"][:2] for j in revolute),
                             velocity_limits=tuple(j["limit"][2] for j in revolute),
                             effort_limits=tuple(j["limit"][3] for j in revolute), name=str(data.get("name", stem)),
                             source=source, friction=friction_of(data, len(moving), source))


def _path_to(link: str, parent_of: dict) -> list[dict]:
    path = []
    while link in parent_of:
        path.insert(0, parent_of[link])
        link = parent_of[link]["parent"]
    return path


def _only_leaf(links: dict, joints: dict, source: str) -> str:
    parents = {j["parent"] for j in joints.values()}
    leaves = [name for name in links if name not in parents]
    if len(leaves) != 1:
        raise ParameterError("tip", f"is missing and the URDF has {len(leaves)} leaf links ({', '.join(leaves)}): "
                             "name one in a side TOML", source)
    return leaves[0]


def _floats(text: str | None, count: int, field: str, where: str, default: str, finite: bool = True) -> list[float]:
    parts = (text if text is not None else default).split()
    wanted = f"{'a' if count == 1 else count} {'finite ' if finite else ''}number{'' if count == 1 else 's'}"
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ParameterError(field, f"must be {wanted}, got {text!r}", where) from None
    ok = math.isfinite if finite else (lambda v: not math.isnan(v))
    if len(values) != count or not all(ok(v) for v in values):
        raise ParameterError(field, f"must be {wanted}, got {text!r}", where)
    return values


def _parse_urdf(text: str, where: str) -> tuple[dict, dict]:
    """Links (name -> inertial tuple or None) and joints (name -> dict) of a URDF document."""
    try:
        robot = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ParameterError("urdf", f"is not a URDF: not well-formed XML ({exc})", where) from None
    if robot.tag != "robot":
        raise ParameterError("urdf", f"is not a URDF: the top element is <{robot.tag}>, not <robot>", where)
    links = {}
    for link in robot.findall("link"):
        name = link.get("name")
        if not name:
            raise ParameterError("link.name", "is missing", where)
        links[name] = _inertial(link, f"link {name}.inertial", where)
    joints = {}
    for joint in robot.findall("joint"):
        name = joint.get("name")
        if not name:
            raise ParameterError("joint.name", "is missing", where)
        parent, child = joint.find("parent"), joint.find("child")
        entry = {"name": name, "type": joint.get("type"),
                 "parent": parent.get("link") if parent is not None else None,
                 "child": child.get("link") if child is not None else None}
        for end in ("parent", "child"):
            if entry[end] not in links:
                raise ParameterError(f"joint {name}.{end}", f"names no link ({entry[end]!r})", where)
        if entry["type"] == "revolute":
            entry["limit"] = _limit(joint.find("limit"), f"joint {name}.limit", where)
        joints[name] = entry
    return links, joints


def _limit(limit, field: str, where: str) -> tuple[float, float, float, float]:
    """``(lower, upper, velocity, effort)`` of a revolute joint's ``<limit>``; no speed/torque limit is inf."""
    if limit is None or limit.get("lower") is None or limit.get("upper") is None:
        raise ParameterError(field, "is missing: a revolute joint needs lower and upper limits", where)
    lower, upper = (_floats(limit.get(k), 1, f"{field}.{k}", where, "")[0] for k in ("lower", "upper"))
    if not lower < upper:
        raise ParameterError(field, f"must have lower < upper, got {lower} and {upper}", where)
    velocity, effort = (_floats(limit.get(k), 1, f"{field}.{k}", where, "inf", finite=False)[0]
                        for k in ("velocity", "effort"))
    for key, value in (("velocity", velocity), ("effort", effort)):
        if not value > 0:
            raise ParameterError(f"{field}.{key}", f"must be > 0, got {value}", where)
    return lower, upper, velocity, effort


def _inertial(link, field: str, where: str):
    """``(mass, com, inertia about the COM in link axes)`` of a ``<link>``, or None."""
    inertial = link.find("inertial")
    if inertial is None:
        return None
    mass_el, inertia_el, origin = inertial.find("mass"), inertial.find("inertia"), inertial.find("origin")
    if mass_el is None or inertia_el is None:
        raise ParameterError(f"{field}.{'mass' if mass_el is None else 'inertia'}", "is missing", where)
    mass = _floats(mass_el.get("value"), 1, f"{field}.mass", where, "")[0]
    if not mass >= 0:
        raise ParameterError(f"{field}.mass", f"must be >= 0, got {mass}", where)
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    ixx, ixy, ixz, iyy, iyz, izz = (_floats(inertia_el.get(k), 1, f"{field}.inertia.{k}", where, "")[0] for k in keys)
    inertia = _matrix((ixx, ixy, ixz, iyy, iyz, izz))
    xyz = _floats(origin.get("xyz") if origin is not None else None, 3, f"{field}.origin.xyz", where, "0 0 0")
    rpy = _floats(origin.get("rpy") if origin is not None else None, 3, f"{field}.origin.rpy", where, "0 0 0")
    rot = _rpy_matrix(rpy)
    inertia = rot @ inertia @ rot.T  # the URDF's inertial frame may be rotated; theta uses link axes
    eig = np.linalg.eigvalsh(inertia)
    if not eig[0] >= -1e-12 * max(abs(eig[-1]), 1.0):
        raise ParameterError(f"{field}.inertia", f"must be positive semi-definite, eigenvalues {eig.tolist()}", where)
    return mass, tuple(xyz), tuple(float(inertia[i, j]) for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)))


def _matrix(six) -> np.ndarray:
    """The symmetric 3 x 3 matrix of ``(Ixx, Ixy, Ixz, Iyy, Iyz, Izz)``."""
    ixx, ixy, ixz, iyy, iyz, izz = six
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _rpy_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw rotation ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx
