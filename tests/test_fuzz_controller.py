"""Fuzzing the controller library's ``sensorless_step`` with random and extreme inputs.

The contract checked on every call (see ``codegen/c/sensorless_controller.h``):

- the status is one of OK, ERR_INPUT (NaN/inf or |q| > 1e6 rad), ERR_TIME (t not one sample
  after the previous call), ERR_NUMERIC (a law gave a non-finite value) or ERR_DEGENERATE
  (hybrid law with ||r|| ~ 0: the defined safe output is computed torque holding q_hat);
- after ERR_INPUT, ERR_TIME or ERR_NUMERIC the state is byte for byte what it was before, and
  it recovers: the last accepted reading two sample times later (the rejected sample missed),
  then at the next two samples, gives OK (or ERR_DEGENERATE in HYBRID) steps;
- after OK or ERR_DEGENERATE every output and every real of the state is finite;
- at the end, a plausible call (the next sample time, the last accepted reading) succeeds:
  the state is still usable.

``make sanitize`` runs this file against the ASan/UBSan build, where undefined behaviour or a
bad memory access aborts the process. The number of examples is bounded for CI
(``SENSORLESS_FUZZ_EXAMPLES``, default 200, derandomized when ``CI=true``); a longer local run::

    SENSORLESS_FUZZ_EXAMPLES=20000 .venv/bin/python -m pytest tests/test_fuzz_controller.py
"""

from __future__ import annotations

import ctypes
import math
import os

import numpy as np
import pytest
from conftest import generic_config
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from codegen.binding import Controller, ControllerConfig, ControllerError, Mode, RobotSizes, load_library
from codegen.robot_file import bundled_robots
from cosim.scenario import load_scenario

pytestmark = pytest.mark.compiler

OK, ERR_NULL, ERR_PARAM, ERR_INPUT, ERR_TIME, ERR_NUMERIC, ERR_DEGENERATE = range(7)
ROLLED_BACK = (ERR_INPUT, ERR_TIME, ERR_NUMERIC)
FUZZ = settings(max_examples=int(os.environ.get("SENSORLESS_FUZZ_EXAMPLES", "200")), deadline=None,
                derandomize=os.environ.get("CI") == "true", suppress_health_check=[HealthCheck.too_slow])
PAPER = load_scenario("paper").controller

EXTREME = st.sampled_from([math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, -5e-324, 2.2e-308, 1e-300,
                           1e-9, 1.0000001e-9, 9.999999e-10, 1e-6, 1e6, -1e6, 1e6 + 1, 1e16, 1e300, -1e300,
                           1.7976931348623157e308, math.pi, -math.pi, 2 * math.pi])
ANGLE = st.one_of(st.floats(-4.0, 4.0), EXTREME, st.floats(allow_nan=True, allow_infinity=True))


def _config(**overrides) -> ControllerConfig:
    return ControllerConfig(**{**PAPER.__dict__, **overrides})


def _robot_config(robot: str, estimator: str) -> ControllerConfig:
    """The paper's controller for the paper's arm; for another robot the tests' generic one."""
    if robot == PAPER.robot:
        return _config(estimator=estimator)
    n = RobotSizes.read(robot).n
    return ControllerConfig(**{**generic_config(robot, [0.2] * n).__dict__, "estimator": estimator})


def _state_bytes(ctl) -> bytes:
    return bytes(memoryview(ctl.state).cast("B"))


def _state_reals(ctl) -> np.ndarray:
    s = ctl.state
    reals = ("q_hat", "v_hat", "integral", "r", "tau", "xi", "q_last")
    return np.concatenate([np.asarray(getattr(s, k)) for k in reals]
                          + [np.array([s.t_prev, s.t_detect, s.t_switch, s.quiet_time])])


def _output_reals(out) -> np.ndarray:
    return np.concatenate([np.asarray(getattr(out, k)) for k in ("tau", "r", "dq_est", "s", "s_d", "estimate")]
                          + [np.array([out.f, out.f_d])])


def _recovers(ctl, last_q) -> None:
    """The next good readings after a rejected call give good steps; the state is then put back."""
    saved = _state_bytes(ctl)
    t = ctl.state.t_prev if ctl.state.started else 0.0
    for k in (2, 3, 4):
        ctl.step(t + k * PAPER.Ts, last_q, strict=False)
        assert ctl.status in (OK, ERR_DEGENERATE), f"no recovery: status {ctl.status} at {k} samples after the last"
    ctypes.memmove(ctypes.addressof(ctl.state), saved, len(saved))


def _check_call(ctl, t, q, last_q=None):
    """One step with every rule of the contract checked; returns the status.

    With ``last_q`` (the last accepted reading), a rejected call is followed by a check that
    the state recovers from it.
    """
    before = _state_bytes(ctl)
    out = ctl.step(t, q, strict=False)
    status = ctl.status
    assert status in (OK, *ROLLED_BACK, ERR_DEGENERATE), status
    if status in ROLLED_BACK:
        assert _state_bytes(ctl) == before, f"status {status} changed the state"
        if last_q is not None:
            _recovers(ctl, last_q)
    else:
        assert np.isfinite(_output_reals(out)).all(), out.as_dict()
        assert np.isfinite(_state_reals(ctl)).all()
        assert out.mode in (Mode.FREE, Mode.COLLISION, Mode.HYBRID)
        assert 0 <= out.detected_link <= ctl.n
    if status == ERR_DEGENERATE:
        assert out.mode == Mode.HYBRID
    return status


TIME = st.one_of(
    st.just(("next", 0.0)),
    st.tuples(st.just("jitter"), st.floats(-0.7, 0.7)),
    st.tuples(st.just("absolute"), st.one_of(EXTREME, st.floats(allow_nan=True, allow_infinity=True))),
    st.tuples(st.just("skip"), st.floats(1.0, 1e12)),
)
#: (robot, estimator): every estimator on the paper's arm, the default one on every other robot
#: (a seven-joint spatial arm too: its step is the same C over larger generated laws).
CASES = [(PAPER.robot, e) for e in ("observer", "difference", "filtered")] + [
    (r, "observer") for r in bundled_robots() if r != PAPER.robot]


def _actions(n: int):
    step = st.tuples(st.just("step"), TIME, st.lists(ANGLE, min_size=n, max_size=n))
    # Put the supervisor in HYBRID with a residual around the 1e-9 N m floor of r_hat = r/||r||:
    # the degenerate case of eq. (11) without waiting for a real contact and dwell.
    hybrid = st.tuples(st.just("hybrid"), st.lists(st.floats(-3e-9, 3e-9), min_size=n, max_size=n))
    return st.lists(st.one_of(step, step, step, hybrid), max_size=40)


def _time(ctl, how, value) -> float:
    s = ctl.state
    base = s.t_prev if s.started else 0.0
    if how == "next":
        return base + PAPER.Ts
    if how == "jitter":
        return base + PAPER.Ts * (1 + value)
    if how == "skip":
        return base + PAPER.Ts * value
    return value


@pytest.mark.parametrize(("robot", "estimator"), CASES)
@FUZZ
@given(data=st.data())
def test_step_never_breaks_its_contract(robot, estimator, data):
    ctl = Controller(_robot_config(robot, estimator))
    actions = data.draw(_actions(ctl.n))
    last_q = [0.0] * ctl.n
    for kind, a, b in ((x[0], x[1], x[2] if len(x) > 2 else None) for x in actions):
        if kind == "hybrid":
            s = ctl.state
            s.mode, s.t_switch = Mode.HYBRID, s.t_prev
            s.r[:] = a
            s.xi[:] = [0.0] * ctl.n
            continue
        t = _time(ctl, *a)
        if _check_call(ctl, t, list(b), last_q) in (OK, ERR_DEGENERATE):
            last_q = list(b)
    # still usable: the next sample with the last accepted reading
    t = _time(ctl, "next", 0.0)
    assert _check_call(ctl, t, last_q) in (OK, ERR_DEGENERATE)


@pytest.mark.parametrize("estimator", ["observer", "difference", "filtered"])
@pytest.mark.parametrize("r", [(0.0, 0.0), (-0.0, 0.0), (5e-324, 0.0), (1e-9, 0.0), (7e-10, -7e-10)])
def test_zero_residual_in_hybrid_holds_position(estimator, r):
    """||r|| <= 1e-9 N m in HYBRID: ERR_DEGENERATE, computed torque towards q_hat, state usable."""
    ctl = Controller(_config(estimator=estimator))
    for k in range(5):
        ctl.step(k * PAPER.Ts, [0.1, 0.2])
    s = ctl.state
    s.mode, s.t_switch = Mode.HYBRID, s.t_prev
    s.r[0], s.r[1] = r
    s.integral[0], s.integral[1] = 0.0, 0.0
    t = 5 * PAPER.Ts
    # With the arm at rest at q_hat, the hold torque is the gravity torque (finite, not NaN).
    status = _check_call(ctl, t, [0.1, 0.2])
    assert status in (OK, ERR_DEGENERATE)
    if math.hypot(*ctl.output.r) <= 1e-9:
        assert status == ERR_DEGENERATE
    assert _check_call(ctl, t + PAPER.Ts, [0.1, 0.2]) in (OK, ERR_DEGENERATE)


@pytest.mark.parametrize("robot", [r for r in bundled_robots() if RobotSizes.read(r).n > 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_residual_along_the_last_joint_holds_position(robot, sign):
    """r_hat = +-e_n: the Householder basis T of eq. (12) is singular at e_n (no smooth basis of the
    tangent space covers the sphere for n > 2). The step holds position (ERR_DEGENERATE) instead of
    rolling back with ERR_NUMERIC, and the controller goes on."""
    ctl = Controller(_robot_config(robot, "observer"))
    q = [0.2] * ctl.n
    s = ctl.state
    s.mode = Mode.HYBRID  # the first step starts the estimator and keeps r: r_hat is exactly +-e_n
    s.r[:] = [0.0] * (ctl.n - 1) + [sign * 1e-6]
    status = _check_call(ctl, 0.0, q)
    assert status in ((ERR_DEGENERATE,) if sign > 0 else (OK, ERR_DEGENERATE))
    assert _check_call(ctl, PAPER.Ts, q) in (OK, ERR_DEGENERATE)


def test_first_step_in_hybrid_with_zero_residual_is_degenerate():
    ctl = Controller(_config())
    ctl.state.mode = Mode.HYBRID  # r is 0 after init: r_hat undefined on the very first step
    assert _check_call(ctl, 0.0, [0.3, -0.2]) == ERR_DEGENERATE
    assert np.isfinite(list(ctl.output.tau)).all()


@pytest.mark.parametrize("q", [[1e6 + 1, 0.0], [0.0, -1e300], [1.7976931348623157e308, 0.0]])
def test_huge_angles_are_input_errors(q):
    ctl = Controller(_config())
    ctl.step(0.0, [0.0, 0.0])
    before = _state_bytes(ctl)
    with pytest.raises(ControllerError, match="ERR_INPUT"):
        ctl.step(PAPER.Ts, q)
    assert _state_bytes(ctl) == before


@pytest.mark.parametrize(("t", "status"), [(1.0, "ERR_TIME"), (1e9, "ERR_TIME"), (-1.0, "ERR_TIME"), (0.0, "ERR_TIME"),
                                           (1e13, "ERR_INPUT"), (1e300, "ERR_INPUT"), (-1e300, "ERR_INPUT")])
def test_huge_time_steps_are_errors(t, status):
    """A jump of the clock is ERR_TIME; a time too large to resolve Ts (ulp > Ts/4) is ERR_INPUT."""
    ctl = Controller(_config())
    ctl.step(0.0, [0.0, 0.0])
    before = _state_bytes(ctl)
    with pytest.raises(ControllerError, match=status):
        ctl.step(t, [0.0, 0.0])
    assert _state_bytes(ctl) == before
    assert ctl.step(PAPER.Ts, [0.0, 0.0]).mode == Mode.FREE


FIELD_VALUE = st.one_of(EXTREME, st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10))
SCALARS = ("Ts", "threshold", "v_threshold", "dwell", "f_d", "s_amplitude", "s_frequency", "observer_omega")
VECTORS = {"K": 2, "q_d": 2, "Kp": 2, "Kd": 2, "gains": 4, "theta": 9}


@FUZZ
@given(field=st.sampled_from(SCALARS + tuple(VECTORS)), index=st.integers(0, 8), value=FIELD_VALUE,
       estimator=st.sampled_from(["observer", "difference", "filtered"]), steps=st.integers(1, 30))
def test_parameters_are_rejected_or_give_defined_steps(field, index, value, estimator, steps):
    """A bad parameter is ERR_PARAM at init; an accepted one never gives UB or a non-finite output."""
    overrides = {"estimator": estimator}
    if field in VECTORS:
        vec = list(getattr(PAPER, field))
        vec[index % VECTORS[field]] = value
        overrides[field] = vec
    else:
        overrides[field] = value
    try:
        ctl = Controller(_config(**overrides))
    except ControllerError as exc:
        assert exc.status == ERR_PARAM
        return
    Ts = ctl.config.Ts
    for k in range(steps):
        _check_call(ctl, k * Ts, [0.01 * k, -0.02 * k])


def test_null_pointers_and_unknown_status():
    lib = load_library()
    ctl = Controller(_config())
    state, out, q = ctypes.byref(ctl.state), ctypes.byref(ctl.output), (ctypes.c_double * 2)()
    assert lib.sensorless_step(None, 0.0, q, out) == ERR_NULL
    assert lib.sensorless_step(state, 0.0, None, out) == ERR_NULL
    assert lib.sensorless_step(state, 0.0, q, None) == ERR_NULL
    assert lib.sensorless_init(None, None, None, 0) == ERR_NULL
    assert lib.sensorless_check_params(None, None, 0) == ERR_NULL
    assert lib.sensorless_struct_sizes(None) == 1
    assert lib.sensorless_status_text(99) == b"unknown status"
    assert lib.sensorless_status_text(-1) == b"unknown status"


@pytest.mark.parametrize("length", [0, 1, 2, 5, 256])
def test_error_message_truncated_to_the_buffer(length):
    """check_params writes at most msg_len bytes, NUL included (a too small buffer is no overflow)."""
    lib = load_library()
    params = _config(threshold=-1.0).to_struct()
    buf = ctypes.create_string_buffer(b"\xaa" * 300, 300)
    assert lib.sensorless_check_params(ctypes.byref(params), buf, length) == ERR_PARAM
    raw = buf.raw
    if length:
        assert raw.index(b"\0") == min(length - 1, len(b"threshold must be > 0"))
    assert raw[max(length, 1):] == b"\xaa" * (300 - max(length, 1))
