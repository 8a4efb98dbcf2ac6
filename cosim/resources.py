"""What a run needs in memory and on disk, checked before it starts.

The master holds every row of a run in memory (the columns, their raw per-step copies, then
the summary's and figures' work arrays) and the log grows by a fixed amount per row, so both
needs are linear in ``stop_time / sample_time``. The per-row figures are measured on the
paper run (peak resident memory and ``run.mcap`` size at 4 s and 40 s of simulated time,
``/usr/bin/time -v cosim run paper``); a run that would not fit is refused with the numbers
instead of failing with ``MemoryError`` after its log was opened.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

__all__ = ["DISK_PER_ROW", "MEMORY_PER_ROW", "MEMORY_SHARE", "Needs", "available_memory", "free_disk", "needs", "size"]

#: Peak memory per control step of a run, bytes: (160 MB - 121 MB) / (40001 - 4001) rows, rounded up.
MEMORY_PER_ROW = 1200
#: ``run.mcap`` bytes per control step: 10.26 MB / 40001 rows of the paper run, rounded up.
DISK_PER_ROW = 260
#: Share of the available memory a run (or a campaign's concurrent runs) may plan to use.
MEMORY_SHARE = 0.8


@dataclass(frozen=True)
class Needs:
    """Resources of one run of ``rows`` control steps.

    Attributes
    ----------
    rows : int
        Control steps (``stop_time / sample_time + 1``).
    memory : int
        Peak memory, bytes.
    disk : int
        Size of ``run.mcap``, bytes.
    """

    rows: int
    memory: int
    disk: int


def needs(stop_time: float, sample_time: float) -> Needs:
    """Memory and disk a run of ``stop_time`` s at ``sample_time`` s needs."""
    rows = round(stop_time / sample_time) + 1
    return Needs(rows, rows * MEMORY_PER_ROW, rows * DISK_PER_ROW)


def available_memory() -> int:
    """Memory the system can give a new process without swapping, bytes (``MemAvailable``)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def free_disk(folder: Path) -> int:
    """Free bytes on the file system that holds ``folder`` (or its nearest existing parent)."""
    folder = Path(folder).absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return shutil.disk_usage(folder).free


def size(n: float) -> str:
    """Bytes in binary units, e.g. ``7.3 TiB``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} PiB"
