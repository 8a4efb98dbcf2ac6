"""Build the bare-metal replay program for a target's board and run it under QEMU.

:func:`build_program` links the target's startup and port (``port_<arch>.c``), ``main.c`` and
a ``recording.c`` written from a recorded run against the cross-built controller library,
with the C library, semihosting and linker script of the target's description
(:data:`codegen.targets.TARGETS`). :func:`run` boots it on the target's QEMU machine with
``-icount shift=0``, so one instruction advances virtual time by exactly 1 ns and the
program's counter measures instructions; its calibration loop of known length gives
instructions per tick. The result holds every sample's outputs decoded bit-exactly from
their hex patterns.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..build import BuildError, _run
from ..cross import CSRC, build_dir, build_library, compile_objects, law_dir, target, target_flags, tool
from ..targets import EMBEDDED
from .recording_c import write_c

__all__ = ["TargetRun", "build_program", "parse", "qemu_command", "run"]

#: QEMU options common to every target: no display, monitor or serial port; semihosting with its
#: console on stdout (newlib's ``:tt`` writes and picolibc's per-character writes alike); one
#: instruction per virtual ns.
QEMU_COMMON = ("-display", "none", "-monitor", "none", "-serial", "none", "-chardev", "stdio,id=console",
               "-semihosting-config", "enable=on,target=native,chardev=console", "-icount", "shift=0")


def build_program(recording, target_name: str, precision: str) -> Path:
    """Build ``build/<target>-<precision>/<robot>/qemu/prog.elf`` replaying ``recording``; return its path.

    Parameters
    ----------
    recording
        Any object with ``config`` (:class:`~codegen.binding.ControllerConfig`, which names the
        robot), ``quantum`` (rad per count, per joint) and ``counts`` (steps × joints), e.g. a
        ``cosim.recording.Recording``.
    target_name, precision : str
        Keys of :data:`codegen.targets.TARGETS` and :data:`codegen.cross.PRECISIONS`.
    """
    tgt, robot = target(target_name), recording.config.robot
    lib = build_library(target_name, precision, robot)
    out = build_dir(target_name, precision, robot) / "qemu"
    flags = target_flags(target_name, precision, robot)
    sources = [*(EMBEDDED / s for s in (*tgt.startup, f"port_{tgt.arch}.c", "main.c")),
               write_c(recording.config, recording.quantum, recording.counts, out / "recording.c")]
    objects = compile_objects(sources, out / "obj", [EMBEDDED, law_dir(target_name, precision, robot), CSRC],
                              target_name, flags)
    elf = out / "prog.elf"
    _run([tool("gcc", target_name), *flags, *tgt.link, f"-T{EMBEDDED / tgt.linker_script}", "-Wl,--gc-sections",
          "-o", str(elf), *map(str, objects), str(lib), "-lm"])
    return elf


def qemu_command(elf: Path, target_name: str) -> list[str]:
    """QEMU invocation of the target's machine for ``elf``."""
    tgt = target(target_name)
    if shutil.which(tgt.qemu[0]) is None:
        raise BuildError(f"{tgt.qemu[0]} not found: install {tgt.packages[2]}")
    return [*tgt.qemu, *QEMU_COMMON, "-kernel", str(elf)]


@dataclass
class TargetRun:
    """Outputs of one replay on the target.

    Attributes
    ----------
    tau, r : ndarray, (steps, n)
        Torque and residual, N m.
    f : ndarray, (steps,)
        Force norm of the output struct, N m.
    mode, status, link : ndarray of int, (steps,)
        Supervisor mode, step status, detected link.
    ticks : ndarray of int, (steps,)
        Counter ticks inside each ``sensorless_step``.
    instructions_per_tick : float
        From the calibration loop (the target's ``instructions_per_tick`` when QEMU counts right).
    stack_bytes : int
        Measured stack high-water mark of ``sensorless_step``, bytes.
    struct_sizes : tuple of int
        ``sizeof`` of ``sensorless_params``, ``sensorless_state``, ``sensorless_output``, bytes.
    """

    tau: np.ndarray
    r: np.ndarray
    f: np.ndarray
    mode: np.ndarray
    status: np.ndarray
    link: np.ndarray
    ticks: np.ndarray
    instructions_per_tick: float
    stack_bytes: int
    struct_sizes: tuple[int, int, int]

    @property
    def instructions(self) -> np.ndarray:
        """Instructions executed by each ``sensorless_step`` (resolution one tick)."""
        return self.ticks * self.instructions_per_tick


def _real(word: str) -> float:
    fmt = ">d" if len(word) == 16 else ">f"
    return struct.unpack(fmt, bytes.fromhex(word))[0]


def parse(stdout: str) -> TargetRun:
    """Decode the program's output (format in ``main.c``)."""
    rows, calib, stack, sizes, done = [], None, None, None, None
    for head, *fields in (line.split() for line in stdout.splitlines() if line.strip()):
        if head == "row":
            rows.append(fields)
        elif head == "calib":
            calib = int(fields[0]) / int(fields[1])
        elif head == "stack":
            stack = int(fields[0])
        elif head == "sizes":
            sizes = tuple(int(v) for v in fields)
        elif head == "done":
            done = int(fields[0])
    in_order = [int(row[0]) for row in rows] == list(range(len(rows)))
    widths = {len(row) for row in rows}
    if done != len(rows) or not in_order or len(widths) > 1 or None in (calib, stack, sizes):
        raise BuildError(f"target output incomplete ({len(rows)} rows, done={done}):\n{stdout[-2000:]}")
    n = (widths.pop() - 6) // 2 if rows else 0  # k status mode link tau[n] r[n] f ticks
    ints = np.array([[int(v) for v in row[1:4]] + [int(row[-1])] for row in rows])
    reals = np.array([[_real(v) for v in row[4:-1]] for row in rows])
    return TargetRun(reals[:, :n], reals[:, n:2 * n], reals[:, 2 * n], ints[:, 1], ints[:, 0], ints[:, 2],
                     ints[:, 3], calib, stack, sizes)


def run(elf: Path, target_name: str, timeout: float = 300.0) -> TargetRun:
    """Run ``elf`` under the target's QEMU and decode its output; :class:`BuildError` if it fails or times out."""
    cmd = qemu_command(elf, target_name)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise BuildError(f"{' '.join(cmd)} did not finish in {timeout} s") from None
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(cmd)} exited {proc.returncode}\n{proc.stdout[-2000:]}{proc.stderr}")
    return parse(proc.stdout)
