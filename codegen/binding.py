"""Thin ctypes binding of a robot's compiled controller library (``lib<name>_controller.so``).

The structs mirror ``codegen/c/sensorless_controller.h``; their array sizes are read from the
robot's generated ``generated/<name>_sizes.h`` (one set of struct classes per robot, built on
first use), and checked against the library's own ``sensorless_struct_sizes`` when it is
loaded, so a layout drift fails at once instead of corrupting memory. A bad status from C
becomes a :class:`ControllerError` carrying the status and the library's message.
"""

from __future__ import annotations

import ctypes as C
import re
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import ClassVar

import numpy as np

from .build import CSRC, GENERATED, library_path
from .robot_file import DEFAULT_ROBOT

__all__ = [
    "STATUS",
    "Controller",
    "ControllerConfig",
    "ControllerError",
    "Estimator",
    "GeneratedFunction",
    "Mode",
    "ReactionConfig",
    "RobotSizes",
    "Structs",
    "load_library",
    "structs",
]

STATUS = {0: "OK", 1: "ERR_NULL", 2: "ERR_PARAM", 3: "ERR_INPUT", 4: "ERR_TIME", 5: "ERR_NUMERIC", 6: "ERR_DEGENERATE",
          7: "ERR_STATE"}
Real = C.c_double


@dataclass(frozen=True)
class RobotSizes:
    """Dimensions of one robot's generated functions (``generated/<name>_sizes.h``).

    Attributes
    ----------
    name : str
        Robot name, the prefix of its generated symbols.
    n, theta_size, ident_size, friction_size : int
        Joints, length of the model vector ``theta``, of the contact estimate, of the friction vector.
    contact_point : tuple of float
        Default of the point law's ``contact_point`` (3 per link, m, each link's tip in its frame);
        empty for a robot without that law (a planar arm).
    """

    name: str
    n: int
    theta_size: int
    ident_size: int
    friction_size: int
    contact_point: tuple[float, ...] = ()

    @classmethod
    def read(cls, robot: str, folder: Path = GENERATED) -> RobotSizes:
        """Parse ``<folder>/<robot>_sizes.h``; a missing file says which command writes it."""
        path = Path(folder) / f"{robot}_sizes.h"
        if not path.exists():
            raise FileNotFoundError(f"{path} not generated: run `make codegen ROBOT={robot}`")
        text = path.read_text()
        defines = {m[1]: int(m[2]) for m in re.finditer(rf"#define {robot.upper()}_(\w+) (\d+)\b", text)}
        point = re.search(rf"#define {robot.upper()}_CONTACT_POINT_DEFAULT {{([^}}]*)}}", text)
        return cls(robot, defines["N"], defines["THETA_SIZE"], defines["IDENT_SIZE"], defines["FRICTION_SIZE"],
                   tuple(float(v) for v in point[1].split(",")) if point else ())


class Mode:
    """Supervisor modes (sensorless_mode)."""

    FREE, COLLISION, HYBRID = 0, 1, 2
    NAMES = ("free", "collision", "hybrid")


class Estimator:
    """Velocity estimators (sensorless_velocity), by name as scenarios spell them."""

    BY_NAME: ClassVar[dict[str, int]] = {"observer": 0, "difference": 1, "filtered": 2}


class _OutputBase(C.Structure):
    def as_dict(self) -> dict:
        """Plain Python values (lists for vectors)."""
        return {name: (list(v) if not isinstance(v, (int, float)) else v)
                for name, v in ((f[0], getattr(self, f[0])) for f in self._fields_)}


@dataclass(frozen=True)
class Structs:
    """The ctypes mirrors of the C structs for one robot: ``Params``, ``State``, ``Output``."""

    sizes: RobotSizes
    Params: type
    State: type
    Output: type


def structs(robot: str = DEFAULT_ROBOT) -> Structs:
    """Struct classes sized for ``robot`` (from its generated sizes header); one set per robot."""
    return _structs(robot)


@cache
def _structs(robot: str) -> Structs:
    sz = RobotSizes.read(robot)
    N = sz.n
    reaction_params, reaction_state, history = _reaction_structs(N)
    params = type("Params", (C.Structure,), {"_fields_": [
        ("theta", Real * sz.theta_size), ("Ts", Real), ("K", Real * N), ("threshold", Real * N), ("q_d", Real * N),
        ("Kp", Real * N), ("Kd", Real * N), ("v_threshold", Real), ("dwell", Real), ("f_d", Real),
        ("s_amplitude", Real), ("s_frequency", Real), ("gains", Real * 4), ("observer_omega", Real), ("v_max", Real),
        ("estimator", C.c_int), ("contact_model", C.c_int), ("enable_hybrid", C.c_int), ("max_missed", C.c_int),
    ] + ([("contact_point", Real * len(sz.contact_point))] if sz.contact_point else []) + [
        ("reaction", reaction_params),
        ("friction", Real * sz.friction_size), ("threshold_velocity", Real * N), ("threshold_torque", Real * N),
        ("threshold_stick", Real * N), ("threshold_stick_velocity", Real * N),
        ("contact_fraction", Real), ("threshold_mode", C.c_int),
    ]})
    state = type("State", (C.Structure,), {"_fields_": [
        (k, Real * N) for k in ("q_hat", "v_hat", "integral", "r", "tau", "xi", "q_last")] + [
        (k, Real) for k in ("t_prev", "t_detect", "t_switch", "quiet_time")] + [
        (k, C.c_int) for k in ("mode", "detected_link", "started", "marker")] + [
        ("reaction", reaction_state), ("p", params), ("friction_on", C.c_int), ("history", history)]})
    output = type("Output", (_OutputBase,), {
        "__doc__": "One sample's outputs (sensorless_output); arrays are ctypes arrays, see ``as_dict``.",
        "_fields_": [(k, Real * N) for k in ("tau", "r", "dq_est", "s", "s_d")] + [
            ("f", Real), ("f_d", Real), ("estimate", Real * sz.ident_size), ("threshold", Real * N),
            ("mode", C.c_int), ("detected_link", C.c_int), ("contact", C.c_int)]})
    return Structs(sz, params, state, output)


def _history_length() -> int:
    """``SENSORLESS_HISTORY``, the retract path's samples, as ``sensorless_reaction.h`` sets it."""
    return int(re.search(r"#define SENSORLESS_HISTORY (\d+)", (CSRC / "sensorless_reaction.h").read_text())[1])


def _reaction_structs(n: int) -> tuple[type, type, type]:
    """ctypes mirrors of ``sensorless_reaction_params``, ``_state`` and ``sensorless_history``."""
    params = type("ReactionParams", (C.Structure,), {"_fields_": [
        ("strategy", C.c_int), ("after_release", C.c_int), ("K_R", Real * n), ("retract_time", Real),
        ("release_threshold", Real), ("release_dwell", Real)]})
    state = type("ReactionState", (C.Structure,), {"_fields_": [
        ("q_ref", Real * n), ("bias", Real * n), ("quiet_sum", Real * n), ("quiet", Real)] + [
        (k, C.c_int) for k in ("samples", "active", "held", "count", "head", "skip")]})
    history = type("History", (C.Structure,), {"_fields_": [("q", Real * n * _history_length())]})
    return params, state, history


@dataclass
class ReactionConfig:
    """What the controller does after a detected collision (``sensorless_reaction.h``, SI units).

    ``strategy`` is one of :attr:`STRATEGIES` (the paper's hybrid law is
    ``ControllerConfig.enable_hybrid`` with strategy ``none``); ``K_R`` the per-joint gain of
    ``reflex`` (dimensionless) or ``admittance`` (rad/(N m s)), empty for zeros;
    ``retract_time`` (s) how long ``retract`` runs back along the executed path. The contact is
    released once ``||r - bias||`` stays below ``release_threshold`` (N m; None:
    :attr:`RELEASE_FRACTION` of the detection threshold) for ``release_dwell`` (s); then the
    arm holds its position or resumes the task (``after_release``).
    """

    STRATEGIES: ClassVar[tuple[str, ...]] = ("none", "stop", "reflex", "admittance", "retract")
    AFTER_RELEASE: ClassVar[tuple[str, ...]] = ("hold", "resume")
    #: release threshold as a fraction of the detection threshold when none is given
    RELEASE_FRACTION: ClassVar[float] = 0.5

    strategy: str = "none"
    after_release: str = "hold"
    K_R: tuple[float, ...] = ()
    retract_time: float = 0.0
    release_threshold: float | None = None
    release_dwell: float = 0.1

    def fill(self, target, n: int, threshold: float) -> None:
        """Write into a ctypes ``ReactionParams`` of ``n`` joints."""
        if self.K_R and len(self.K_R) != n:
            raise ValueError(f"ReactionConfig.K_R must have {n} values, got {len(self.K_R)}")
        target.strategy = self.STRATEGIES.index(self.strategy)
        target.after_release = self.AFTER_RELEASE.index(self.after_release)
        target.K_R[:] = [float(k) for k in self.K_R] or [0.0] * n
        target.retract_time = self.retract_time
        target.release_threshold = (self.release_threshold if self.release_threshold is not None
                                    else self.RELEASE_FRACTION * threshold)
        target.release_dwell = self.release_dwell


@dataclass
class ControllerConfig:
    """Parameters of one controller instance (SI units; see the C header for each field).

    ``theta`` is the controller's model of the robot (``ArmParameters.vector()``); ``robot``
    names the generated controller it runs on (``lib<robot>_controller.so``).
    ``v_max`` (rad/s) bounds the joint speed a reading may imply: one farther than
    ``v_max * h`` from the estimate after ``h`` seconds is an encoder glitch and rejected.
    ``max_missed`` is how many missed or rejected samples in a row the controller bridges
    (integrating over the elapsed time). ``contact_point`` (m, 3 per link, link k's point in its
    own frame) is where ``contact_model="point"`` assumes a contact on each link; None takes each
    link's tip from the robot's generated sizes header. The defaults here are the only ones:
    scenarios that do not set them use these.

    Robust detection: ``threshold`` (N m) is the collision threshold theta_0 of every joint
    unless ``thresholds`` gives one per joint; ``friction`` is the model's ``[b_i, c_i, v_s]``
    (None: no friction); ``threshold_mode`` ``"dynamic"`` makes the threshold grow as
    ``theta_0,i + D_i max(0, 1 - |v_i|/v_w,i) + a_i |v_i| + b_i |tau_i - g_i(q)|`` with
    ``threshold_stick`` (D, N m, None: 0), ``threshold_stick_velocity`` (v_w, rad/s, None: 1),
    ``threshold_velocity`` (a, N m s/rad) and ``threshold_torque`` (b); the output's ``contact`` flag is set above
    ``contact_fraction`` times the collision threshold.
    """

    theta: list[float]
    Ts: float
    K: list[float]
    threshold: float
    q_d: list[float]
    Kp: list[float]
    Kd: list[float]
    v_threshold: float
    dwell: float
    f_d: float
    s_amplitude: float
    s_frequency: float
    gains: list[float]
    observer_omega: float
    estimator: str = "observer"
    contact_model: str = "internal"
    enable_hybrid: bool = True
    v_max: float = 50.0
    max_missed: int = 3
    robot: str = DEFAULT_ROBOT
    contact_point: list[float] | None = None
    reaction: ReactionConfig = field(default_factory=ReactionConfig)
    thresholds: list[float] | None = None
    friction: list[float] | None = None
    threshold_mode: str = "fixed"
    threshold_velocity: list[float] | None = None
    threshold_torque: list[float] | None = None
    threshold_stick: list[float] | None = None
    threshold_stick_velocity: list[float] | None = None
    contact_fraction: float = 0.5

    #: Contact models by name (the C ``contact_model``); ``point`` needs a robot with the point law.
    CONTACT_MODELS: ClassVar[dict[str, int]] = {"internal": 0, "tip": 1, "point": 2}
    #: threshold_mode names as scenarios spell them, and their C values.
    THRESHOLD_MODES: ClassVar[dict[str, int]] = {"fixed": 0, "dynamic": 1}

    def joint_thresholds(self, n: int) -> list[float]:
        """theta_0,i of each of the ``n`` joints (N m): ``thresholds`` if given, else ``threshold`` for all."""
        return list(self.thresholds) if self.thresholds is not None else [self.threshold] * n

    def _struct_value(self, name: str, sizes: RobotSizes):
        """The value of the C field ``name``: names mapped to codes, absent vectors to their neutral value."""
        n = sizes.n
        value = getattr(self, name, None)
        if name == "threshold":
            return self.joint_thresholds(n)
        if name == "friction" and value is None:
            return [0.0] * sizes.friction_size  # v_s = 0: no friction
        if name in ("threshold_velocity", "threshold_torque", "threshold_stick") and value is None:
            return [0.0] * n
        if name == "threshold_stick_velocity" and value is None:
            return [1.0] * n  # rad/s: any v_w > 0 is neutral with D = 0
        if name == "contact_point" and value is None:
            return sizes.contact_point
        if name == "threshold_mode":
            return self.THRESHOLD_MODES[value]
        if name == "estimator":
            return Estimator.BY_NAME[value]
        if name == "contact_model":
            return self.CONTACT_MODELS[value]
        if name == "enable_hybrid":
            return int(bool(value))
        return value

    def to_struct(self):
        """The C ``sensorless_params`` of :attr:`robot`."""
        st = structs(self.robot)
        params = st.Params
        p = params()
        for name, _ in params._fields_:
            if name == "reaction":  # its release threshold defaults to a fraction of the lowest threshold
                self.reaction.fill(p.reaction, st.sizes.n, min(self._struct_value("threshold", st.sizes)))
                continue
            value = self._struct_value(name, st.sizes)
            if isinstance(value, (list, tuple, np.ndarray)):
                target = getattr(p, name)
                if len(value) != len(target):
                    raise ValueError(f"ControllerConfig.{name} must have {len(target)} values for robot "
                                     f"{self.robot}, got {len(value)}")
                target[:] = [float(v) for v in value]
            else:
                setattr(p, name, value)
        return p


class ControllerError(RuntimeError):
    """A call into the controller library returned a bad status."""

    def __init__(self, status: int, message: str):
        self.status = status
        super().__init__(f"controller: {STATUS.get(status, status)}: {message}")


_LIBS: dict[str, C.CDLL] = {}


def load_library(path: str | Path | None = None, robot: str = DEFAULT_ROBOT) -> C.CDLL:
    """Load (once) and check ``robot``'s controller library; default ``build/lib/lib<robot>_controller.so``."""
    path = str(path or library_path(robot))
    if path in _LIBS:
        return _LIBS[path]
    if not Path(path).exists():
        raise FileNotFoundError(f"controller library {path} not built: run `make codegen ROBOT={robot}`")
    st = structs(robot)
    lib = C.CDLL(path)
    lib.sensorless_init.argtypes = [C.POINTER(st.State), C.POINTER(st.Params), C.c_char_p, C.c_int]
    lib.sensorless_step.argtypes = [C.POINTER(st.State), Real, C.POINTER(Real), C.POINTER(st.Output)]
    lib.sensorless_status_text.restype = C.c_char_p
    sizes = (C.c_int * 3)()
    lib.sensorless_struct_sizes(sizes)
    expect = [C.sizeof(st.Params), C.sizeof(st.State), C.sizeof(st.Output)]
    if list(sizes) != expect:
        raise RuntimeError(f"{path}: struct sizes {list(sizes)} differ from the binding's {expect} for robot {robot}")
    _LIBS[path] = lib
    return lib


class Controller:
    """One controller instance of ``config.robot``; state is owned by this object.

    Examples
    --------
    >>> ctl = Controller(ControllerConfig(theta=load_robot().vector(), ...))  # doctest: +SKIP
    >>> out = ctl.step(0.0, [0.0, 0.0]); out.tau[0]                           # doctest: +SKIP
    """

    def __init__(self, config: ControllerConfig, library: str | Path | None = None):
        self.lib = load_library(library, config.robot)
        self.config = config
        self.structs = structs(config.robot)
        self.n = self.structs.sizes.n
        self._params = config.to_struct()
        self._state = self.structs.State()
        self._out = self.structs.Output()
        self._q = (Real * self.n)()
        msg = C.create_string_buffer(256)
        status = self.lib.sensorless_init(C.byref(self._state), C.byref(self._params), msg, 256)
        if status:
            raise ControllerError(status, msg.value.decode())

    def step(self, t: float, q_meas, strict: bool = True):
        """One sample at time ``t`` (s) with encoder readings ``q_meas`` (rad).

        Returns the library's output struct (reused between calls: copy what you keep).
        With ``strict`` a bad status raises :class:`ControllerError`; otherwise the status
        is in :attr:`status`.
        """
        for i in range(self.n):
            self._q[i] = q_meas[i]
        self.status = self.lib.sensorless_step(C.byref(self._state), t, self._q, C.byref(self._out))
        if self.status and strict:
            raise self.error(self.status)
        return self._out

    def error(self, status: int) -> ControllerError:
        """The :class:`ControllerError` of ``status``, with the library's own text for it."""
        return ControllerError(status, self.lib.sensorless_status_text(status).decode())

    @property
    def output(self):
        """The output struct every :meth:`step` fills in place."""
        return self._out

    @property
    def state(self):
        """The C state struct (read-only use)."""
        return self._state


class GeneratedFunction:
    """Call one CasADi-generated function of a loaded library by name (dense inputs/outputs).

    Reads the function's own ``_n_in``, ``_sparsity_in`` and ``_work`` entry points
    (``casadi_int`` is ``int`` in this project's generated code), so any generated function
    can be evaluated from Python without CasADi, e.g. to compare the compiled code with the
    symbolic model.
    """

    def __init__(self, name: str, library: str | Path | None = None, robot: str = DEFAULT_ROBOT):
        lib = load_library(library, robot)
        self.name = name
        self._f = getattr(lib, name)
        sp = C.POINTER(C.c_int)
        for suffix, res in (("_sparsity_in", sp), ("_sparsity_out", sp), ("_n_in", C.c_int), ("_n_out", C.c_int)):
            getattr(lib, name + suffix).restype = res
        self.n_in, self.n_out = getattr(lib, name + "_n_in")(), getattr(lib, name + "_n_out")()
        self.nnz_in = [self._nnz(getattr(lib, name + "_sparsity_in")(i)) for i in range(self.n_in)]
        self.nnz_out = [self._nnz(getattr(lib, name + "_sparsity_out")(i)) for i in range(self.n_out)]
        sizes = [C.c_int() for _ in range(4)]
        getattr(lib, name + "_work")(*[C.byref(x) for x in sizes])
        self._iw = (C.c_int * max(sizes[2].value, 1))()
        self._w = (Real * max(sizes[3].value, 1))()

    @staticmethod
    def _nnz(sp) -> int:
        nrow, ncol = sp[0], sp[1]
        if sp[2] == 1:  # CasADi's compressed marker for a dense pattern (colind[0] is 0 otherwise)
            return nrow * ncol
        return sp[2 + ncol]

    def __call__(self, *args) -> list[np.ndarray]:
        if len(args) != self.n_in:
            raise TypeError(f"{self.name} takes {self.n_in} inputs, got {len(args)}")
        ins = []
        for i, (a, n) in enumerate(zip(args, self.nnz_in, strict=True)):
            v = np.ascontiguousarray(np.asarray(a, dtype=float).ravel(order="F"))
            if v.size != n:
                raise ValueError(f"{self.name} input {i} needs {n} values, got {v.size}")
            ins.append(v)
        outs = [np.zeros(n) for n in self.nnz_out]
        arg = (C.POINTER(Real) * max(self.n_in, 1))(*[v.ctypes.data_as(C.POINTER(Real)) for v in ins])
        res = (C.POINTER(Real) * max(self.n_out, 1))(*[v.ctypes.data_as(C.POINTER(Real)) for v in outs])
        if self._f(arg, res, self._iw, self._w, 0):
            raise RuntimeError(f"{self.name} returned an error")
        return outs
