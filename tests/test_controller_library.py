"""The compiled controller library against the symbolic functions and the paper's residual properties."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from codegen.binding import Controller, ControllerConfig, ControllerError, Mode
from codegen.build import library_path
from cosim.scenario import load_scenario

pytestmark = pytest.mark.compiler
RNG = np.random.default_rng(3)


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


def _config(paper, **overrides) -> ControllerConfig:
    cfg = ControllerConfig(**{**paper.controller.__dict__})
    for k, v in overrides.items():
        setattr(cfg, k, v)
    return cfg


def _hold(paper, rigid_plant, tau_ext, seconds=1.0, **overrides):
    """Closed loop at q_d with an external torque on the plant; returns the residual history."""
    cfg = _config(paper, threshold=1e3, **overrides)  # stay in free motion
    ctl = Controller(cfg)
    plant = rigid_plant(cfg.q_d)
    rs = []
    for k in range(int(seconds / cfg.Ts)):
        out = ctl.step(k * cfg.Ts, plant.x[:2])
        rs.append(list(out.r))
        plant.step(np.array(out.tau[:]) + tau_ext, cfg.Ts)
    return np.array(rs), cfg


def test_residual_has_unit_dc_gain_eq_7(paper, rigid_plant):
    tau_ext = np.array([0.03, -0.05])
    r, _ = _hold(paper, rigid_plant, tau_ext, seconds=4.0)
    np.testing.assert_allclose(r[-1], tau_ext, rtol=1e-4)


def test_residual_is_first_order_with_differentiated_velocity_eq_7(paper, rigid_plant):
    """With velocity from the encoder difference (the paper's choice) r follows K/(s+K):
    the discrete step response 1 - (1 - K Ts)^k of the Euler-integrated eq. (5)."""
    tau_ext = np.array([0.03, -0.05])
    r, cfg = _hold(paper, rigid_plant, tau_ext, seconds=0.2, estimator="difference")
    k = np.arange(1, 60)  # while the arm has barely moved
    # The backward difference is the velocity half a sample back, hence the exponent k - 1/2.
    expected = 1 - (1 - cfg.K[0] * cfg.Ts) ** (k - 0.5)
    np.testing.assert_allclose(r[k, 1] / tau_ext[1], expected, atol=0.003)


def test_force_on_link_1_leaves_r2_zero_eq_8(paper, rigid_plant, functions, robot):
    d1, Fy = 0.1, 0.4  # eq. (9): tau_c = (d1 Fy, 0)
    r, _ = _hold(paper, rigid_plant, np.array([d1 * Fy, 0.0]), seconds=4.0)
    assert r[-1, 0] == pytest.approx(d1 * Fy, rel=1e-4)
    assert np.max(np.abs(r[:, 1])) < 1e-3 * d1 * Fy


def test_difference_estimator_selectable(paper, rigid_plant):
    r, _ = _hold(paper, rigid_plant, np.array([0.03, -0.05]), seconds=4.0, estimator="difference")
    np.testing.assert_allclose(r[-1], [0.03, -0.05], rtol=1e-3)


def _state_bytes(ctl):
    return bytes(memoryview(ctl.state).cast("B"))


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [0.0, np.inf]])
def test_nan_input_rejected_and_state_kept(paper, bad):
    ctl = Controller(_config(paper, threshold=1e3))  # readings without a plant: no detection wanted
    ctl.step(0.0, [0.0, 0.0])
    ctl.step(1e-3, [1e-3, 0.0])
    before = _state_bytes(ctl)
    with pytest.raises(ControllerError, match="ERR_INPUT"):
        ctl.step(2e-3, bad)
    assert _state_bytes(ctl) == before
    assert ctl.step(2e-3, [2e-3, 0.0]).mode == Mode.FREE  # still usable


def test_time_step_must_be_one_sample(paper):
    ctl = Controller(_config(paper))
    ctl.step(0.0, [0.0, 0.0])
    with pytest.raises(ControllerError, match="ERR_TIME"):
        ctl.step(0.5, [0.0, 0.0])


@pytest.mark.parametrize("field,value,message", [
    ("K", [50.0, 2500.0], "K must satisfy K\\*\\(max_missed \\+ 1\\)\\*Ts < 2"),
    ("Ts", 0.0, "Ts must be > 0"),
    ("threshold", -1.0, "threshold must be > 0"),
])
def test_bad_parameters_rejected_by_c(paper, field, value, message):
    with pytest.raises(ControllerError, match=message):
        Controller(_config(paper, **{field: value}))


def test_theta_with_negative_mass_rejected(paper):
    theta = list(paper.controller.theta)
    theta[0] = -0.1
    with pytest.raises(ControllerError, match="theta"):
        Controller(_config(paper, theta=theta))


def test_wrong_array_size_names_field(paper):
    with pytest.raises(ValueError, match=r"ControllerConfig\.K must have 2 values for robot arm2r, got 3"):
        Controller(_config(paper, K=[1.0, 2.0, 3.0]))


def test_two_instances_are_independent(paper, rigid_plant):
    a, b = Controller(_config(paper)), Controller(_config(paper, K=[20.0, 20.0]))
    for k in range(50):
        ra = a.step(k * 1e-3, [1e-3 * k, 0.0]).r[0]
        rb = b.step(k * 1e-3, [1e-3 * k, 0.0]).r[0]
    assert ra != rb
    c = Controller(_config(paper))
    for k in range(50):
        rc = c.step(k * 1e-3, [1e-3 * k, 0.0]).r[0]
    assert rc == ra  # deterministic, no shared state


def test_struct_layout_checked():
    lib = ctypes.CDLL(str(library_path()))
    sizes = (ctypes.c_int * 3)()
    assert lib.sensorless_struct_sizes(sizes) == 0 and min(sizes) > 0
