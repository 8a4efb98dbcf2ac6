"""The microcontroller targets of ``make codegen TARGET=…``, one description each.

A target is everything that differs between boards: the cross compiler and its code-generation
flags, how wide its FPU is (which decides whether ``double`` is hardware or libgcc soft-float),
the Debian packages that provide compiler, C library and emulator, and how the bare-metal replay
program is linked, started and run under QEMU (machine, linker script, startup and counter
port). The cross build (:mod:`codegen.cross`) and the replay program (:mod:`codegen.embedded.target`)
read only this table, so a new board is one more entry here plus, for a new architecture, a
port file (``codegen/embedded/port_<arch>.c``) and a linker script.
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

__all__ = ["EMBEDDED", "TARGETS", "Target", "debian_packages"]

#: Folder of the replay program's C sources and linker scripts.
EMBEDDED = Path(__file__).resolve().parent / "embedded"


@dataclass(frozen=True)
class Target:
    """One board: compiler, flags, emulator, linker script, startup.

    Attributes
    ----------
    name : str
        ``TARGET=`` value and build folder prefix (``build/<name>-<precision>``).
    summary : str
        Core, FPU and board in a few words, for reports.
    arch : str
        ``arm`` or ``riscv``: selects ``port_<arch>.c`` (counter, stack pointer, calibration loop)
        and the names of libgcc's soft-float helpers.
    tool_prefix : str
        Prefix of the cross binutils and compiler (``arm-none-eabi-``).
    cflags : tuple of str
        Code generation flags for every object (CPU, FPU, ABI, C library headers).
    fpu : str
        Widest floating type the FPU computes, ``single`` or ``double``; the other is soft-float.
    packages : tuple of str
        Debian packages of the compiler, the C library and the emulator, in that order.
    libc_probe : str
        A file ``gcc -print-file-name`` finds only with the C library installed.
    link : tuple of str
        Flags linking the replay program: C library, semihosting, startup files.
    linker_script : str
        The board's memory map, a file in ``codegen/embedded``.
    startup : tuple of str
        Our own startup sources in ``codegen/embedded`` (empty when the C library's ``crt0`` starts).
    qemu : tuple of str
        Emulator and machine options; the runner adds semihosting, ``-icount`` and the ELF.
    counter : str
        What the replay program's step counter counts, for reports.
    instructions_per_tick : float
        Instructions per counter tick under ``-icount shift=0`` (one instruction per virtual ns).
    """

    name: str
    summary: str
    arch: str
    tool_prefix: str
    cflags: tuple[str, ...]
    fpu: str
    packages: tuple[str, str, str]
    libc_probe: str
    link: tuple[str, ...]
    linker_script: str
    startup: tuple[str, ...]
    qemu: tuple[str, ...]
    counter: str
    instructions_per_tick: float

    def tool(self, name: str) -> str | None:
        """Path of ``<tool_prefix><name>`` (``gcc``, ``ar``, ``size``, ``nm``) or ``None``."""
        return shutil.which(self.tool_prefix + name)

    def missing_packages(self) -> list[str]:
        """Debian packages still to install for building and running this target."""
        compiler, libc, emulator = self.packages
        gcc = self.tool("gcc")
        missing = [] if gcc else [compiler]
        if gcc is None or not _finds(gcc, [*self.cflags, f"-print-file-name={self.libc_probe}"]):
            missing.append(libc)
        if shutil.which(self.qemu[0]) is None:
            missing.append(emulator)
        return missing


def _finds(gcc: str, args: list[str]) -> bool:
    """gcc prints the bare name when it finds no such file."""
    proc = subprocess.run([gcc, *args], capture_output=True, text=True)
    return proc.returncode == 0 and Path(proc.stdout.strip()).is_absolute()


_ARM = {"arch": "arm", "tool_prefix": "arm-none-eabi-", "libc_probe": "librdimon.a",
        "link": ("--specs=rdimon.specs", "-nostartfiles"), "linker_script": "mps2.ld",
        "startup": ("startup_cortex_m.c",), "counter": "SysTick at the board's 25 MHz",
        "instructions_per_tick": 40.0,
        "packages": ("gcc-arm-none-eabi", "libnewlib-arm-none-eabi", "qemu-system-arm")}

#: Every target, by name.
TARGETS: dict[str, Target] = {t.name: t for t in (
    Target(name="cortex-m4f", summary="Cortex-M4F, FPv4-SP (single-precision FPU), QEMU mps2-an386",
           cflags=("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"), fpu="single",
           qemu=("qemu-system-arm", "-M", "mps2-an386"), **_ARM),
    Target(name="cortex-m7", summary="Cortex-M7, FPv5-D16 (double-precision FPU), QEMU mps2-an500",
           cflags=("-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv5-d16"), fpu="double",
           qemu=("qemu-system-arm", "-M", "mps2-an500"), **_ARM),
    Target(name="rv32imafc", summary="RV32IMAFC (single-precision F extension), QEMU virt",
           arch="riscv", tool_prefix="riscv64-unknown-elf-",
           cflags=("-march=rv32imafc", "-mabi=ilp32f", "--specs=picolibc.specs"), fpu="single",
           packages=("gcc-riscv64-unknown-elf", "picolibc-riscv64-unknown-elf", "qemu-system-misc"),
           libc_probe="picolibc.specs", link=("--oslib=semihost", "--crt0=semihost"),
           linker_script="riscv_virt.ld", startup=(),
           # d=false: a stray double-precision instruction traps instead of running.
           qemu=("qemu-system-riscv32", "-M", "virt", "-cpu", "rv32,d=false", "-bios", "none"),
           counter="minstret (instructions retired)", instructions_per_tick=1.0),
)}



def debian_packages() -> list[str]:
    """Every Debian package the targets need, each once, in table order (read by ``.ci/run``)."""
    return list(dict.fromkeys(p for t in TARGETS.values() for p in t.packages))
