"""Pinocchio as the independent reference for joint-space dynamics (test helper, not a test).

Pinocchio (``pin``) is a rigid-body library of its own; the code under test never imports it.
:func:`pinocchio_model` builds the model of any robot file's parameters (a spatial arm from its
URDF text; a planar arm from its numbers alone), :func:`reference_terms` gives the terms the
symbolic models and the generated C must match, and :func:`assert_close` is the relative
comparison the tests use (1e-9 of the reference's size).

A planar arm becomes revolute-z joints with link k along -y of its frame (the planar model's
``q = 0`` hangs straight down), the next joint at ``(0, -l_k, 0)``, the centre of mass at
``(0, -h_k, 0)``, ``I_k`` about z and gravity along -y; inertia about x and y does not act in
planar motion and is set to ``I_k`` too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from symbolic.parameters import ArmParameters
from symbolic.spatial_parameters import SpatialParameters

RTOL = 1e-9


def pinocchio_model(params: ArmParameters | SpatialParameters, mass_factor: float = 1.0,
                    inertia_factor: float = 1.0) -> tuple[pin.Model, pin.Data]:
    """Pinocchio's model of the robot, its masses and inertias (about the COM) scaled if asked."""
    if isinstance(params, SpatialParameters):
        model = pin.buildModelFromXML(params.urdf)
        model.gravity.linear[:] = [0.0, 0.0, -params.g0]
    else:
        model = pin.Model()
        parent, placement = 0, pin.SE3.Identity()
        for k, link in enumerate(params.links, start=1):
            parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{k}")
            model.appendBodyToJoint(parent, pin.Inertia(link.m, np.array([0.0, -link.h, 0.0]), np.eye(3) * link.I),
                                    pin.SE3.Identity())
            placement = pin.SE3(np.eye(3), np.array([0.0, -link.l, 0.0]))
        model.gravity.linear[:] = [0.0, -params.g0, 0.0]
    for k in range(1, model.njoints):
        old = model.inertias[k]
        model.inertias[k] = pin.Inertia(old.mass * mass_factor, old.lever, old.inertia * inertia_factor)
    return model, model.createData()


@dataclass(frozen=True)
class RigidBodyTerms:
    """Joint-space terms at one state: M (kg m^2), c, g, alpha of eq. (4) (N m), p (kg m^2/s), ddq (rad/s^2)."""

    M: np.ndarray
    c: np.ndarray
    g: np.ndarray
    alpha: np.ndarray
    p: np.ndarray
    ddq: np.ndarray


def reference_terms(model: pin.Model, data: pin.Data, q, dq, tau) -> RigidBodyTerms:
    """The terms from Pinocchio's CRBA, RNEA, Coriolis matrix and ABA.

    ``alpha = g + C dq - M_dot dq = g - C^T dq`` since Pinocchio's C satisfies ``M_dot = C + C^T``.
    """
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T  # Pinocchio fills the upper triangle
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    C = pin.computeCoriolisMatrix(model, data, q, dq).copy()
    c = pin.nonLinearEffects(model, data, q, dq) - g
    return RigidBodyTerms(M=M, c=c, g=g, alpha=g - C.T @ dq, p=M @ dq, ddq=pin.aba(model, data, q, dq, tau).copy())


def assert_close(actual, reference, rtol: float = RTOL) -> None:
    """Relative agreement, with the absolute floor scaled by the reference's size."""
    reference = np.asarray(reference)
    np.testing.assert_allclose(actual, reference, rtol=rtol, atol=rtol * max(np.max(np.abs(reference)), 1e-300))


def assert_terms_match(actual: dict, reference: RigidBodyTerms, rtol: float = RTOL) -> None:
    """Every term named in ``actual`` (``{"M": ..., "c": ...}``) against the reference."""
    for name, value in actual.items():
        try:
            assert_close(value, getattr(reference, name), rtol)
        except AssertionError as exc:
            raise AssertionError(f"{name}: {exc}") from None
