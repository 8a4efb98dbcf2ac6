"""The chunks' message indexes written in C (cosim/c/mcap_index.c) are the records of the numpy path, which
lays them out as mcap.Writer does (tests/test_mcap_log.py compares whole files with mcap.Writer's)."""

from __future__ import annotations

import numpy as np
import pytest

from cosim import mcap_log


@pytest.mark.parametrize("seed", range(5))
def test_c_message_indexes_are_the_numpy_ones(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 3000))
    channels = rng.choice(np.array([3, 1, 9, 2, 5], dtype=np.uint16)[:seed + 1], n)
    times = np.sort(rng.integers(0, 10**12, n)).astype(np.int64)
    offsets = np.cumsum(rng.integers(31, 200, n)).astype(np.int64)
    pending = [(channels[:n // 2], times[:n // 2], offsets[:n // 2]), (channels[n // 2:], times[n // 2:],
                                                                       offsets[n // 2:])]
    got = mcap_log._message_indexes_c(*(np.concatenate(c) for c in zip(*pending, strict=True)), 12345)
    assert got is not None
    monkeypatch.setattr(mcap_log, "_message_indexes_c", lambda *args: None)
    found, records = mcap_log._message_indexes(pending, 12345)
    assert got == (found, records) and list(found) == list(dict.fromkeys(channels.tolist()))
