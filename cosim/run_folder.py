"""An output folder owned by one process and holding one run (or one campaign) only.

Two rules keep results from being mixed. A folder is locked while a command writes into
it (``fcntl.flock`` on :data:`LOCK_NAME` inside it, released by the kernel when the process
ends, even by SIGKILL), so a second command on the same folder is refused instead of
interleaving its files with the first one's. And a command that starts a new run refuses
a folder that already holds files, unless asked to replace them: the folder's old
content is then moved aside (summary and report first) and deleted, so the folder never
shows old figures beside a new summary.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

__all__ = ["LOCK_NAME", "FolderBusyError", "FolderNotEmptyError", "clear", "contents", "locked", "require_empty"]

#: The lock file inside a locked folder; it is not a result and does not make a folder "used".
LOCK_NAME = ".cosim.lock"


class FolderBusyError(OSError):
    """Another process is writing into the folder."""


class FolderNotEmptyError(OSError):
    """The folder holds files of another run or campaign."""


def contents(folder: Path) -> list[str]:
    """Names in ``folder`` other than the lock file (empty if it does not exist)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir() if p.name != LOCK_NAME)


def require_empty(folder: Path, holds: str, advice: str) -> None:
    """Raise :class:`FolderNotEmptyError` (``folder holds <holds> (names): <advice>``) unless it is empty."""
    used = contents(folder)
    if used:
        names = ", ".join(used[:4]) + (", ..." if len(used) > 4 else "")
        raise FolderNotEmptyError(f"output folder {folder} holds {holds} ({names}): {advice}")


@contextlib.contextmanager
def locked(folder: Path, what: str = "output folder") -> Iterator[Path]:
    """Create ``folder`` if needed and hold its lock for the ``with`` block.

    Raises
    ------
    FolderBusyError
        Another process holds the lock (its pid is in the message when known).
    OSError
        The folder or its lock file cannot be created.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise FolderBusyError(f"{what} {folder} is in use by another cosim process (pid {pid}): "
                                  "wait for it or choose another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield folder
    finally:
        os.close(fd)  # releases the lock


def clear(folder: Path) -> None:
    """Remove everything in ``folder`` but the lock.

    Each entry is renamed into a hidden folder (nothing is copied), the summary and report
    first, and that folder is then deleted: a clear that is interrupted leaves no summary
    or report beside files of the old run.
    """
    folder = Path(folder)
    names = contents(folder)
    if not names:
        return
    aside = folder / f".replaced-{os.getpid()}"
    aside.mkdir()
    first = [n for n in ("summary.json", "report.md", "campaign.md", "campaign.json") if n in names]
    for name in first + [n for n in names if n not in first]:
        os.replace(folder / name, aside / name)  # renames within one folder: nothing is copied
    shutil.rmtree(aside, ignore_errors=True)
