"""The numpy evaluation of a CasADi function's algorithm equals CasADi's own, point by point."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from codegen.robot_file import load_robot
from cosim.decimate import BINS, envelope
from cosim.summary import _joints_function
from symbolic.arm import PlanarArm
from symbolic.vectorized import evaluate


@pytest.mark.parametrize("robot", ["arm2r", "arm3r"])
def test_kinematics_and_energy_equal_casadi_map(robot):
    params = load_robot(robot)
    arm = PlanarArm(params.n)
    rng = np.random.default_rng(3)
    q, dq = rng.normal(size=(params.n, 50)), rng.normal(size=(params.n, 50))
    theta = np.array(params.vector())
    joints = _joints_function(params.n)
    by_point = np.stack([np.array(joints(q[:, p], theta)).ravel(order="F") for p in range(50)], axis=1)
    np.testing.assert_array_equal(evaluate(joints, q, theta)[0], by_point)  # the same operations
    energy = ca.Function("E", [arm.q, arm.dq, arm.theta], [arm.energy])
    np.testing.assert_allclose(evaluate(energy, q, dq, theta)[0][0], np.array(energy.map(50)(q, dq, theta)).ravel(),
                               rtol=1e-14, atol=1e-15)


def test_an_operation_without_numpy_counterpart_is_refused():
    x = ca.SX.sym("x")
    with pytest.raises(NotImplementedError, match="no numpy counterpart"):
        evaluate(ca.Function("f", [x], [ca.if_else(x > 0, x, -x)]), np.ones((1, 3)))


def test_envelope_keeps_every_extreme_and_gap_of_a_long_line():
    t = np.arange(200_000) * 1e-3
    y = np.sin(t) + 0.01 * np.sin(900 * t)
    y[1234] = 5.0  # a one-sample spike
    y[50_000:50_010] = np.nan  # a gap
    td, yd = envelope(t, y)
    assert len(td) <= 5 * BINS and np.all(np.diff(td) > 0)
    assert np.nanmax(yd) == 5.0 and np.nanmin(yd) == np.nanmin(y)
    assert np.isnan(yd).any() and td[np.isnan(yd)][0] == t[50_000]
    # every kept sample is a real one, and each slice's range is kept
    idx = np.searchsorted(t, td)
    np.testing.assert_array_equal(yd, y[idx])
    _, short_y = envelope(t[:100], y[:100])
    np.testing.assert_array_equal(short_y, y[:100])  # a short line is drawn as it is
