"""The run log as the official MCAP tools and Foxglove read it: message order, schemas, metadata.

The checks use the ``mcap`` library's own readers (CRCs validated) and, when the official
``mcap`` CLI is on the PATH (``.ci/run`` tries to install it), ``mcap doctor``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from cosim.cli import main

pytestmark = pytest.mark.cosim
STOP = 3.0  # s: past the collision (0.8 s) and the switch to hybrid control


def mcap_cli() -> str | None:
    """The official ``mcap`` CLI, if installed (on the PATH or where ``go install`` puts it)."""
    found = shutil.which("mcap")
    if found:
        return found
    go_bin = Path.home() / "go" / "bin" / "mcap"
    return str(go_bin) if go_bin.is_file() else None


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("short")
    assert main(["run", "paper", "--stop-time", str(STOP), "--out", str(out)]) == 0
    return out / "run.mcap"


def file_order(path: Path) -> list[tuple[str, int]]:
    """(topic, log time) of every message in file order, CRCs checked."""
    with path.open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        return [(c.topic, m.log_time) for _, c, m in reader.iter_messages(log_time_order=False)]


def test_messages_in_log_time_order_across_channels(short_run):
    order = file_order(short_run)
    times = np.array([t for _, t in order])
    assert len({topic for topic, _ in order}) >= 5
    backwards = int(np.count_nonzero(np.diff(times.astype(np.int64)) < 0))
    assert backwards == 0, f"log time goes backwards {backwards} times in file order"
    assert times[-1] == round(STOP * 1e9)


@pytest.mark.skipif(mcap_cli() is None, reason="the official mcap CLI is not installed")
def test_mcap_doctor_strict_order(short_run):
    done = subprocess.run([mcap_cli(), "doctor", "--strict-message-order", str(short_run)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "less than the latest log time" not in done.stdout + done.stderr
