"""The controller's model friction (``controller.friction``, eq. (5) and the observer take tau - tau_f(v)):
the library evaluates the generated friction law only when some coefficient is nonzero (a law with every
b_i = c_i = 0 gives 0 exactly), so such a friction must give the outputs of no friction bit for bit, and a
nonzero coefficient must still act, by the law's torque."""

from __future__ import annotations

import ctypes as C
import dataclasses

import numpy as np
import pytest

from codegen.binding import Controller
from cosim.master import simulate
from cosim.scenario import load_scenario

pytestmark = [pytest.mark.compiler]


@pytest.fixture(scope="module")
def readings():
    scenario = load_scenario("paper")
    data, _ = simulate(scenario, stop_time=0.5)  # free motion: the arm swings up, v of order 1 rad/s
    return scenario.controller, np.ascontiguousarray(data["state.q_meas"])


def _residuals(cfg, q) -> np.ndarray:
    ctl = Controller(cfg)
    return np.array([list(ctl.step(k * cfg.Ts, qk).r) for k, qk in enumerate(q)])


def test_friction_with_zero_coefficients_is_no_friction_bit_for_bit(readings):
    cfg, q = readings
    zero = dataclasses.replace(cfg, friction=[0.0, 0.0, 0.0, 0.0, 0.05])  # v_s > 0, no b_i or c_i
    np.testing.assert_array_equal(_residuals(zero, q), _residuals(dataclasses.replace(cfg, friction=None), q))


def test_a_nonzero_viscous_coefficient_enters_the_residual_as_its_torque(readings):
    """With b_1 > 0 the model takes tau - b_1 v_1 as the torque that moved the frictionless plant, so
    the residual of eq. (5), r = M ddq + c + g - (tau - tau_f), moves by about +b_1 v_1 on joint 1."""
    cfg, q = readings
    b = 0.05
    plain = _residuals(dataclasses.replace(cfg, friction=None), q)
    viscous = _residuals(dataclasses.replace(cfg, friction=[b, 0.0, 0.0, 0.0, 0.05]), q)
    v1 = np.zeros(len(q))
    v1[10:-10] = (q[20:, 0] - q[:-20, 0]) / (20 * cfg.Ts)  # over 20 ms: the encoder's counts average out
    late = slice(200, 450)  # after the residual's time constant 1/K = 20 ms and the encoder's start-up
    shift = viscous[late, 0] - plain[late, 0]
    assert np.abs(shift).max() > 0.5 * b * np.abs(v1[late]).max()
    np.testing.assert_allclose(shift, b * v1[late], atol=0.2 * b * np.abs(v1[late]).max())


def test_the_friction_decision_is_taken_when_the_parameters_are_set(readings):
    """The library decides once, in sensorless_init, whether the friction law acts (state.friction_on):
    a state set up with zero friction and then set up again with b_1 > 0 evaluates the law (the residuals
    of a controller set up with that friction from the start, bit for bit), and back again."""
    cfg, q = readings
    zero = dataclasses.replace(cfg, friction=[0.0, 0.0, 0.0, 0.0, 0.05])
    viscous = dataclasses.replace(cfg, friction=[0.05, 0.0, 0.0, 0.0, 0.05])
    ctl = Controller(zero)
    assert ctl.state.friction_on == 0

    def reinit(config):
        params = config.to_struct()
        assert ctl.lib.sensorless_init(C.byref(ctl._state), C.byref(params), None, 0) == 0
        return np.array([list(ctl.step(k * cfg.Ts, qk).r) for k, qk in enumerate(q)])

    on = reinit(viscous)
    assert ctl.state.friction_on == 1
    np.testing.assert_array_equal(on, _residuals(viscous, q))
    assert not np.array_equal(on, _residuals(zero, q))
    off = reinit(zero)
    assert ctl.state.friction_on == 0
    np.testing.assert_array_equal(off, _residuals(zero, q))


def test_a_state_whose_friction_flag_is_not_0_or_1_is_refused(readings):
    cfg, q = readings
    ctl = Controller(cfg)
    ctl.step(0.0, q[0])
    ctl.state.friction_on = 2
    assert ctl.step(cfg.Ts, q[1], strict=False) is not None and ctl.status == 7  # SENSORLESS_ERR_STATE
