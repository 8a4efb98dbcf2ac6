"""A long time series reduced to what a figure's pixels can show: per column, its first, lowest,
highest and last sample (and the first gap), in time order.

A 200 s run has 200,000 samples per line, a figure 770 pixel columns: drawing every sample cost
matplotlib seconds per figure (and its "best" legend placement scans every point). Keeping in each
of :data:`BINS` equal slices the extreme samples and the slice's ends draws the same line at
pixel resolution (the classic min/max "M4" reduction): every peak, the envelope of fast ripple and
each gap (NaN: no contact) stay; only points hidden behind others go.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BINS", "envelope"]

#: Slices per line: over twice the pixel columns of the widest figure (7 in at 110 dpi = 770). The slices
#: do not line up with the columns, so a column's edge cuts a slice: with 1000 the reduced line fell up to
#: 3 pixels short of a column's extreme on steep flanks (6 % of the columns), with 2000 at most 1 pixel
#: (tests/test_decimate.py).
BINS = 2000


def envelope(t: np.ndarray, y: np.ndarray, bins: int = BINS) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` reduced to at most 5 samples per slice of ``bins`` equal slices (unchanged if short).

    Parameters
    ----------
    t, y : (rows,) arrays
        Sample times (s, increasing) and values; ``y`` may hold NaN (a gap in the line).
    """
    n = len(y)
    if n <= 5 * bins:
        return t, y
    size = -(-n // bins)
    pad = size * bins - n
    yp = np.concatenate([np.asarray(y, dtype=float), np.full(pad, np.nan)]).reshape(bins, size)
    finite = np.isfinite(yp)
    lo = np.where(finite, yp, np.inf).argmin(axis=1)
    hi = np.where(finite, yp, -np.inf).argmax(axis=1)
    gap = np.where(finite.all(axis=1), 0, (~finite).argmax(axis=1))
    last = np.full(bins, size - 1)
    last[-1] = size - 1 - pad
    picks = np.sort(np.stack([np.zeros(bins, dtype=int), lo, hi, gap, last], axis=1), axis=1)
    index = (picks + size * np.arange(bins)[:, None]).ravel()
    index = np.unique(index[index < n])
    return t[index], y[index]
