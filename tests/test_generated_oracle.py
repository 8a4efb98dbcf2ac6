"""Every bundled robot's generated dynamics C against Pinocchio, an independent rigid-body library.

``generated/<name>_dynamics.c`` compiled alone and loaded with ``casadi.external`` (the host
contract a user relies on) must give Pinocchio's M, c, g, alpha of eq. (4), p and forward
dynamics to 1e-9 relative, at random states (inside the joint limits of a spatial arm).
"""

from __future__ import annotations

import subprocess

import casadi as ca
import numpy as np
import pytest
from pinocchio_oracle import assert_terms_match, pinocchio_model, reference_terms

from codegen.build import GENERATED
from codegen.robot_file import bundled_robots, load_robot
from symbolic.spatial_parameters import SpatialParameters

pytestmark = pytest.mark.compiler
#: contract function suffix -> (its inputs, the reference term it returns)
CONTRACT = {"mass_matrix": ("q", "M"), "coriolis": ("q dq", "c"), "gravity": ("q", "g"), "alpha": ("q dq", "alpha"),
            "momentum": ("q dq", "p"), "forward_dynamics": ("q dq tau", "ddq")}


@pytest.mark.parametrize("robot", bundled_robots())
def test_generated_dynamics_match_pinocchio(robot, tmp_path):
    params = load_robot(robot)
    lib = tmp_path / f"lib{robot}_dynamics.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O1", str(GENERATED / f"{robot}_dynamics.c"), "-o", str(lib)],
                   check=True)
    functions = {term: (inputs.split(), ca.external(f"{params.name}_{suffix}", str(lib)))
                 for suffix, (inputs, term) in CONTRACT.items()}
    model, data = pinocchio_model(params)
    rng = np.random.default_rng(11)
    lo, hi = np.array(params.joint_limits).T if isinstance(params, SpatialParameters) else (-np.pi, np.pi)
    for _ in range(5):
        state = {"q": rng.uniform(lo, hi, params.n), "dq": rng.uniform(-2, 2, params.n),
                 "tau": rng.uniform(-5, 5, params.n)}
        actual = {term: np.array(f(*(state[i] for i in inputs))).squeeze() for term, (inputs, f) in functions.items()}
        assert_terms_match(actual, reference_terms(model, data, state["q"], state["dq"], state["tau"]))
