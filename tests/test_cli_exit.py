"""The console script's quick exit (cosim.cli.entry): the process leaves without the interpreter's teardown,
with the command's exit code and every line it printed, on success and on bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

ENTRY = [sys.executable, "-c", "from cosim.cli import entry; entry()"]


@pytest.mark.cosim
def test_a_run_through_the_entry_prints_everything_and_leaves_its_files(tmp_path):
    proc = subprocess.run([*ENTRY, "run", "paper", "--stop-time", "1", "--out", str(tmp_path / "r")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.rstrip().endswith("real time") and "wrote" in proc.stdout  # the last lines reached the pipe
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["simulated_time_s"] == pytest.approx(1.0)
    assert len(list((tmp_path / "r" / "figures").glob("*.png"))) == 9


def test_bad_input_through_the_entry_exits_2_with_its_message(tmp_path):
    proc = subprocess.run([*ENTRY, "run", str(tmp_path / "none.toml"), "--out", str(tmp_path / "r")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.startswith("cosim: error:") and "none.toml" in proc.stderr
