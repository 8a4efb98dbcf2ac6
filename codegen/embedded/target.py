"""Build the bare-metal replay program for the MPS2 AN386 board and run it under QEMU.

:func:`build_program` links ``startup.c``, ``main.c`` and a ``recording.c`` written from a
:class:`~codegen.embedded.recording.Recording` against the cross-built controller library
(newlib with ``--specs=rdimon.specs`` for semihosting, the program's own startup and linker
script). :func:`run` boots it on ``qemu-system-arm -M mps2-an386`` with ``-icount shift=0``,
so one instruction advances virtual time by exactly 1 ns and SysTick ticks measure
instructions; the program's calibration loop of known length gives instructions per tick.
The result holds every sample's outputs decoded bit-exactly from their hex patterns.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..build import BuildError, _run
from ..cross import CSRC, build_dir, build_library, compile_objects, law_dir, target_flags, tool
from .recording import Recording, write_c

__all__ = ["HERE", "QEMU", "TARGET", "TargetRun", "build_program", "parse", "qemu_command", "run"]

TARGET = "cortex-m4f"
QEMU = "qemu-system-arm"
HERE = Path(__file__).resolve().parent
LINKER_SCRIPT = HERE / "mps2_an386.ld"


def build_program(recording: Recording, precision: str) -> Path:
    """Build ``build/cortex-m4f-<precision>/qemu/prog.elf`` replaying ``recording``; return its path."""
    lib = build_library(TARGET, precision)
    out = build_dir(TARGET, precision) / "qemu"
    flags = target_flags(TARGET, precision)
    sources = [HERE / "startup.c", HERE / "main.c", write_c(recording, out / "recording.c")]
    objects = compile_objects(sources, out / "obj", [HERE, law_dir(TARGET, precision), CSRC], flags)
    elf = out / "prog.elf"
    _run([tool("gcc"), *flags, "--specs=rdimon.specs", "-nostartfiles", f"-T{LINKER_SCRIPT}", "-Wl,--gc-sections",
          "-o", str(elf), *map(str, objects), str(lib), "-lm"])
    return elf


def qemu_command(elf: Path) -> list[str]:
    """QEMU invocation: the AN386 board, semihosting on stdio, one instruction per virtual ns."""
    if shutil.which(QEMU) is None:
        raise BuildError(f"{QEMU} not found: install qemu-system-arm")
    return [QEMU, "-M", "mps2-an386", "-nographic", "-semihosting-config", "enable=on,target=native",
            "-icount", "shift=0", "-kernel", str(elf)]


@dataclass
class TargetRun:
    """Outputs of one replay on the target.

    Attributes
    ----------
    tau, r : ndarray, (steps, 2)
        Torque and residual, N m.
    f : ndarray, (steps,)
        Force norm of the output struct, N m.
    mode, status, link : ndarray of int, (steps,)
        Supervisor mode, step status, detected link.
    ticks : ndarray of int, (steps,)
        SysTick ticks inside each ``sensorless_step``.
    instructions_per_tick : float
        From the calibration loop (40 at the board's 25 MHz with ``-icount shift=0``).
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
    if done != len(rows) or not in_order or None in (calib, stack, sizes):
        raise BuildError(f"target output incomplete ({len(rows)} rows, done={done}):\n{stdout[-2000:]}")
    ints = np.array([[int(v) for v in row[1:4]] + [int(row[9])] for row in rows])
    reals = np.array([[_real(v) for v in row[4:9]] for row in rows])
    return TargetRun(reals[:, 0:2], reals[:, 2:4], reals[:, 4], ints[:, 1], ints[:, 0], ints[:, 2], ints[:, 3],
                     calib, stack, sizes)


def run(elf: Path, timeout: float = 300.0) -> TargetRun:
    """Run ``elf`` under QEMU and decode its output; :class:`BuildError` if it fails or times out."""
    cmd = qemu_command(elf)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise BuildError(f"{' '.join(cmd)} did not finish in {timeout} s") from None
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(cmd)} exited {proc.returncode}\n{proc.stdout[-2000:]}{proc.stderr}")
    return parse(proc.stdout)
