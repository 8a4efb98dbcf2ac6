"""Physical parameters of a planar serial arm, validated, and their packing into one vector.

Every symbolic function of the project takes the robot parameters as one flat vector
``theta`` so that the plant and the controller can use different values of the same
model (e.g. model mismatch) without regenerating code. This module owns that layout:
``theta = [m_1..m_n, l_1..l_n, I_1..I_n, h_1..h_n, g0]``. A robot file may also state its
joints' friction (``[friction]``, :class:`symbolic.friction.JointFriction`), kept apart
from ``theta``. It does no I/O; reading a
TOML file into these objects is done in :mod:`codegen.robot_file`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .friction import JointFriction

__all__ = ["ArmParameters", "Link", "ParameterError", "friction_of", "theta_size"]

FIELDS = ("m", "l", "I", "h")


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type or out of range.

    Parameters
    ----------
    field : str
        Dotted name of the offending field, e.g. ``links[2].m``.
    rule : str
        The rule it breaks, e.g. ``must be > 0``.
    source : str, optional
        File the value came from, if any.
    """

    def __init__(self, field: str, rule: str, source: str | None = None):
        self.field, self.rule, self.source = field, rule, source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field} {rule}")


def _positive(value, name: str, source: str | None, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, f"must be a number, got {type(value).__name__}", source)
    value = float(value)
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ParameterError(name, f"must be {'>= 0' if allow_zero else '> 0'} and finite, got {value}", source)
    return value


@dataclass(frozen=True)
class Link:
    """One rigid link of a planar arm.

    Parameters
    ----------
    m : float
        Mass, kg.
    l : float
        Length (joint to next joint), m.
    I : float
        Moment of inertia about the centre of mass, perpendicular to the plane, kg m^2.
    h : float
        Distance of the centre of mass from the link's joint, along the link axis, m.
    """

    m: float
    l: float
    I: float
    h: float


@dataclass(frozen=True)
class ArmParameters:
    """A planar arm of ``n >= 1`` revolute joints under gravity ``g0`` (m/s^2) along -y.

    Build with :meth:`from_mapping` to get validation that names the field.
    """

    links: tuple[Link, ...]
    g0: float = 9.81
    name: str = field(default="arm", compare=False)
    #: joint friction the file states (an identified robot's); None: the model has none
    friction: JointFriction | None = None

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.links)

    #: What ``theta`` holds and in which units, for generated headers and messages.
    theta_layout = "[m_i, l_i, I_i, h_i, g0]"
    theta_units = "kg, m, kg m^2, m, m/s^2"

    @property
    def theta_positive(self) -> tuple[int, ...]:
        """Indices of the entries of ``theta`` that must be > 0 (masses, lengths, inertias)."""
        return tuple(range(3 * self.n))

    def vector(self) -> list[float]:
        """The flat parameter vector ``theta`` (length ``4 n + 1``)."""
        out = [float(getattr(link, f)) for f in FIELDS for link in self.links]
        return [*out, float(self.g0)]

    def scaled(self, mass_factor: float = 1.0, inertia_factor: float = 1.0) -> ArmParameters:
        """A copy with masses and inertias multiplied (model mismatch studies)."""
        links = tuple(Link(k.m * mass_factor, k.l, k.I * inertia_factor, k.h) for k in self.links)
        return ArmParameters(links, self.g0, self.name, self.friction)

    @classmethod
    def from_mapping(cls, data: dict, source: str | None = None, name: str = "arm") -> ArmParameters:
        """Validate a mapping ``{"g0": .., "links": [{"m":..,"l":..,"I":..,"h":..}, ...]}``.

        Raises
        ------
        ParameterError
            Naming the field (``links[k].m``) and the rule it breaks.
        """
        if not isinstance(data, dict):
            raise ParameterError("robot", "must be a table", source)
        unknown = set(data) - {"g0", "links", "name", "friction"}
        if unknown:
            raise ParameterError(sorted(unknown)[0], "is not a known robot key (g0, links, name, friction)", source)
        raw = data.get("links")
        if not isinstance(raw, list) or not raw:
            raise ParameterError("links", "must be a non-empty array of tables", source)
        links = []
        for k, entry in enumerate(raw, start=1):
            if not isinstance(entry, dict):
                raise ParameterError(f"links[{k}]", "must be a table", source)
            extra = set(entry) - set(FIELDS)
            if extra:
                raise ParameterError(f"links[{k}].{sorted(extra)[0]}", "is not a known link key (m, l, I, h)", source)
            for f in FIELDS:
                if f not in entry:
                    raise ParameterError(f"links[{k}].{f}", "is missing", source)
            vals = {f: _positive(entry[f], f"links[{k}].{f}", source, allow_zero=(f == "h")) for f in FIELDS}
            if vals["h"] > vals["l"]:
                raise ParameterError(f"links[{k}].h", f"must be <= links[{k}].l ({vals['l']}), got {vals['h']}", source)
            links.append(Link(**vals))
        g0 = _positive(data.get("g0", 9.81), "g0", source, allow_zero=True)
        return cls(tuple(links), g0, str(data.get("name", name)), friction_of(data, len(links), source))


def friction_of(data: dict, n: int, source: str | None = None) -> JointFriction | None:
    """The ``[friction]`` table of a robot file's ``data`` for ``n`` joints, None when it has none.

    Raises
    ------
    ParameterError
        Naming the entry (``friction.viscous``...) and ``source``.
    """
    if "friction" not in data:
        return None
    try:
        return JointFriction.from_mapping(data["friction"], n)
    except ValueError as exc:
        raise ParameterError(*exc.args, source) from None


def theta_size(n: int) -> int:
    """Length of ``theta`` for an ``n``-joint arm."""
    return 4 * n + 1
