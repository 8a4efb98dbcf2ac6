"""The pixel-resolution reduction of a long line (cosim.decimate.envelope): each slice keeps its extremes, and
the line drawn from what is kept covers the same pixels, column by column, as the line of every sample."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cosim.decimate import BINS, envelope
from cosim.figures import DPI, MARGINS

T = np.arange(200_001) * 1e-3  # a 200 s run at 1 kHz
RNG = np.random.default_rng(7)
Y = np.sin(0.3 * T) + 0.05 * np.sin(900 * T) + 0.01 * RNG.standard_normal(T.size)
Y[[1234, 77_777, 150_003]] = [3.0, -2.5, 2.0]  # one-sample spikes


def test_every_slice_keeps_its_lowest_and_highest_sample():
    td, yd = envelope(T, Y)
    size = -(-T.size // BINS)
    slice_of = np.searchsorted(T, td) // size
    for k in range(-(-T.size // size)):  # the slices holding samples (the last ones may be padding only)
        seg = Y[k * size:(k + 1) * size]
        kept = yd[slice_of == k]
        assert kept.min() == seg.min() and kept.max() == seg.max(), k


def _pixels(t, y) -> np.ndarray:
    """The line drawn as in a run's time-series figure (7 x 3.4 in at the run's DPI), as a boolean image."""
    fig = plt.figure(figsize=(7.0, 3.4), dpi=DPI)
    ax = fig.add_axes([MARGINS["left"], MARGINS["bottom"], MARGINS["right"] - MARGINS["left"],
                       MARGINS["top"] - MARGINS["bottom"]])
    ax.set_axis_off()
    ax.plot(t, y, color="k", lw=0.8, antialiased=False)
    ax.set_xlim(T[0], T[-1])
    ax.set_ylim(-3.2, 3.2)
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., 0] < 128
    plt.close(fig)
    return image


def test_drawn_line_covers_the_same_rows_in_every_pixel_column():
    """Per pixel column, the reduced line reaches the lowest and highest pixel of the full line, to one pixel
    (rounding; with 1000 slices it fell 3 pixels short on steep flanks)."""
    full, reduced = _pixels(T, Y), _pixels(*envelope(T, Y))
    columns = np.flatnonzero(full.any(axis=0))
    assert columns.size > 600 and np.array_equal(columns, np.flatnonzero(reduced.any(axis=0)))
    rows = np.arange(full.shape[0])[:, None]
    for image in (full, reduced):
        assert image[:, columns].any(axis=0).all()
    top = [np.where(img[:, columns], rows, full.shape[0]).min(axis=0) for img in (full, reduced)]
    bottom = [np.where(img[:, columns], rows, -1).max(axis=0) for img in (full, reduced)]
    assert (top[1] - top[0]).max() <= 1 and (bottom[0] - bottom[1]).max() <= 1  # no extreme lost
    assert (full ^ reduced).mean() < 0.001  # the same picture, but for a few edge pixels
