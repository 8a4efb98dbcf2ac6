"""Every bundled planar arm's symbolic model against Pinocchio, an independent rigid-body library.

The Pinocchio model is built here from the robot file's numbers alone: revolute-z joints,
link k along -y of its frame (the planar model's ``q = 0`` hangs straight down), the next
joint at ``(0, -l_k, 0)``, the centre of mass at ``(0, -h_k, 0)``, ``I_k`` about z, gravity
along -y. Inertia about x and y does not act in planar motion; it is set to ``I_k`` too.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from pinocchio_oracle import assert_terms_match, reference_terms

from codegen.robot_file import ROBOTS_DIR, load_robot
from symbolic import ArmParameters, PlanarArm

PLANAR = sorted(p.stem for p in ROBOTS_DIR.glob("*.toml") if isinstance(load_robot(p), ArmParameters))


def pin_planar(params: ArmParameters):
    model = pin.Model()
    parent, placement = 0, pin.SE3.Identity()
    for k, link in enumerate(params.links, start=1):
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{k}")
        inertia = pin.Inertia(link.m, np.array([0.0, -link.h, 0.0]), np.eye(3) * link.I)
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
        placement = pin.SE3(np.eye(3), np.array([0.0, -link.l, 0.0]))
    model.gravity.linear[:] = [0.0, -params.g0, 0.0]
    return model, model.createData()


def test_every_planar_robot_file_is_checked():
    assert "arm2r" in PLANAR


@pytest.mark.parametrize("name", PLANAR)
def test_planar_terms_match_pinocchio(name):
    params = load_robot(name)
    arm, (model, data) = PlanarArm(params.n), pin_planar(params)
    exprs = [arm.M, arm.c, arm.g, arm.alpha, arm.p, arm.forward_dynamics()]
    f = ca.Function("f", [arm.q, arm.dq, arm.tau, arm.theta], exprs)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q, dq, tau = rng.uniform(-np.pi, np.pi, params.n), rng.uniform(-3, 3, params.n), rng.uniform(-1, 1, params.n)
        M, c, g, alpha, p, ddq = (np.array(o).squeeze(axis=-1) if o.shape[1] == 1 else np.array(o)
                                  for o in f(q, dq, tau, params.vector()))
        assert_terms_match({"M": M, "c": c, "g": g, "alpha": alpha, "p": p, "ddq": ddq},
                           reference_terms(model, data, q, dq, tau))
