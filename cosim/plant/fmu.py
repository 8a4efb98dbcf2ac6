"""A thin typed wrapper over fmpy to drive one plant FMU (FMI 2.0 or 3.0) by variable name.

:class:`PlantFMU` opens an FMU, binds variables by name, sets parameters, initialises,
steps and reads outputs. It is made for a co-simulation master's inner loop: after
:meth:`PlantFMU.select`, one :meth:`~PlantFMU.step` is one set-inputs call and one doStep
call and one :meth:`~PlantFMU.read` at most one get call per variable type, on ctypes
arrays allocated once (value references cached, no per-step Python lists). Every failing
FMI call raises :class:`PlantError` whose message carries the FMU's own error log (e.g.
``Variable m[1] must be > 0, got -1``). Works with any co-simulation FMU whose variables
are Real/Float64, Integer/Int32 or Boolean scalars; the bundled ones are
``<robot>_plant`` (:mod:`cosim.plant.build`).

Several instances may live in one process (FMI 2.0 or 3.0, one shared binary or not): each
gets its own log. FMI 3.0 takes a logger per instance. FMI 2.0's logger is variadic, so its
messages are formatted by fmpy's native proxy, which holds a single process-wide target; that
target here is one module-level dispatcher, kept alive for the life of the process, which
routes each message by the FMI 2.0 ``componentEnvironment`` (a key per instance) to its
instance, and drops those of instances already closed.
"""

from __future__ import annotations

import ctypes
import functools
import itertools
import shutil
import weakref
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave, fmi3Boolean
from fmpy.logging import addLoggerProxy

__all__ = ["PlantError", "PlantFMU", "model_description"]

_KIND = {"Real": "real", "Float64": "real", "Integer": "int", "Int32": "int", "Boolean": "bool"}


def model_description(path: str | Path):
    """The ``modelDescription.xml`` of the FMU ``path`` as fmpy reads it, read once per version of the file (its
    size and modification time), so that checking a plant and opening it read it once (~4 ms); treat it as
    read-only, it is shared."""
    stat = Path(path).stat()
    return _model_description(str(Path(path).resolve()), stat.st_size, stat.st_mtime_ns)


@functools.lru_cache(maxsize=8)
def _model_description(path: str, size: int, mtime_ns: int):
    return read_model_description(path)


class PlantError(RuntimeError):
    """An FMI call of the plant failed; the message holds the FMU's error messages."""


_FMI2_LOGS: dict[int, weakref.ref] = {}  # componentEnvironment key -> the PlantFMU it belongs to
_FMI2_KEYS = itertools.count(1)


def _fmi2_dispatch(env, instance_name, status, category, message) -> None:
    """The one FMI 2.0 logger target of fmpy's proxy: hand the message to its instance."""
    owner = _FMI2_LOGS.get(env or 0)
    plant = owner() if owner is not None else None
    if plant is not None:
        plant._record(status, message)


_FMI2_LOGGER = fmi2CallbackLoggerTYPE(_fmi2_dispatch)  # module-level: outlives every instance


class PlantFMU:
    """One instance of a co-simulation FMU, FMI 2.0 or 3.0.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.
    instance_name : str
        FMI instance name.
    unzip_dir : str or Path, optional
        An already extracted copy of ``path`` to load from (several instances then share
        one loaded binary); by default the FMU is extracted to a temporary folder that
        :meth:`close` removes.
    logging : bool
        FMI debug logging; errors are recorded in :attr:`messages` in any case.

    Attributes
    ----------
    path : Path
    fmi_version : str
        ``"2.0"`` or ``"3.0"``.
    model_description : fmpy.model_description.ModelDescription
    messages : collections.deque of str
        The last 1000 log messages of the FMU, ``"[status] text"``.
    """

    def __init__(self, path: str | Path, instance_name: str = "plant", unzip_dir: str | Path | None = None,
                 logging: bool = False):
        self.path = Path(path)
        self.model_description = model_description(self.path)
        md = self.model_description
        self.fmi_version = md.fmiVersion
        if md.coSimulation is None:
            raise ValueError(f"{self.path} is not a co-simulation FMU")
        self._owned_dir = unzip_dir is None
        self._dir = str(extract(str(self.path)) if unzip_dir is None else unzip_dir)
        self._vars = {v.name: v for v in md.modelVariables}
        self.messages: deque[str] = deque(maxlen=1000)
        self._mark = 0
        self._closed = False
        self._initialized = False
        kwargs = {"guid": md.guid, "unzipDirectory": self._dir, "modelIdentifier": md.coSimulation.modelIdentifier,
                  "instanceName": instance_name}
        self._fmi3 = self.fmi_version.startswith("3")
        try:
            self._instantiate(kwargs, logging)
        except Exception:
            if self._owned_dir:
                shutil.rmtree(self._dir, ignore_errors=True)
            raise
        self._component = self._slave.component
        self._inputs: list[str] = []
        self._outputs: list[str] = []

    def _instantiate(self, kwargs: dict, logging: bool) -> None:
        if self._fmi3:
            self._slave = FMU3Slave(**kwargs)
            # fmpy keeps the ctypes callback made from this function alive on the slave
            self._call(self._slave.instantiate, loggingOn=logging,
                       logMessage=lambda env, status, category, message: self._record(status, message))
        else:
            self._slave = FMU2Slave(**kwargs)
            self._log_key = next(_FMI2_KEYS)
            _FMI2_LOGS[self._log_key] = weakref.ref(self)
            callbacks = fmi2CallbackFunctions()
            callbacks.logger = _FMI2_LOGGER
            callbacks.componentEnvironment = self._log_key
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            # Formats FMI 2's variadic messages in C and (re)points fmpy's one proxy target at
            # the dispatcher, should other code in the process have pointed it elsewhere.
            addLoggerProxy(ctypes.byref(callbacks))
            self._callbacks = callbacks  # the FMU keeps a pointer to it: must outlive the instance
            try:
                self._call(self._slave.instantiate, callbacks=callbacks, loggingOn=logging)
            except Exception:
                del _FMI2_LOGS[self._log_key]
                raise

    # ---- errors and log ---------------------------------------------------------------------
    def _record(self, status: int, message: bytes) -> None:
        label = ["ok", "warning", "discard", "error", "fatal", "pending"][status] if 0 <= status < 6 else str(status)
        self.messages.append(f"[{label}] {message.decode('utf-8', 'replace')}")
        self._mark += 1

    def _since(self, mark: int) -> str:
        """The messages logged since ``mark``, joined."""
        new = list(self.messages)[-(self._mark - mark):] if self._mark > mark else []
        return "; ".join(m.removeprefix("[error] ") for m in new) or "no message from the FMU"

    def _call(self, function, *args, **kwargs):
        """Call an fmpy function; an FMI error becomes :class:`PlantError` with the FMU's messages."""
        mark = self._mark
        try:
            return function(*args, **kwargs)
        except FMICallException as exc:
            raise PlantError(f"{exc.function} failed: {self._since(mark)}") from None
        except Exception as exc:  # fmpy raises a bare Exception when instantiation returns NULL
            if self._mark > mark:
                raise PlantError(f"{exc}: {self._since(mark)}") from None
            raise

    # ---- names --------------------------------------------------------------------------------
    def variable_names(self) -> list[str]:
        """Names of all model variables, in modelDescription order."""
        return list(self._vars)

    def _variable(self, name: str):
        try:
            return self._vars[name]
        except KeyError:
            raise KeyError(f"{self.path.name} has no variable {name!r}") from None

    def _groups(self, names: Sequence[str]) -> dict[str, tuple[list[int], list[int]]]:
        """Per type kind: (positions in ``names``, value references)."""
        groups: dict[str, tuple[list[int], list[int]]] = {}
        for i, name in enumerate(names):
            v = self._variable(name)
            if v.type not in _KIND:
                raise TypeError(f"variable {name} has type {v.type}, not Real/Float64, Integer/Int32 or Boolean")
            pos, vrs = groups.setdefault(_KIND[v.type], ([], []))
            pos.append(i)
            vrs.append(v.valueReference)
        return groups

    # ---- raw typed access -----------------------------------------------------------------------
    def _getter(self, kind: str, vrs: list[int]):
        """(call, numpy view) reading ``vrs`` of ``kind`` into a buffer allocated once."""
        s, n = self._slave, len(vrs)
        vr = (ctypes.c_uint32 * n)(*vrs)
        if kind == "real":
            buf = (ctypes.c_double * n)()
            f = s.fmi3GetFloat64 if self._fmi3 else s.fmi2GetReal
        elif kind == "int":
            buf = (ctypes.c_int32 * n)()
            f = s.fmi3GetInt32 if self._fmi3 else s.fmi2GetInteger
        else:
            buf = (ctypes.c_bool * n)() if self._fmi3 else (ctypes.c_int * n)()
            f = s.fmi3GetBoolean if self._fmi3 else s.fmi2GetBoolean
        args = (self._component, vr, n, buf, n) if self._fmi3 else (self._component, vr, n, buf)
        return (lambda: f(*args)), np.frombuffer(buf, dtype=np.dtype(buf._type_))

    def get(self, names: Sequence[str]) -> list[float | int | bool]:
        """Values of ``names`` (any mix of types), in order."""
        out: list = [None] * len(names)
        for kind, (pos, vrs) in self._groups(names).items():
            call, view = self._getter(kind, vrs)
            self._call(call)
            for i, value in zip(pos, view.tolist(), strict=True):
                out[i] = bool(value) if kind == "bool" else value
        return out

    def set(self, values: Mapping[str, float | int | bool]) -> None:
        """Set variables by name (parameters before :meth:`setup` ends, inputs at any time)."""
        names = list(values)
        s = self._slave
        for kind, (pos, vrs) in self._groups(names).items():
            n, vr = len(vrs), (ctypes.c_uint32 * len(vrs))(*vrs)
            vals = [values[names[i]] for i in pos]
            if kind == "real":
                buf, f = (ctypes.c_double * n)(*map(float, vals)), (s.fmi3SetFloat64 if self._fmi3 else s.fmi2SetReal)
            elif kind == "int":
                buf, f = (ctypes.c_int32 * n)(*map(int, vals)), (s.fmi3SetInt32 if self._fmi3 else s.fmi2SetInteger)
            elif self._fmi3:
                buf, f = (ctypes.c_bool * n)(*map(bool, vals)), s.fmi3SetBoolean
            else:
                buf, f = (ctypes.c_int * n)(*map(int, map(bool, vals))), s.fmi2SetBoolean
            args = (self._component, vr, n, buf, n) if self._fmi3 else (self._component, vr, n, buf)
            self._call(f, *args)

    # ---- life cycle ------------------------------------------------------------------------------
    def setup(self, parameters: Mapping[str, float | int | bool] | None = None, start_time: float = 0.0) -> None:
        """Set ``parameters`` (name -> value) and initialise at ``start_time`` (s); the outputs are then valid.

        Parameters are checked by the FMU when initialisation ends; a bad one raises
        :class:`PlantError` naming it.
        """
        if self._initialized:
            self.reset()
        if parameters:
            self.set(parameters)
        if self._fmi3:
            self._call(self._slave.enterInitializationMode, startTime=start_time)
        else:
            self._call(self._slave.setupExperiment, startTime=start_time)
            self._call(self._slave.enterInitializationMode)
        self._call(self._slave.exitInitializationMode)
        self._initialized = True

    def select(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        """Fix the inputs :meth:`step` sets (all Real) and the outputs :meth:`read` returns, in order."""
        in_groups = self._groups(inputs)
        if set(in_groups) - {"real"}:
            raise TypeError(f"step() sets Real inputs only, got {list(inputs)}")
        self._inputs, self._outputs = list(inputs), list(outputs)
        n = len(self._inputs)
        s = self._slave
        self._in_buf = (ctypes.c_double * n)()
        self._in_view = np.frombuffer(self._in_buf, dtype=np.float64)
        vr = (ctypes.c_uint32 * n)(*in_groups["real"][1]) if n else (ctypes.c_uint32 * 0)()
        if self._fmi3:
            flags = [fmi3Boolean() for _ in range(3)]
            last = ctypes.c_double()
            self._flags = (flags, last)  # kept alive for the byref pointers below
            refs = [ctypes.byref(f) for f in flags] + [ctypes.byref(last)]
            set_args = (self._component, vr, n, self._in_buf, n)
            set_in, do = s.fmi3SetFloat64, s.fmi3DoStep
            self._set_inputs = lambda: set_in(*set_args)
            self._do_step = lambda t, h: do(self._component, t, h, True, *refs)
        else:
            set_args = (self._component, vr, n, self._in_buf)
            set_in, do = s.fmi2SetReal, s.fmi2DoStep
            self._set_inputs = lambda: set_in(*set_args)
            self._do_step = lambda t, h: do(self._component, t, h, 1)
        self._reads = []
        self._in_vrs = list(in_groups["real"][1]) if n else []
        self._out_groups = self._groups(self._outputs)
        for kind, (pos, vrs) in self._out_groups.items():
            call, view = self._getter(kind, vrs)
            self._reads.append((call, view, np.asarray(pos)))

    def read(self) -> np.ndarray:
        """The selected outputs as float64 (Booleans 0/1), a new array in the order of :meth:`select`."""
        out = np.empty(len(self._outputs))
        mark = self._mark
        try:
            for call, view, pos in self._reads:
                call()
                out[pos] = view
        except FMICallException as exc:
            raise PlantError(f"{exc.function} failed: {self._since(mark)}") from None
        return out

    def step(self, t: float, h: float, inputs: Sequence[float] | np.ndarray) -> None:
        """Set the selected inputs and advance from ``t`` by ``h`` (s).

        Raises
        ------
        PlantError
            If the FMU rejects an input or the step (e.g. a non-finite state), with its message.
        """
        self._in_view[:] = inputs
        mark = self._mark
        try:
            self._set_inputs()
            self._do_step(t, h)
        except FMICallException as exc:
            raise PlantError(f"{exc.function} failed at t = {t:.6g} s: {self._since(mark)}") from None

    def fmi_pointers(self) -> dict:
        """The FMU's own FMI functions and the selection of :meth:`select`, for a loop in C.

        Returns addresses of the set-Real/Float64, doStep and get functions of this FMU
        (FMI 2.0 or 3.0 signatures, ``fmi3`` says which), the instance handle, the input value
        references, and per output type kind the positions and value references.
        """
        if not self._outputs:
            raise RuntimeError("call select() first")
        dll = self._slave.dll  # the FMU's loaded binary (fmpy's public handle)
        names = (("fmi3SetFloat64", "fmi3DoStep", "fmi3GetFloat64", "fmi3GetInt32", "fmi3GetBoolean") if self._fmi3
                 else ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean"))
        keys = ("set_real", "do_step", "get_real", "get_int", "get_bool")
        spec = {k: ctypes.cast(getattr(dll, name), ctypes.c_void_p).value for k, name in zip(keys, names, strict=True)}
        instance = self._component if isinstance(self._component, int) else self._component.value
        spec.update(fmi3=self._fmi3, instance=instance, inputs=list(self._in_vrs), n_out=len(self._outputs),
                    outputs={k: (list(p), list(v)) for k, (p, v) in self._out_groups.items()})
        return spec

    def failure(self, function: str, mark: int, t: float | None = None) -> PlantError:
        """The :class:`PlantError` of a failed FMI call made outside this wrapper (e.g. from C)."""
        where = "" if t is None else f" at t = {t:.6g} s"
        return PlantError(f"{function} failed{where}: {self._since(mark)}")

    @property
    def log_mark(self) -> int:
        """Count of FMU log messages so far (pass to :meth:`failure`)."""
        return self._mark

    def reset(self) -> None:
        """Back to the state after instantiation (start values); :meth:`setup` again before stepping."""
        self._call(self._slave.reset)
        self._initialized = False

    # ---- FMU state -------------------------------------------------------------------------------
    def get_state(self):
        """A copy of the FMU's state (free it with :meth:`free_state`)."""
        return self._call(self._slave.getFMUState)

    def set_state(self, state) -> None:
        """Roll back to a state from :meth:`get_state`."""
        self._call(self._slave.setFMUState, state)

    def free_state(self, state) -> None:
        self._call(self._slave.freeFMUState, state)

    def serialize_state(self, state) -> bytes:
        return bytes(self._call(self._slave.serializeFMUState, state))

    def deserialize_state(self, data: bytes):
        return self._call(self._slave.deserializeFMUState, data)

    # ---- closing ---------------------------------------------------------------------------------
    def close(self) -> None:
        """Terminate (if initialised), free the instance and remove the extracted copy. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._initialized:
            try:
                self._slave.terminate()
            except FMICallException:
                pass  # an instance that failed may refuse to terminate; freeing it is still fine
        self._slave.freeInstance()
        if not self._fmi3:
            _FMI2_LOGS.pop(self._log_key, None)
        if self._owned_dir:
            shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> PlantFMU:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
