"""Inertial parameters of a fixed-base spatial serial arm and their packing into ``theta``.

A spatial arm's structure (its URDF text and the chain of revolute joints from the root
link to the tip link) is fixed when code is generated; its inertial numbers are not: every
symbolic function takes them as one flat vector ``theta`` so that a controller can run a
mismatched or re-identified model without regenerating code. This module owns that layout,
for the ``n`` links moved by the ``n`` joints of the chain (link ``k`` is the child of joint
``k``)::

    theta = [m_1, cx_1, cy_1, cz_1, Ixx_1, Ixy_1, Ixz_1, Iyy_1, Iyz_1, Izz_1,
             ...,
             m_n, ..., Izz_n,
             g0]

with the mass ``m`` (kg), the centre of mass ``c`` (m) in the link frame and the inertia
(kg m^2) about the centre of mass with axes parallel to the link frame; ``g0`` (m/s^2) is
gravity along -z of the URDF's root link. Links hanging off the chain by fixed joints (a
flange, a tool) keep the URDF's numbers as constants. No I/O here: reading and validating
the URDF and its side file is done in :mod:`codegen.robot_file`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from .friction import JointFriction

__all__ = ["LINK_FIELDS", "SpatialLink", "SpatialParameters", "spatial_theta_size"]

#: The ten inertial parameters of one link, in their order within ``theta``.
LINK_FIELDS = ("m", "cx", "cy", "cz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")


@dataclass(frozen=True)
class SpatialLink:
    """The inertial parameters of one moving link of a spatial arm.

    Parameters
    ----------
    name : str
        URDF link name.
    joint : str
        URDF name of the revolute joint that moves it (the link is the joint's child).
    mass : float
        Mass, kg.
    com : tuple of 3 float
        Centre of mass in the link frame, m.
    inertia : tuple of 6 float
        ``(Ixx, Ixy, Ixz, Iyy, Iyz, Izz)`` about the centre of mass, axes parallel to the
        link frame, kg m^2.
    """

    name: str
    joint: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]

    def vector(self) -> list[float]:
        """The link's ten entries of ``theta`` in :data:`LINK_FIELDS` order."""
        return [float(self.mass), *map(float, self.com), *map(float, self.inertia)]


@dataclass(frozen=True)
class SpatialParameters:
    """A fixed-base spatial arm: URDF text, the chain root -> tip and the default ``theta``.

    Parameters
    ----------
    urdf : str
        The URDF document (text), as read from the robot file.
    root, tip : str
        Names of the base link (fixed to the world) and of the last link of the chain.
    links : tuple of SpatialLink
        The ``n`` moving links of the chain, from the root outwards.
    g0 : float
        Gravity, m/s^2, along -z of the URDF's root link.
    joint_limits : tuple of (float, float)
        Lower and upper position limit of each joint, rad.
    velocity_limits, effort_limits : tuple of float
        Speed (rad/s) and torque (N m) limit of each joint; ``inf`` where the URDF gives none.
    name : str
        Robot name (the prefix of generated symbols).
    source : str, optional
        File the robot was read from, for messages.
    friction : JointFriction, optional
        The joints' friction the robot file states (``[friction]``, e.g. identified); None: none.
    """

    urdf: str = field(repr=False)
    root: str
    tip: str
    links: tuple[SpatialLink, ...]
    g0: float = 9.81
    joint_limits: tuple[tuple[float, float], ...] = ()
    velocity_limits: tuple[float, ...] = ()
    effort_limits: tuple[float, ...] = ()
    name: str = field(default="arm", compare=False)
    source: str | None = field(default=None, compare=False)
    friction: JointFriction | None = None

    @property
    def n(self) -> int:
        """Number of joints of the chain."""
        return len(self.links)

    @property
    def link_names(self) -> tuple[str, ...]:
        """URDF names of the moving links, link 1 first."""
        return tuple(link.name for link in self.links)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """URDF names of the revolute joints, joint 1 first."""
        return tuple(link.joint for link in self.links)

    #: What ``theta`` holds and in which units, for generated headers and messages.
    theta_layout = "per link [m, c_x, c_y, c_z, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz], then g0"
    theta_units = "kg, m (COM in the link frame), kg m^2 (about the COM), m/s^2"

    @property
    def theta_positive(self) -> tuple[int, ...]:
        """Indices of the entries of ``theta`` that must be > 0: the link masses."""
        return tuple(len(LINK_FIELDS) * k for k in range(self.n))

    def vector(self) -> list[float]:
        """The flat parameter vector ``theta`` (length ``10 n + 1``), values from the URDF."""
        return [v for link in self.links for v in link.vector()] + [float(self.g0)]

    def scaled(self, mass_factor: float = 1.0, inertia_factor: float = 1.0) -> SpatialParameters:
        """A copy with every mass and every inertia about the COM multiplied (model mismatch).

        The centres of mass are kept, as the planar :meth:`ArmParameters.scaled` keeps ``h``.
        """
        for value, label in ((mass_factor, "mass_factor"), (inertia_factor, "inertia_factor")):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be > 0 and finite, got {value}")
        links = tuple(replace(k, mass=k.mass * mass_factor, inertia=tuple(i * inertia_factor for i in k.inertia))
                      for k in self.links)
        return replace(self, links=links)


def spatial_theta_size(n: int) -> int:
    """Length of ``theta`` for an ``n``-joint spatial arm."""
    return len(LINK_FIELDS) * n + 1
