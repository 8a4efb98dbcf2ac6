"""The compiled point law (Sect. III at a contact point the scenario gives) against Pinocchio.

``<robot>_identify_point`` is evaluated as it runs in the controller library (the generated C,
called by name), with ``r = J_c^T F`` built from Pinocchio's frame Jacobian at the same point:
it must isolate the struck link (eq. 8) and return F where J_k has rank 3. The controller
accepts ``contact_model = "point"`` only on a robot whose laws have the point law, and refuses a
non-finite point, naming the field.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from pinocchio_oracle import pinocchio_model

from codegen.binding import Controller, ControllerConfig, ControllerError, GeneratedFunction, structs
from codegen.build import library_path
from codegen.robot_file import bundled_robots, load_robot
from symbolic.spatial_identification import IDENT_SPATIAL_OUTPUTS, SIGMA_FLOOR
from symbolic.spatial_parameters import SpatialParameters

SPATIAL = [r for r in bundled_robots() if isinstance(load_robot(r), SpatialParameters)]
PLANAR = [r for r in bundled_robots() if r not in SPATIAL]
THRESHOLD = 0.05  # N m


def _library_or_skip(robot: str):
    if not library_path(robot).exists():
        pytest.skip(f"{library_path(robot)} not built (make codegen)")


def _contact_torque(params, q, k, offset, force):
    """r = J_c^T F (eq. 2) of the force ``force`` (N, root frame) at ``offset`` (m, link k's frame), and the point."""
    model, data = pinocchio_model(params)
    frame = model.getFrameId(params.link_names[k - 1])
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J6 = pin.getFrameJacobian(model, data, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    R, p = data.oMf[frame].rotation, data.oMf[frame].translation
    Jc = J6[:3] - pin.skew(R @ offset) @ J6[3:]
    return Jc.T @ force, p + R @ offset, Jc


@pytest.mark.parametrize("robot", SPATIAL)
def test_compiled_point_law_recovers_the_force_at_the_given_point(robot):
    """Over random poses and links 3..n: the estimate names link k and returns F (and the point) where
    identifiable; the default contact point is each link's tip."""
    _library_or_skip(robot)
    params = load_robot(robot)
    law = GeneratedFunction(f"{robot}_identify_point", robot=robot)
    n = params.n
    assert len(structs(robot).sizes.contact_point) == 3 * n
    rng = np.random.default_rng(3)
    lo, hi = np.array(params.joint_limits).T
    identified = 0
    for _ in range(60):
        q, k = rng.uniform(lo, hi), int(rng.integers(3, n + 1))
        points = rng.uniform(-0.06, 0.06, (3, n))
        points[:, k - 1] = rng.uniform(0.05, 0.1, 3) * rng.choice([-1, 1], 3)  # off joint k's axis
        force = rng.uniform(-30, 30, 3)
        r, point, Jc = _contact_torque(params, q, k, points[:, k - 1], force)
        if abs(r[k - 1]) < 10 * THRESHOLD:  # eq. (8) cannot see link k when r_k is at the noise level
            continue
        est = dict(zip(IDENT_SPATIAL_OUTPUTS, law(q, r, np.full(n, THRESHOLD), params.vector(), points)[0],
                       strict=True))
        assert est["link"] == k
        np.testing.assert_allclose([est["point_x"], est["point_y"], est["point_z"]], point, atol=1e-12)
        sigma = np.linalg.svd(Jc[:, :k], compute_uv=False)[2]
        assert est["identifiable"] == (sigma > SIGMA_FLOOR)
        if est["identifiable"]:
            identified += 1
            np.testing.assert_allclose([est["force_x"], est["force_y"], est["force_z"]], force,
                                       rtol=0, atol=1e-9 * np.abs(force).max() / sigma)
    assert identified >= 10


@pytest.mark.parametrize("robot", SPATIAL)
def test_controller_takes_a_point_and_refuses_a_non_finite_one(robot):
    _library_or_skip(robot)
    params = load_robot(robot)
    n = params.n
    base = dict(theta=params.vector(), Ts=1e-3, K=[50.0] * n, threshold=THRESHOLD, q_d=[0.0] * n, Kp=[9.0] * n,
                Kd=[6.0] * n, v_threshold=0.015, dwell=0.2, f_d=0.5, s_amplitude=0.0, s_frequency=0.0,
                gains=[2.0, 1.0, 0.1, 0.1], observer_omega=120.0, contact_model="point", robot=robot)
    Controller(ControllerConfig(**base)).step(0.0, [0.0] * n)
    bad = [0.0] * (3 * n)
    bad[4] = float("nan")
    with pytest.raises(ControllerError, match="contact_point must be finite"):
        Controller(ControllerConfig(**base, contact_point=bad))


@pytest.mark.parametrize("robot", PLANAR[:1])
def test_planar_robot_has_no_point_law(robot):
    """A planar arm's library has no point law: contact_model 2 is a parameter error naming the field."""
    _library_or_skip(robot)
    params = load_robot(robot)
    n = params.n
    assert structs(robot).sizes.contact_point == ()
    config = ControllerConfig(theta=params.vector(), Ts=1e-3, K=[50.0] * n, threshold=0.02, q_d=[0.0] * n,
                              Kp=[9.0] * n, Kd=[6.0] * n, v_threshold=0.015, dwell=0.2, f_d=0.1, s_amplitude=0.0,
                              s_frequency=0.0, gains=[2.0, 1.0, 0.1, 0.1], observer_omega=120.0,
                              contact_model="point", robot=robot)
    with pytest.raises(ControllerError, match="contact_model must be 0 or 1"):
        Controller(config)
