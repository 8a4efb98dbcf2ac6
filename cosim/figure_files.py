"""Matplotlib figures written as PNG files: one ``savefig`` and one PNG setting for every figure of a run
and of a campaign.

PIL encodes a run's figure in ~40 ms at its default zlib level 6 and in ~20 ms at level 1, the file
~5 % larger (measured on ``fig3_residuals.png``), so :data:`PNG_COMPRESS_LEVEL` is 1. Drawing the
figures side by side in processes forked from the run's (the data read copy-on-write) was measured
and not kept: on this project's 2-core VM the forked drawers took 2-2.5x a figure's serial time for
their first figures, and nine figures took as long forked as serially (1.1 s both) or longer.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

__all__ = ["PNG_COMPRESS_LEVEL", "save_png", "write_pngs"]

#: zlib level of the PNG files.
PNG_COMPRESS_LEVEL = 1


def save_png(fig, path: Path, dpi: int) -> Path:
    """Save ``fig`` as the PNG ``path`` at ``dpi`` and close it; return ``path``."""
    import matplotlib.pyplot as plt

    try:
        fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    finally:
        plt.close(fig)
    return Path(path)


def write_pngs(figures: dict[Path, Callable], dpi: int) -> list[Path]:
    """Draw every figure of ``figures`` (PNG path -> function returning a matplotlib Figure) into its file at
    ``dpi`` dots per inch; return the paths in the order of ``figures``."""
    return [save_png(make(), Path(path), dpi) for path, make in figures.items()]
