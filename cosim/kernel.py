"""The master's inner loop in C (``cosim/c/cosim_kernel.c``), built on first use into ``build/kernel``.

The same library carries the log's encoders: JSON (``cosim/c/json_rows.c``, used by
:meth:`cosim.run_data.RunData.encode`), CDR (``cosim/c/cdr_rows.c``, used by :mod:`cosim.cdr_log`) and
the 3D topics (``cosim/c/scene_rows.c`` with the robot's generated ``<name>_scene.c``, used by
:mod:`cosim.foxglove_scene`).

The loop calls the plant FMU's own FMI functions (FMI 2.0 or 3.0, taken from the loaded
FMU) and the controller library's ``sensorless_step``, so behaviour is that of the
Python loop of :mod:`cosim.master` step for step, without its per-step Python overhead
(about 25 us per step with fmpy and ctypes). :func:`load_kernel` returns ``None`` when no
C compiler is available; the master then keeps its Python loop.
"""

from __future__ import annotations

import ctypes as C
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

import fmpy
import numpy as np

from codegen.build import GENERATED, ROOT, SANITIZE, BuildError, compile_shared, robot_define
from codegen.robot_file import DEFAULT_ROBOT

__all__ = ["CDR_SOURCE", "CODES", "JSON_SOURCE", "KERNEL_SOURCE", "SCENE_SOURCE", "Kernel", "Plan", "Report",
           "build_error", "kernel_path", "load_kernel"]

KERNEL_SOURCE = Path(__file__).resolve().parent / "c" / "cosim_kernel.c"
JSON_SOURCE = Path(__file__).resolve().parent / "c" / "json_rows.c"
CDR_SOURCE = Path(__file__).resolve().parent / "c" / "cdr_rows.c"
SCENE_SOURCE = Path(__file__).resolve().parent / "c" / "scene_rows.c"
_SOURCES = [KERNEL_SOURCE, JSON_SOURCE, CDR_SOURCE, SCENE_SOURCE]
FMI_HEADERS = Path(fmpy.__file__).resolve().parent / "c-code"  # the FMI 2.0 and 3.0 standard headers
_HEADERS = [ROOT / "codegen" / "c" / "sensorless_controller.h",
            *(FMI_HEADERS / f"fmi{v}FunctionTypes.h" for v in (2, 3))]
MAX_VARS = 64
CODES = {0: "ok", 1: "nonfinite", 2: "controller", 3: "get", 4: "set", 5: "doStep", 6: "bad plan"}


class Plan(C.Structure):
    _fields_ = [("fmi3", C.c_int), ("n_in", C.c_int), ("n_real", C.c_int), ("n_int", C.c_int), ("n_bool", C.c_int),
                ("n_out", C.c_int), ("instance", C.c_void_p)] + [
        (k, C.c_void_p) for k in ("set_real", "do_step", "get_real", "get_int", "get_bool")] + [
        (k, C.c_uint32 * MAX_VARS) for k in ("vr_in", "vr_real", "vr_int", "vr_bool")] + [
        (k, C.c_int * MAX_VARS) for k in ("pos_real", "pos_int", "pos_bool")] + [
        ("ctl_step", C.c_void_p), ("ctl_state", C.c_void_p), ("Ts", C.c_double), ("noise", C.c_void_p)]


class Report(C.Structure):
    _fields_ = [("k", C.c_long), ("code", C.c_int), ("status", C.c_int), ("failed_call", C.c_int),
                ("degenerate", C.c_long)]


def _sanitized() -> bool:
    """The sanitized builds are the default ones (``SENSORLESS_SANITIZE=1``, as in :mod:`codegen.build`)."""
    return os.environ.get("SENSORLESS_SANITIZE", "") not in ("", "0")


def kernel_path(robot: str = DEFAULT_ROBOT) -> Path:
    """The built kernel library of ``robot`` (its structs are sized for it); the name carries the
    hash of its sources, so a change rebuilds it."""
    h = hashlib.sha256()
    for p in [*_sources(robot), *_HEADERS, GENERATED / f"{robot}_sizes.h", GENERATED / f"{robot}_robot.h",
              GENERATED / f"{robot}_scene.h"]:
        h.update(p.read_bytes())
    folder = ROOT / "build" / ("sanitize/kernel" if _sanitized() else "kernel")
    return folder / f"lib{robot}_cosim_kernel-{h.hexdigest()[:12]}.so"


def _sources(robot: str) -> list[Path]:
    """The kernel's C files for ``robot``: the hand-written ones and its generated scene kinematics."""
    return [*_SOURCES, GENERATED / f"{robot}_scene.c"]


def _build(target: Path, robot: str) -> None:
    """Compile into a private folder, then rename: concurrent processes never see half a library."""
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=target.parent))
    try:
        flags = [robot_define(robot), *([*SANITIZE, "-g"] if _sanitized() else [])]
        built = compile_shared(_sources(robot), tmp / target.name,
                               [ROOT / "codegen" / "c", ROOT / "generated", FMI_HEADERS], flags)
        os.replace(built, target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class Kernel:
    """The loaded kernel: :meth:`plan` binds a plant and a controller, :meth:`run_block` runs steps."""

    def __init__(self, path: Path, robot: str):
        self.lib = C.CDLL(str(path))
        self.lib.cosim_run_block.argtypes = [C.POINTER(Plan), C.c_long, C.c_long, C.c_long, C.c_void_p, C.c_void_p,
                                             C.POINTER(Report)]
        self.lib.json_rows.restype = C.c_long
        self.lib.json_rows.argtypes = [C.c_void_p, C.c_long, C.c_int, C.c_void_p, C.c_void_p, C.c_void_p, C.c_int,
                                       C.c_int, C.c_int, C.c_void_p, C.c_long, C.c_void_p]
        self.lib.json_number.restype = C.c_int
        self.lib.json_number.argtypes = [C.c_double, C.c_char_p]
        sizes = (C.c_int * 3)()
        self.lib.cosim_kernel_sizes(sizes)
        from codegen.binding import structs

        expect = [C.sizeof(Plan), C.sizeof(Report), C.sizeof(structs(robot).Output)]
        if list(sizes) != expect:
            raise RuntimeError(f"{path}: struct sizes {list(sizes)} differ from the binding's {expect}")

    @staticmethod
    def plan(plant, controller, Ts: float, noise: np.ndarray | None) -> Plan:
        """Plan for ``plant`` (a selected :class:`~cosim.plant.fmu.PlantFMU`) and ``controller``."""
        spec = plant.fmi_pointers()
        p = Plan()
        p.fmi3, p.instance = int(spec["fmi3"]), spec["instance"]
        for k in ("set_real", "do_step", "get_real", "get_int", "get_bool"):
            setattr(p, k, spec[k])
        p.n_in = len(spec["inputs"])
        p.vr_in[:p.n_in] = spec["inputs"]
        p.n_out = spec["n_out"]
        for kind in ("real", "int", "bool"):
            pos, vrs = spec["outputs"].get(kind, ([], []))
            setattr(p, f"n_{kind}", len(vrs))
            getattr(p, f"vr_{kind}")[:len(vrs)] = vrs
            getattr(p, f"pos_{kind}")[:len(pos)] = pos
        p.ctl_step = C.cast(controller.lib.sensorless_step, C.c_void_p).value
        p.ctl_state = C.addressof(controller.state)
        p.Ts = Ts
        p.noise = noise.ctypes.data if noise is not None else None
        return p

    def run_block(self, plan: Plan, k0: int, k1: int, last: int, raw_plant: np.ndarray, raw_ctl: np.ndarray,
                  report: Report) -> int:
        """Steps ``k0 <= k < k1``; returns the report's code (0 when all ran)."""
        return self.lib.cosim_run_block(C.byref(plan), k0, k1, last, raw_plant.ctypes.data, raw_ctl.ctypes.data,
                                        C.byref(report))


_KERNEL: dict = {}


def load_kernel(robot: str = DEFAULT_ROBOT) -> Kernel | None:
    """``robot``'s kernel, built if needed; ``None`` when it cannot be built (:func:`build_error` says why)."""
    if robot in _KERNEL:
        return _KERNEL[robot]
    kernel = None
    try:
        path = kernel_path(robot)  # OSError when the C source is not installed
        if not path.exists():
            _build(path, robot)
        kernel = Kernel(path, robot)
    except (BuildError, OSError) as exc:
        _KERNEL["error"] = str(exc).splitlines()[-1] if str(exc) else type(exc).__name__
    _KERNEL[robot] = kernel
    return kernel


def build_error() -> str | None:
    """Why :func:`load_kernel` returned ``None``, if it did."""
    return _KERNEL.get("error")
