"""Fuzzing the plant FMU with random sequences of FMI calls and values.

A hypothesis state machine drives one instance of the paper arm's plant ``arm2r_plant`` (FMI 3.0 and 2.0) through
fmpy's raw function bindings: initialisation, parameters and inputs of any value (NaN, inf,
huge, unknown value references), doStep at wrong times and with any step size, get/set of
FMU states, serialised states that are truncated or corrupted, terminate and reset in any
order. What must hold after every call:

- the process does not crash (under ``make sanitize`` ASan/UBSan abort on any bad access or
  undefined behaviour, so "no crash" includes "no UB");
- the status is OK or Error, and every Error comes with at least one log message;
- a call the FMI state machine forbids (doStep outside Step Mode, reading before
  initialisation, setting a parameter after it) is an Error;
- after a successful doStep the state outputs are finite.

Bounded for CI (``SENSORLESS_FUZZ_EXAMPLES``, default 200 state-machine runs per version,
derandomized when ``CI=true``); a longer local run::

    SENSORLESS_FUZZ_EXAMPLES=5000 .venv/bin/python -m pytest tests/test_fuzz_fmu.py
"""

from __future__ import annotations

import ctypes
import math
import os

import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave
from fmpy.logging import addLoggerProxy
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    precondition,
    rule,
    run_state_machine_as_test,
)

from cosim.plant.build import build_all, fmu_path

pytestmark = pytest.mark.compiler

EXAMPLES = int(os.environ.get("SENSORLESS_FUZZ_EXAMPLES", "200"))
FUZZ = settings(max_examples=EXAMPLES, stateful_step_count=30, deadline=None,
                derandomize=os.environ.get("CI") == "true",
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
ERROR = 3
STATE_OUTPUTS = (41, 42, 43, 44)  # q[1], q[2], dq[1], dq[2]
TIME_VR = 0

# No tiny positive values in (0, 1e-6): as integration_step they make a legal doStep of
# up to 1e6 substeps, correct but slow for a fuzzer.
REAL = st.one_of(
    st.sampled_from([math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, 1e-300, 1e-6, 1e-4, 1e-3, 1.0, -1.0,
                     0.2, 50.0, 1e6, 1e9, 1e300, -1e300, 1.7976931348623157e308, math.pi]),
    st.floats(-10.0, 10.0).filter(lambda x: not 0 < abs(x) < 1e-6),
)
VR = st.one_of(st.integers(0, 55), st.sampled_from([2**32 - 1, 2**31, 1000]))
STEP = st.one_of(st.sampled_from([1e-3, 1e-4, 0.0137, 0.0, -0.0, -1e-3, math.nan, math.inf, -math.inf, 1e300, 5e-324,
                                  1e-300, 0.5, 1e3, 1e9]), st.floats(1e-5, 0.02))
START = st.sampled_from([0.0, 1.0, -5.0, 1e300, math.nan, math.inf])


class RawPlant:
    """One FMU instance over fmpy's raw FMI functions, with its log messages collected."""

    def __init__(self, path, unzip):
        md = read_model_description(str(path))
        self.fmi3 = md.fmiVersion.startswith("3")
        self.log: list[str] = []
        kwargs = {"guid": md.guid, "unzipDirectory": unzip, "modelIdentifier": md.coSimulation.modelIdentifier,
                  "instanceName": "fuzz"}
        if self.fmi3:
            self.s = FMU3Slave(**kwargs)
            self.s.instantiate(loggingOn=False, logMessage=lambda env, status, cat, msg: self.log.append(msg.decode()))
        else:
            self.s = FMU2Slave(**kwargs)
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: self.log.append(msg.decode()))
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            addLoggerProxy(ctypes.byref(cb))
            self._cb = cb
            self.s.instantiate(callbacks=cb)
        self.c = self.s.component

    def call(self, name3, name2, *args) -> bool:
        """Call one raw FMI function; True on OK. An error must have logged a message."""
        fn = getattr(self.s, name3 if self.fmi3 else name2)
        mark = len(self.log)
        try:
            fn(self.c, *args)
        except FMICallException as exc:
            assert exc.status == ERROR, f"{exc.function} returned status {exc.status}"
            assert len(self.log) > mark, f"{exc.function} returned an error without a log message"
            return False
        return True

    def bytes_arg(self, buf):
        """A byte buffer as the FMI version's fmi3Byte* / fmi2Byte*."""
        return ctypes.cast(buf, ctypes.POINTER(ctypes.c_uint8 if self.fmi3 else ctypes.c_char))

    # typed access: (vr array, n, values array[, n])
    def _args(self, vrs, values):
        vr = (ctypes.c_uint32 * len(vrs))(*vrs)
        return (vr, len(vrs), values, len(vrs)) if self.fmi3 else (vr, len(vrs), values)

    def get_real(self, vrs):
        buf = (ctypes.c_double * len(vrs))()
        ok = self.call("fmi3GetFloat64", "fmi2GetReal", *self._args(vrs, buf))
        return ok, list(buf)

    def set_real(self, vrs, values):
        return self.call("fmi3SetFloat64", "fmi2SetReal", *self._args(vrs, (ctypes.c_double * len(vrs))(*values)))

    def get_int(self, vrs):
        return self.call("fmi3GetInt32", "fmi2GetInteger", *self._args(vrs, (ctypes.c_int32 * len(vrs))()))

    def set_int(self, vrs, values):
        return self.call("fmi3SetInt32", "fmi2SetInteger", *self._args(vrs, (ctypes.c_int32 * len(vrs))(*values)))

    def get_bool(self, vrs):
        buf = (ctypes.c_bool * len(vrs))() if self.fmi3 else (ctypes.c_int * len(vrs))()
        return self.call("fmi3GetBoolean", "fmi2GetBoolean", *self._args(vrs, buf))

    def set_bool(self, vrs, values):
        buf = (ctypes.c_bool * len(vrs))(*values) if self.fmi3 else (ctypes.c_int * len(vrs))(*values)
        return self.call("fmi3SetBoolean", "fmi2SetBoolean", *self._args(vrs, buf))


def machine_for(path, unzip):
    class FMUCalls(RuleBasedStateMachine):
        """Model of the FMI mode: None when a failed call (Step or Error) or a state restored from an edited
        blob leaves it unknown."""

        @initialize()
        def instantiate(self):
            self.p = RawPlant(path, unzip)
            self.mode = "instantiated"
            self.states = []
            self.blobs = []  # (serialized state, its mode)
            self.state_mode = {}  # address of a state -> the mode it holds (None: unknown)

        def teardown(self):
            if not hasattr(self, "p"):
                return
            for state in self.states:
                self.p.call("fmi3FreeFMUState", "fmi2FreeFMUstate", ctypes.byref(state))
            self.p.s.freeInstance()

        # ---- life cycle -------------------------------------------------------------------
        @rule(start=START)
        def enter_initialization(self, start):
            if self.p.fmi3:
                ok = self.p.call("fmi3EnterInitializationMode", "", False, 0.0, start, False, 0.0)
            else:
                ok = self.p.call("", "fmi2SetupExperiment", False, 0.0, start, False, 0.0)
                ok = self.p.call("", "fmi2EnterInitializationMode") and ok
            if self.mode != "instantiated" or not math.isfinite(start):
                assert not ok
            if ok:
                self.mode = "initialization"

        @precondition(lambda self: self.mode == "instantiated")
        @rule()
        def setup(self):
            """Enter and exit initialisation with the start values: reach Step Mode often."""
            self.enter_initialization(0.0)
            self.exit_initialization()

        @rule()
        def exit_initialization(self):
            ok = self.p.call("fmi3ExitInitializationMode", "fmi2ExitInitializationMode")
            if self.mode is None:  # unknown (an edited state may hold Initialization Mode)
                self.mode = "step" if ok else None
            elif self.mode != "initialization":
                assert not ok
            else:
                self.mode = "step" if ok else "failed"

        @rule(current=st.booleans(), t=REAL, h=STEP)
        def do_step(self, current, t, h):
            if current:
                ok, (now,) = self.p.get_real([TIME_VR])
                t = now if ok else 0.0
            if self.p.fmi3:
                flags = [ctypes.c_bool() for _ in range(3)]
                last = ctypes.c_double()
                ok = self.p.call("fmi3DoStep", "", t, h, True, *map(ctypes.byref, flags), ctypes.byref(last))
            else:
                ok = self.p.call("", "fmi2DoStep", t, h, 1)
            if self.mode in ("instantiated", "initialization", "terminated", "failed") or not math.isfinite(t):
                assert not ok
            if ok:
                got, values = self.p.get_real(list(STATE_OUTPUTS))
                assert got and np.isfinite(values).all(), values
                self.mode = "step"
            elif self.mode == "step":
                self.mode = None  # bad arguments keep Step Mode, a diverged state is Error

        @rule()
        def terminate(self):
            ok = self.p.call("fmi3Terminate", "fmi2Terminate")
            if self.mode in ("instantiated", "terminated", "failed"):
                assert not ok
            if ok:
                self.mode = "terminated"

        @rule()
        def reset(self):
            assert self.p.call("fmi3Reset", "fmi2Reset")
            self.mode = "instantiated"

        @rule(on=st.booleans())
        def debug_logging(self, on):
            assert self.p.call("fmi3SetDebugLogging", "fmi2SetDebugLogging", on, 0, None)

        # ---- variables --------------------------------------------------------------------
        @rule(vrs=st.lists(VR, max_size=4), values=st.lists(REAL, min_size=4, max_size=4))
        def set_real(self, vrs, values):
            ok = self.p.set_real(vrs, values[:len(vrs)])
            if vrs and self.mode in ("terminated", "failed"):
                assert not ok

        @rule(vrs=st.lists(VR, max_size=4))
        def get_real(self, vrs):
            ok, _ = self.p.get_real(vrs)
            if vrs and self.mode == "instantiated":
                assert not ok

        @rule(vrs=st.lists(VR, max_size=3), values=st.lists(st.integers(-2**31, 2**31 - 1), min_size=3, max_size=3))
        def set_int(self, vrs, values):
            self.p.set_int(vrs, values[:len(vrs)])

        @rule(vrs=st.lists(VR, max_size=3))
        def get_int(self, vrs):
            self.p.get_int(vrs)

        @rule(vrs=st.lists(VR, max_size=3), values=st.lists(st.booleans(), min_size=3, max_size=3))
        def set_bool(self, vrs, values):
            self.p.set_bool(vrs, values[:len(vrs)])

        @rule(vrs=st.lists(VR, max_size=3))
        def get_bool(self, vrs):
            self.p.get_bool(vrs)

        @rule()
        def fmi3_count_mismatch(self):
            if self.p.fmi3:  # nValues != nValueReferences
                vr, buf = (ctypes.c_uint32 * 2)(41, 42), (ctypes.c_double * 2)()
                assert not self.p.call("fmi3GetFloat64", "", vr, 2, buf, 1)

        @rule(which=st.sampled_from(["string", "event", "derivative", "cancel"]))
        def unsupported(self, which):
            p = self.p
            if which == "string":
                vr, buf = (ctypes.c_uint32 * 1)(0), (ctypes.c_char_p * 1)()
                args = (vr, 1, buf, 1) if p.fmi3 else (vr, 1, buf)
                assert not p.call("fmi3GetString", "fmi2GetString", *args)
            elif which == "event":
                if p.fmi3:
                    assert not p.call("fmi3EnterEventMode", "")
                else:
                    vr, order, value = (ctypes.c_uint32 * 1)(37), (ctypes.c_int * 1)(1), (ctypes.c_double * 1)(0.0)
                    assert not p.call("", "fmi2SetRealInputDerivatives", vr, 1, order, value)
            elif which == "derivative":
                if p.fmi3:
                    assert not p.call("fmi3GetContinuousStates", "", (ctypes.c_double * 4)(), 4)
                else:
                    vr, order, value = (ctypes.c_uint32 * 1)(41), (ctypes.c_int * 1)(1), (ctypes.c_double * 1)()
                    assert not p.call("", "fmi2GetRealOutputDerivatives", vr, 1, order, value)
            elif not p.fmi3:
                assert not p.call("", "fmi2CancelStep")

        # ---- FMU states -------------------------------------------------------------------
        def _state_type(self):
            from fmpy.fmi2 import fmi2FMUstate
            from fmpy.fmi3 import fmi3FMUState
            return fmi3FMUState if self.p.fmi3 else fmi2FMUstate

        @rule()
        def get_state(self):
            state = self._state_type()()
            ok = self.p.call("fmi3GetFMUState", "fmi2GetFMUstate", ctypes.byref(state))
            if self.mode == "instantiated":
                assert not ok
            if state:
                self.states.append(state)
                self.state_mode[state.value] = self.mode

        @precondition(lambda self: self.states)
        @rule(data=st.data())
        def set_state(self, data):
            state = data.draw(st.sampled_from(self.states))
            if self.p.call("fmi3SetFMUState", "fmi2SetFMUstate", state):
                self.mode = self.state_mode.get(state.value)  # a state holds the mode too

        @precondition(lambda self: self.states)
        @rule(data=st.data())
        def free_state(self, data):
            i = data.draw(st.integers(0, len(self.states) - 1))
            state = self.states.pop(i)
            assert self.p.call("fmi3FreeFMUState", "fmi2FreeFMUstate", ctypes.byref(state))

        @precondition(lambda self: self.states)
        @rule(data=st.data())
        def serialize(self, data):
            state = data.draw(st.sampled_from(self.states))
            size = ctypes.c_size_t()
            assert self.p.call("fmi3SerializedFMUStateSize", "fmi2SerializedFMUstateSize", state, ctypes.byref(size))
            short = data.draw(st.booleans())
            n = size.value - 1 if short else size.value
            buf = ctypes.create_string_buffer(n)
            ok = self.p.call("fmi3SerializeFMUState", "fmi2SerializeFMUstate", state, self.p.bytes_arg(buf), n)
            assert ok != short
            if ok:
                self.blobs.append((buf.raw, self.state_mode.get(state.value)))

        @precondition(lambda self: self.blobs)
        @rule(data=st.data(), edit=st.sampled_from(["none", "truncate", "extend", "flip", "random"]))
        def deserialize(self, data, edit):
            blob, mode = data.draw(st.sampled_from(self.blobs))
            blob = bytearray(blob)
            if edit == "truncate":
                blob = blob[:data.draw(st.integers(0, len(blob) - 1))]
            elif edit == "extend":
                blob += b"\0"
            elif edit == "flip":  # any byte of the header or of the values, to any value
                blob[data.draw(st.integers(0, len(blob) - 1))] = data.draw(st.integers(0, 255))
            elif edit == "random":
                blob[8:] = data.draw(st.binary(min_size=len(blob) - 8, max_size=len(blob) - 8))
            state = self._state_type()()
            if data.draw(st.booleans()) and self.states:  # into an existing state (FMI 3: reuse it)
                state = self.states.pop()
            buf = ctypes.create_string_buffer(bytes(blob), len(blob))
            ok = self.p.call("fmi3DeserializeFMUState", "fmi2DeSerializeFMUstate", self.p.bytes_arg(buf), len(blob),
                             ctypes.byref(state))
            if edit in ("truncate", "extend"):
                assert not ok
            if state:
                self.states.append(state)
                if ok:  # an edited blob may hold any mode it is allowed to
                    self.state_mode[state.value] = mode if edit == "none" else None

        @invariant()
        def log_is_bounded(self):
            if hasattr(self, "p"):
                assert all(len(m) < 1024 for m in self.p.log[-5:])

    return FMUCalls


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory):
    build_all()
    return {v: (fmu_path(v), extract(str(fmu_path(v)), str(tmp_path_factory.mktemp(f"fmi{v[0]}"))))
            for v in ("3.0", "2.0")}


@pytest.mark.parametrize("version", ["3.0", "2.0"])
def test_random_fmi_call_sequences_never_crash(unzipped, version):
    path, unzip = unzipped[version]
    run_state_machine_as_test(machine_for(path, unzip), settings=FUZZ)


@pytest.mark.parametrize("version", ["3.0", "2.0"])
def test_null_arguments_are_errors(unzipped, version):
    """Pointers FMI requires but a careless master may pass as NULL: an error, not a crash."""
    path, unzip = unzipped[version]
    p = RawPlant(path, unzip)
    try:
        null = ctypes.c_void_p()
        assert not p.call("fmi3GetFloat64", "fmi2GetReal", *((None, 2, None, 2) if p.fmi3 else (None, 2, None)))
        assert not p.call("fmi3SetFloat64", "fmi2SetReal", *((None, 2, None, 2) if p.fmi3 else (None, 2, None)))
        assert not p.call("fmi3SerializedFMUStateSize", "fmi2SerializedFMUstateSize", null, None)
        assert not p.call("fmi3GetFMUState", "fmi2GetFMUstate", None)
        assert not p.call("fmi3SerializeFMUState", "fmi2SerializeFMUstate", null,
                          p.bytes_arg(ctypes.create_string_buffer(4096)), 4096)
        assert not p.call("fmi3DeserializeFMUState", "fmi2DeSerializeFMUstate", None, 16, ctypes.byref(null))
        assert not p.call("fmi3DeserializeFMUState", "fmi2DeSerializeFMUstate",
                          p.bytes_arg(ctypes.create_string_buffer(8)), 8, None)
        assert not p.call("fmi3FreeFMUState", "fmi2FreeFMUstate", None)
    finally:
        p.s.freeInstance()


@pytest.mark.parametrize("version", ["3.0", "2.0"])
@pytest.mark.parametrize(("t", "h", "message"), [
    (math.nan, 1e-3, "communication point must be finite"),
    (0.0, 1e9, "more than 1000000 substeps"),
    (0.0, 1e300, "more than 1000000 substeps"),
])
def test_step_arguments_that_would_hang_or_poison_time_are_errors(unzipped, version, t, h, message):
    path, unzip = unzipped[version]
    p = RawPlant(path, unzip)
    try:
        if p.fmi3:
            assert p.call("fmi3EnterInitializationMode", "", False, 0.0, 0.0, False, 0.0)
        else:
            assert p.call("", "fmi2SetupExperiment", False, 0.0, 0.0, False, 0.0)
            assert p.call("", "fmi2EnterInitializationMode")
        assert p.call("fmi3ExitInitializationMode", "fmi2ExitInitializationMode")
        if p.fmi3:
            flags, last = [ctypes.c_bool() for _ in range(3)], ctypes.c_double()
            assert not p.call("fmi3DoStep", "", t, h, True, *map(ctypes.byref, flags), ctypes.byref(last))
        else:
            assert not p.call("", "fmi2DoStep", t, h, 1)
        assert message in p.log[-1]
        assert p.get_real([TIME_VR]) == (True, [0.0])  # the time is untouched
    finally:
        p.s.freeInstance()
