"""The controller after a bad sample: it recovers, and a state it did not write is refused.

A caller that gets an error holds the last torque and calls again at the next sample. These
tests put one bad reading (NaN, or an encoder glitch far from the estimate) into the paper's
closed loop with the plant FMU and check that every later step is OK and that detection,
isolation and the switch to the hybrid law happen as in the clean run; a gap longer than the
tolerated number of missed samples is ERR_TIME; a state never initialised, random bytes or a
corrupted field is ERR_STATE, never a step.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np
import pytest

from codegen.binding import (
    Controller,
    ControllerConfig,
    ControllerError,
    GeneratedFunction,
    Mode,
    load_library,
    structs,
)
from cosim.master import default_plant, required_inputs, required_outputs
from cosim.plant.fmu import PlantFMU
from cosim.scenario import ScenarioError, from_mapping, load_scenario
from symbolic.identification import isolated_link

pytestmark = pytest.mark.compiler
OK, ERR_INPUT, ERR_TIME, ERR_DEGENERATE, ERR_STATE = 0, 3, 4, 6, 7
PAPER = load_scenario("paper")
State = structs().State
STOP = 3.5  # s: past the paper's switch to the hybrid law (3.116 s)


@dataclass
class Loop:
    """What a closed loop did: status, mode and detected link per step."""

    status: np.ndarray
    mode: np.ndarray
    link: np.ndarray

    def first(self, mode: int) -> float:
        """Time of the first step in ``mode``, s."""
        return float(np.argmax(self.mode == mode)) * PAPER.sample_time


def _closed_loop(fault=None, estimator: str = "observer") -> Loop:
    """The paper's loop on the FMI 3.0 plant; ``fault(k, q)`` may replace the reading of step k.

    On an error the torque of the last good step is held, as the header says to.
    """
    config = ControllerConfig(**{**PAPER.controller.__dict__, "estimator": estimator})
    ctl, Ts = Controller(config), config.Ts
    steps = round(STOP / Ts)
    status, mode, link = np.zeros(steps, int), np.zeros(steps, int), np.zeros(steps, int)
    tau = np.zeros(2)
    with PlantFMU(default_plant()) as plant:
        plant.setup(PAPER.plant_parameters)
        plant.select(list(required_inputs(PAPER.robot.n)), list(required_outputs(PAPER.robot.n)))
        for k in range(steps):
            q = plant.read()
            if fault is not None:
                q = fault(k, q)
            out = ctl.step(k * Ts, q, strict=False)
            status[k] = ctl.status
            if ctl.status in (OK, ERR_DEGENERATE):
                tau = np.array(out.tau[:])
                mode[k], link[k] = out.mode, out.detected_link
            else:
                mode[k], link[k] = mode[k - 1], link[k - 1]
            plant.step(k * Ts, Ts, tau)
    return Loop(status, mode, link)


BAD_AT = 300  # step: free motion, 0.3 s


def _nan(k, q):
    return np.array([q[0], np.nan]) if k == BAD_AT else q


def _glitch(k, q):
    return np.array([q[0], 100.0]) if k == BAD_AT else q  # one encoder-bus glitch on joint 2, rad


@pytest.fixture(scope="module")
def clean():
    return {e: _closed_loop(estimator=e) for e in ("observer", "difference", "filtered")}


@pytest.mark.cosim
@pytest.mark.parametrize("estimator", ["observer", "difference", "filtered"])
@pytest.mark.parametrize("fault", [_nan, _glitch], ids=["nan", "glitch"])
def test_one_bad_reading_in_the_closed_loop_is_rejected_and_the_loop_recovers(clean, fault, estimator):
    run, ref = _closed_loop(fault, estimator), clean[estimator]
    assert (ref.status == OK).all()
    assert run.status[BAD_AT] == ERR_INPUT
    later = np.delete(run.status, BAD_AT)
    assert (later == OK).all(), f"{(later != OK).sum()} later steps failed, first status {later[later != OK][:1]}"
    # Integrating the gap over two sample times moves detection and switch by at most a few samples.
    assert run.first(Mode.COLLISION) == pytest.approx(ref.first(Mode.COLLISION), abs=3e-3)
    if estimator == "observer":  # the paper's numbers; the other two alarm at once on encoder noise
        assert ref.first(Mode.COLLISION) == pytest.approx(0.814, abs=1e-9)
        assert ref.first(Mode.HYBRID) == pytest.approx(3.116, abs=1e-9)
    if estimator != "difference":  # its quiet test rides on single encoder counts: no robust switch time
        assert run.first(Mode.HYBRID) == pytest.approx(ref.first(Mode.HYBRID), abs=0.05)
    assert run.link[-1] == ref.link[-1] == 2


def _config(**overrides) -> ControllerConfig:
    return ControllerConfig(**{**PAPER.controller.__dict__, **overrides})


def _state_bytes(ctl) -> bytes:
    return bytes(memoryview(ctl.state).cast("B"))


def _at_rest(ctl, steps: int, q=(0.1, 0.2)) -> float:
    Ts = ctl.config.Ts
    for k in range(steps):
        ctl.step(k * Ts, list(q))
    return (steps - 1) * Ts


@pytest.mark.parametrize("estimator", ["observer", "difference", "filtered"])
def test_missed_samples_up_to_the_limit_are_integrated_beyond_it_err_time(estimator):
    ctl = Controller(_config(estimator=estimator, max_missed=3, threshold=1e3))
    Ts = ctl.config.Ts
    t = _at_rest(ctl, 5)
    before = _state_bytes(ctl)
    with pytest.raises(ControllerError, match="ERR_TIME"):  # 4 missed samples, one too many
        ctl.step(t + 5 * Ts, [0.1, 0.2])
    assert _state_bytes(ctl) == before
    out = ctl.step(t + 4 * Ts, [0.1, 0.2])  # 3 missed: accepted, residual integrated over 4 Ts
    assert ctl.status == OK and out.mode == Mode.FREE
    assert ctl.state.t_prev == t + 4 * Ts
    with pytest.raises(ControllerError, match="ERR_TIME"):  # a repeated sample
        ctl.step(t + 4 * Ts, [0.1, 0.2])


def test_residual_over_a_gap_equals_the_residual_law_over_the_elapsed_time(functions):
    """Across m - 1 missed samples eq. (5) is integrated over m Ts with the held torque."""
    ctl = Controller(_config(estimator="difference", max_missed=4))
    Ts = ctl.config.Ts
    t = _at_rest(ctl, 3)
    s = ctl.state
    args = [np.array(x[:]) for x in (s.q_hat, s.v_hat, s.tau, s.r, s.integral)]
    q_new = np.array([0.1 + 0.004, 0.2 - 0.002])
    out = ctl.step(t + 3 * Ts, list(q_new))
    v = (q_new - args[0]) / (3 * Ts)
    np.testing.assert_allclose(out.dq_est[:], v, rtol=1e-12)
    integral, r = functions["arm2r_residual_step"](q_new, v, args[2], args[3], args[4], ctl.config.K, 3 * Ts,
                                                   ctl.config.theta)
    np.testing.assert_allclose(out.r[:], np.array(r).ravel(), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ctl.state.integral[:], np.array(integral).ravel(), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("estimator", ["observer", "difference", "filtered"])
@pytest.mark.parametrize("jump", [100.0, -100.0, 1e6, 0.2])
def test_implausible_jump_is_err_input_and_the_next_good_reading_is_ok(estimator, jump):
    """|q_meas - q_hat| > v_max * h is a glitch: ERR_INPUT with the state kept; then OK again."""
    ctl = Controller(_config(estimator=estimator, v_max=50.0, threshold=1e3))
    t = _at_rest(ctl, 20)
    before = _state_bytes(ctl)
    with pytest.raises(ControllerError, match="ERR_INPUT"):
        ctl.step(t + ctl.config.Ts, [0.1, 0.2 + jump])
    assert _state_bytes(ctl) == before
    for k in range(2, 200):
        out = ctl.step(t + k * ctl.config.Ts, [0.1, 0.2])
        assert np.isfinite(out.tau[:]).all() and out.mode == Mode.FREE


def test_jump_bound_scales_with_the_elapsed_time():
    ctl = Controller(_config(estimator="difference", v_max=10.0, max_missed=5))
    Ts = ctl.config.Ts
    t = _at_rest(ctl, 3)
    with pytest.raises(ControllerError, match="ERR_INPUT"):  # 0.021 rad in one sample: 21 rad/s > 10
        ctl.step(t + Ts, [0.1 + 0.021, 0.2])
    ctl.step(t + 3 * Ts, [0.1 + 0.021, 0.2])  # the same move over three sample times: 7 rad/s
    assert ctl.output.dq_est[0] == pytest.approx(0.021 / (3 * Ts), rel=1e-9)


@pytest.mark.parametrize(("field", "value", "message"), [
    ("v_max", 0.0, "v_max must be > 0"), ("v_max", float("inf"), "v_max must be > 0"),
    ("max_missed", -1, "max_missed must be >= 0"),
    ("max_missed", 39, "K must satisfy K\\*\\(max_missed \\+ 1\\)\\*Ts < 2"),
])
def test_gap_parameters_are_checked(field, value, message):
    with pytest.raises(ControllerError, match=message):
        Controller(_config(**{field: value}))


def _raw_step(state: State, t: float = 0.0, q=(0.0, 0.0)) -> int:
    lib = load_library()
    out = Controller(_config()).output
    return lib.sensorless_step(ctypes.byref(state), t, (ctypes.c_double * 2)(*q), ctypes.byref(out))


def test_never_initialised_state_is_err_state():
    assert _raw_step(State()) == ERR_STATE


def test_random_byte_states_are_err_state():
    rng = np.random.default_rng(11)
    size = ctypes.sizeof(State)
    for _ in range(2000):
        state = State.from_buffer_copy(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
        assert _raw_step(state) == ERR_STATE


@pytest.mark.parametrize(("field", "value"), [("mode", 3), ("mode", -1), ("started", 2), ("detected_link", 3),
                                              ("marker", 0), ("q_hat", float("nan")), ("t_prev", float("inf"))])
def test_corrupted_state_field_is_err_state(field, value):
    ctl = Controller(_config())
    t = _at_rest(ctl, 3)
    target = getattr(ctl.state, field)
    if hasattr(target, "__len__"):
        target[0] = value
    else:
        setattr(ctl.state, field, value)
    before = _state_bytes(ctl)
    with pytest.raises(ControllerError, match="ERR_STATE"):
        ctl.step(t + ctl.config.Ts, [0.1, 0.2])
    assert _state_bytes(ctl) == before


def test_corrupted_parameters_in_the_state_are_err_state():
    ctl = Controller(_config())
    t = _at_rest(ctl, 3)
    ctl.state.p.Ts = -1.0
    with pytest.raises(ControllerError, match="ERR_STATE"):
        ctl.step(t + 1e-3, [0.1, 0.2])


def test_isolation_eq_8_is_the_generated_function(functions):
    """The C step's detected link comes from the generated eq. (8), equal to the symbolic one."""
    import casadi as ca

    compiled = GeneratedFunction("arm2r_isolated_link")
    r = ca.SX.sym("r", 2)
    thresholds = [0.02, 0.03]  # per joint
    reference = ca.Function("ref", [r], [isolated_link(r, ca.DM(thresholds))])
    rng = np.random.default_rng(5)
    for sample in [*rng.uniform(-0.05, 0.05, (200, 2)), [0.02, 0.03], [0.0201, -0.0301], [0.025, 0.025], [0, 0]]:
        assert compiled(sample, thresholds)[0][0] == float(reference(sample))


def _scenario_with(**controller):
    import copy

    data = copy.deepcopy(PAPER.raw)
    for key in ("v_max", "max_missed"):
        data["controller"].pop(key, None)
    data["controller"].update(controller)
    return from_mapping(data, "edited.toml")


def test_scenario_defaults_are_the_binding_defaults():
    c = _scenario_with().controller
    assert (c.v_max, c.max_missed) == (ControllerConfig.v_max, ControllerConfig.max_missed) == (50.0, 3)
    assert (PAPER.controller.v_max, PAPER.controller.max_missed) == (50.0, 3)
    c = _scenario_with(v_max=20.0, max_missed=0).controller
    assert (c.v_max, c.max_missed) == (20.0, 0)


@pytest.mark.parametrize(("controller", "key", "rule"), [
    ({"K": [50.0, 600.0]}, "controller.K[1]", r"K\*\(max_missed \+ 1\)\*sample_time < 2 .* = 2\.4"),
    ({"K": [50.0, 600.0], "max_missed": 0}, None, None),
    ({"v_max": 3.0}, "controller.v_max", r"twice the encoder resolution per sample: v_max\*sample_time = 3\.0"),
    ({"max_missed": -1}, "controller.max_missed", "is invalid"),
    ({"max_missed": 1.5}, "controller.max_missed", "is invalid"),
    ({"v_max": 0}, "controller.v_max", "is invalid"),
])
def test_scenario_gap_and_glitch_settings_are_checked(controller, key, rule):
    if key is None:
        assert _scenario_with(**controller).controller.max_missed == 0
        return
    with pytest.raises(ScenarioError, match=rule) as info:
        _scenario_with(**controller)
    assert key in str(info.value) and "edited.toml" in str(info.value)
