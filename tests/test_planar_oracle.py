"""Every bundled planar arm's symbolic model against Pinocchio, an independent rigid-body library.

The Pinocchio model is built from the robot file's numbers alone (:mod:`pinocchio_oracle`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from pinocchio_oracle import assert_terms_match, pinocchio_model, reference_terms

from codegen.robot_file import ROBOTS_DIR, load_robot
from symbolic import ArmParameters, PlanarArm

PLANAR = sorted(p.stem for p in ROBOTS_DIR.glob("*.toml") if isinstance(load_robot(p), ArmParameters))


def test_every_planar_robot_file_is_checked():
    assert "arm2r" in PLANAR


@pytest.mark.parametrize("name", PLANAR)
def test_planar_terms_match_pinocchio(name):
    params = load_robot(name)
    arm, (model, data) = PlanarArm(params.n), pinocchio_model(params)
    exprs = [arm.M, arm.c, arm.g, arm.alpha, arm.p, arm.forward_dynamics()]
    f = ca.Function("f", [arm.q, arm.dq, arm.tau, arm.theta], exprs)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q, dq, tau = rng.uniform(-np.pi, np.pi, params.n), rng.uniform(-3, 3, params.n), rng.uniform(-1, 1, params.n)
        M, c, g, alpha, p, ddq = (np.array(o).squeeze(axis=-1) if o.shape[1] == 1 else np.array(o)
                                  for o in f(q, dq, tau, params.vector()))
        assert_terms_match({"M": M, "c": c, "g": g, "alpha": alpha, "p": p, "ddq": ddq},
                           reference_terms(model, data, q, dq, tau))
