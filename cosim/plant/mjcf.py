"""A robot file as MJCF: the model the MuJoCo plant FMU loads from its ``resources/``.

MuJoCo must simulate the same arm the controller is generated from, so nothing here is
inferred from geometry: every moving body carries an explicit inertial (the compiler's
``inertiafromgeom`` is off), joints have no armature, damping or friction loss (the FMU sets
``damping`` and ``frictionloss`` from its parameters) and no limits (the native plant has none).

- A planar robot (``codegen/robots/arm2r.toml``) becomes a chain of bodies in the x-y plane
  with hinges about z, gravity ``g0`` along -y, ``q = 0`` hanging down (the conventions of
  :mod:`symbolic.arm`): link k's body sits at joint k, its centre of mass at ``(0, -h_k, 0)``,
  its inertia ``I_k`` about z (the two out-of-plane moments, which planar motion never
  excites, are set equal to ``I_k`` so MuJoCo's positivity and triangle checks pass).
- A URDF robot (panda) goes through MuJoCo's own URDF import with ``fusestatic`` off, so
  every URDF link stays a body and keeps its URDF inertial (MuJoCo diagonalises the full
  inertia into principal moments and an ``iquat``: the same tensor); the joint order is the
  URDF chain's, which is the robot file's.

Collision geometry (the URDFs here have none): one capsule per link from its joint to the next
joint (a sphere where the two coincide), radius :data:`LINK_RADIUS` (the planar arms' links are
the segments of :mod:`symbolic.contact`, so theirs is 0.1 mm). Obstacles are
:data:`MAX_OBSTACLES` world geoms ``obstacle<k>`` whose shape, pose and size the FMU sets;
contact happens only through explicit ``<pair>`` elements ``pair<k>_<j>`` between obstacle k and
link j (every geom has ``contype = conaffinity = 0``): no self-collision, no base collision.
A body ``payload`` of zero mass sits at the tip (the FMU's ``payload`` parameter gives its mass).
The FMU reads the chain from the names: bodies and joints in chain order (:func:`chain_names`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np

from codegen.robot_file import load_robot
from cosim.scenario import MAX_OBSTACLES
from symbolic.parameters import ArmParameters

__all__ = ["LINK_RADIUS", "MAX_OBSTACLES", "Chain", "chain_names", "compile_model", "mjcf"]

#: Capsule radius of the links, m: planar arms (links are segments in the native plant), spatial arms.
LINK_RADIUS = {"planar": 1e-4, "spatial": 0.04}


@dataclass(frozen=True)
class Chain:
    """Names the FMU finds its chain by, in chain order (link 1 first).

    Attributes
    ----------
    bodies, joints, geoms : tuple of str
        The moving bodies, their hinges and their collision capsules.
    tip : str
        The body the payload hangs on (the robot file's tip).
    planar : bool
        Whether the link parameters m, l, I, h are FMU parameters (planar arms).
    """

    bodies: tuple[str, ...]
    joints: tuple[str, ...]
    geoms: tuple[str, ...]
    tip: str
    planar: bool


def chain_names(robot: str) -> Chain:
    """The chain of ``robot``'s MJCF (a robot name or file)."""
    params = load_robot(robot)
    n = params.n
    if isinstance(params, ArmParameters):
        return Chain(tuple(f"link{k}" for k in range(1, n + 1)), tuple(f"joint{k}" for k in range(1, n + 1)),
                     tuple(f"link{k}_capsule" for k in range(1, n + 1)), "tip", True)
    return Chain(tuple(link.name for link in params.links), tuple(link.joint for link in params.links),
                 tuple(f"{link.name}_capsule" for link in params.links), params.tip, False)


def _planar(params: ArmParameters) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.option.gravity = [0.0, -params.g0, 0.0]
    parent, offset = spec.worldbody, 0.0
    for k, link in enumerate(params.links, 1):
        body = parent.add_body(name=f"link{k}", pos=[0.0, -offset, 0.0], mass=link.m, ipos=[0.0, -link.h, 0.0],
                               inertia=[link.I] * 3, explicitinertial=True)
        body.add_joint(name=f"joint{k}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, 1.0])
        body.add_geom(name=f"link{k}_capsule", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      fromto=[0.0, 0.0, 0.0, 0.0, -link.l, 0.0], size=[LINK_RADIUS["planar"], 0, 0])
        parent, offset = body, link.l
    parent.add_body(name="tip", pos=[0.0, -offset, 0.0])
    return spec


def _spatial(params) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_string(params.urdf)
    spec.compiler.fusestatic = False
    spec.compiler.discardvisual = True
    spec.option.gravity = [0.0, 0.0, -params.g0]
    names = [link.name for link in params.links]
    for k, name in enumerate(names):
        body = spec.body(name)
        for joint in body.joints:
            joint.limited = joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE  # no limits, no actuators
        below = [b for b in body.bodies]  # the next joint's frame (or the fixed tip) is a child body
        end = np.asarray(below[0].pos) if below else np.zeros(3)
        if k + 1 < len(names) and spec.body(names[k + 1]) not in below:
            raise ValueError(f"{params.source}: link {names[k + 1]} is not a child of {name}")
        body.add_geom(name=f"{name}_capsule", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      fromto=[0.0, 0.0, 0.0, *end], size=[LINK_RADIUS["spatial"], 0, 0])
        if np.linalg.norm(end) < 1e-6:  # joint axes crossing: the link is a ball at its joint
            body.geoms[-1].type = mujoco.mjtGeom.mjGEOM_SPHERE
            body.geoms[-1].fromto = [np.nan] * 6
    return spec


def _build(robot: str) -> mujoco.MjSpec:
    params = load_robot(robot)
    spec = _planar(params) if isinstance(params, ArmParameters) else _spatial(params)
    spec.modelname = params.name
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.balanceinertia = False
    spec.compiler.autolimits = False
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    chain = chain_names(robot)
    for body in spec.bodies:  # no joint friction, damping or armature unless the FMU sets them
        for joint in body.joints:
            joint.armature, joint.frictionloss, joint.damping = 0.0, 0.0, [0.0, 0.0, 0.0]
        for geom in body.geoms:
            geom.contype = geom.conaffinity = 0
    spec.body(chain.tip).add_body(name="payload")
    for k in range(1, MAX_OBSTACLES + 1):
        spec.worldbody.add_geom(name=f"obstacle{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0],
                                pos=[0.0, 0.0, -100.0 * k], contype=0, conaffinity=0, rgba=[0.8, 0.3, 0.3, 0.5])
        for j, geom in enumerate(chain.geoms, 1):
            spec.add_pair(name=f"pair{k}_{j}", geomname1=geom, geomname2=f"obstacle{k}", condim=1)
    return spec


def _numbers(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _body(parent: ET.Element, body) -> None:
    """``body`` of a spec as MJCF under ``parent``, every number at full precision (MuJoCo's own
    writer rounds to 6 digits, which would change the URDF's inertias)."""
    el = ET.SubElement(parent, "body", {"name": body.name, "pos": _numbers(body.pos), "quat": _numbers(body.quat)})
    if body.mass > 0:
        inertial = {"pos": _numbers(body.ipos), "mass": repr(float(body.mass))}
        if np.isnan(body.fullinertia[0]):
            inertial |= {"quat": _numbers(body.iquat), "diaginertia": _numbers(body.inertia)}
        else:
            inertial["fullinertia"] = _numbers(body.fullinertia)
        ET.SubElement(el, "inertial", inertial)
    for joint in body.joints:
        ET.SubElement(el, "joint", {"name": joint.name, "type": "hinge", "pos": _numbers(joint.pos),
                                    "axis": _numbers(joint.axis)})
    for geom in body.geoms:
        _geom(el, geom)
    for child in body.bodies:
        _body(el, child)


def _geom(parent: ET.Element, geom) -> None:
    kind = {mujoco.mjtGeom.mjGEOM_SPHERE: "sphere", mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule"}[geom.type]
    attrs = {"name": geom.name, "type": kind, "contype": "0", "conaffinity": "0"}
    if np.isnan(geom.fromto[0]):
        attrs |= {"pos": _numbers(geom.pos), "quat": _numbers(geom.quat), "size": _numbers(geom.size[:1])}
    else:
        attrs |= {"fromto": _numbers(geom.fromto), "size": _numbers(geom.size[:1])}
    ET.SubElement(parent, "geom", attrs)


def mjcf(robot: str) -> str:
    """MJCF text of ``robot`` (a bundled name or a robot file), checked by compiling it."""
    spec = _build(robot)
    spec.compile()  # MuJoCo's checks (inertia, names, pairs) on the spec the text is written from
    root = ET.Element("mujoco", {"model": spec.modelname})
    ET.SubElement(root, "compiler", {"angle": "radian", "inertiafromgeom": "false", "balanceinertia": "false",
                                     "autolimits": "false", "fusestatic": "false"})
    ET.SubElement(root, "option", {"gravity": _numbers(spec.option.gravity), "integrator": "RK4"})
    world = ET.SubElement(root, "worldbody")
    for geom in spec.worldbody.geoms:
        _geom(world, geom)
    for body in spec.worldbody.bodies:
        _body(world, body)
    contact = ET.SubElement(root, "contact")
    for pair in spec.pairs:
        ET.SubElement(contact, "pair", {"name": pair.name, "geom1": pair.geomname1, "geom2": pair.geomname2,
                                        "condim": "1"})
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def compile_model(robot: str) -> mujoco.MjModel:
    """``robot``'s MJCF compiled by MuJoCo (as the FMU will), e.g. to read masses back."""
    return mujoco.MjModel.from_xml_string(mjcf(robot))
