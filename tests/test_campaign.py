"""Detection campaigns through a real 2-worker Dask LocalCluster: rows, resume, failures, ROC, false alarms."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from cosim.campaign import dask_client, expand, load_campaign, parse_campaign, run_campaign
from cosim.campaign.analysis import analyze, thresholds
from cosim.campaign.cli import write_report
from cosim.campaign.plots import write_plots
from cosim.campaign.report import campaign_markdown
from cosim.campaign.table import SUMMARIES, TABLE, TableError, read_rows
from cosim.campaign.worker import CONTACT_WINDOW, run_one
from cosim.cli import main
from cosim.scenario import ScenarioError

pytestmark = pytest.mark.cosim

#: 4 cases x 2 mismatch levels x 3 repeats = 24 runs of 1 s; the `diverge` case's obstacle is so
#: stiff that the plant's RK4 blows up at contact (an injected failure, 6 runs).
CAMPAIGN = """
name = "small"
base = "paper"
stop_time = 1.0
seed = 11
repeats = 3

[set]
"controller.switch.enabled" = false

[grid]
mismatch = [0, 10]

[random]
"plant.torque_noise" = { choice = [0.0, 0.005] }

[cases.link1]
obstacles = [{ center = [0.085, -0.05], radius = 0.03, stiffness = { uniform = [150.0, 250.0] } }]

[cases.link2]
obstacles = [{ center = { uniform = [[0.39, -0.01], [0.41, 0.01]] }, radius = 0.2, stiffness = 50.0 }]

[cases.none]

[cases.diverge]
obstacles = [{ center = [0.4, 0.0], radius = 0.2, stiffness = 1e9 }]
"""
SIZE, FAILING = 24, 6


def _write(tmp_path: Path, text: str, name: str = "small.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    return load_campaign(_write(tmp_path_factory.mktemp("campaign"), CAMPAIGN))


@pytest.fixture(scope="module")
def finished(campaign, client, tmp_path_factory):
    out = tmp_path_factory.mktemp("small-campaign")
    run = run_campaign(expand(campaign), out, client)
    return out, run


def test_cluster_has_two_workers(finished):
    assert finished[1].workers == 2


def test_a_row_and_a_summary_for_every_run(campaign, finished):
    out, run = finished
    assert campaign.size == SIZE == run.new == len(run.rows)
    rows = read_rows(out / TABLE)
    assert [r["run_id"] for r in rows] and sorted(r["run_id"] for r in rows) == sorted(r["run_id"] for r in run.rows)
    summaries = [json.loads(line) for line in (out / SUMMARIES).read_text().splitlines()]
    ok = {r["run_id"] for r in rows if r["status"] == "ok"}
    assert {s["run_id"] for s in summaries} == ok and len(ok) == SIZE - FAILING
    assert all(s["summary"]["simulated_time_s"] == pytest.approx(1.0) for s in summaries)


def test_injected_failing_runs_are_recorded_not_fatal(finished):
    failed = [r for r in finished[1].rows if r["status"] == "failed"]
    assert len(failed) == FAILING and {r["case"] for r in failed} == {"diverge"}
    for r in failed:  # at contact: the controller refuses the flung arm's reading (a jump beyond
        # v_max * Ts) or the plant's state stops being finite; seen between 0.69 and 0.80 s
        assert r["error"].startswith("SimulationError: t = 0.")
        assert 0.6 < float(r["error"].split()[3]) < 1.0 and ("not finite" in r["error"] or "ERR_INPUT" in r["error"])
    assert all(r["t_detect"] is None and r["r_peak_free"] is None for r in failed)


def test_resume_skips_finished_runs_and_repairs_a_torn_row(campaign, finished, client, tmp_path):
    out, first = finished
    lines = (out / TABLE).read_text().splitlines()
    kept = lines[: 1 + SIZE - 5]  # header and all but the last 5 runs, then half a row
    (tmp_path / TABLE).write_text("\n".join(kept) + "\n" + lines[-1][:20])
    (tmp_path / SUMMARIES).write_text((out / SUMMARIES).read_text())
    again = run_campaign(expand(campaign), tmp_path, client, resume=True)
    assert again.new == 5
    assert len(read_rows(tmp_path / TABLE)) == SIZE
    by_id = {r["run_id"]: r for r in first.rows}
    for r in again.rows:  # deterministic runs: the re-run ones equal the first campaign's
        assert r["status"] == by_id[r["run_id"]]["status"]
        assert r["r_peak_free"] == by_id[r["run_id"]]["r_peak_free"]
    assert run_campaign(expand(campaign), tmp_path, client, resume=True).new == 0


def test_an_existing_table_needs_resume(campaign, finished, client):
    with pytest.raises(TableError, match="pass --resume"):
        run_campaign(expand(campaign), finished[0], client)


def _stats(campaign, rows):
    return analyze(rows, thresholds(campaign.thresholds), 0.02, "mismatch", ["mismatch"], CONTACT_WINDOW)


def test_roc_is_monotone_and_agrees_with_the_runs(campaign, finished):
    s = _stats(campaign, finished[1].rows)
    roc = s["roc"]
    th, dr, fa = (np.asarray(roc[k]) for k in ("threshold", "detection_rate", "false_alarm_rate"))
    assert np.all(np.diff(th) > 0) and np.all(np.diff(dr) <= 0) and np.all(np.diff(fa) <= 0)
    assert dr[0] == fa[0] == 1.0 and dr[-1] == 0.0 and fa[-1] == 0.0  # 2 mN m and 0.5 N m
    assert roc["contact_runs"] == 12 and roc["free_runs"] == 6
    k = int(np.flatnonzero(th == 0.02)[0])  # offline sweep at θ = 0.02 = what the runs did at 0.02
    assert fa[k] == s["operating_point"]["false_alarm_rate"] == 0.5
    assert dr[k] == 1.0


def test_no_false_alarm_without_contact_at_the_papers_threshold(finished):
    free = [r for r in finished[1].rows if r["status"] == "ok" and not r["true_link"]]
    exact = [r for r in free if r["mismatch"] == 0]
    assert len(exact) == 3
    for r in exact:  # the observer estimate, paper encoders: the noise floor stays below 0.02 N m
        assert r["t_detect"] is None and r["false_alarms"] == 0 and 0.005 < r["r_peak_free"] < 0.02
    for r in (r for r in free if r["mismatch"] == 10):  # 10 % heavier model: gravity error > 0.02 N m
        assert r["t_detect"] is not None and r["r_peak_free"] > 0.03


def test_contacts_detected_within_tens_of_ms_and_isolated(finished):
    hits = [r for r in finished[1].rows if r["status"] == "ok" and r["true_link"] and r["mismatch"] == 0]
    assert sorted(r["true_link"] for r in hits) == [1, 1, 1, 2, 2, 2]
    for r in hits:
        assert 0.0 < r["detection_delay"] < 0.05 and r["isolated_link"] == r["true_link"]
        assert r["r_peak_contact"] > 0.05
        # with the exact model the residual reproduces the contact torque (Sect. II, large K): in the same window its
        # peak is within a fifth of the true torque's (contact_peak, in units of theta_0 = 0.02 N m; measured up to
        # 8 % above it)
        assert r["contact_peak"] > 1
        assert r["r_peak_contact"] == pytest.approx(0.02 * r["contact_peak"], rel=0.2)


def test_report_files(campaign, finished):
    out, run = finished
    stats = write_report(campaign, run, out)
    assert stats["isolation_accuracy"] == 1.0 and stats["confusion"][1][1] == 3 and stats["confusion"][2][2] == 3
    md = (out / "campaign.md").read_text()
    assert "**False-alarm rate** 50.0 %: 3 of 6 runs" in md and "## Failed runs" in md
    for png in ("roc", "delays", "isolation", "by-mismatch", "by-plant-torque_noise", "cross"):
        assert (out / f"{png}.png").stat().st_size > 10_000


def test_sampling_is_deterministic_and_stable_under_added_grid_values(tmp_path, campaign):
    ids = [s.run_id for s in expand(campaign)]
    assert ids == [s.run_id for s in expand(load_campaign(_write(tmp_path, CAMPAIGN)))]
    wider = load_campaign(_write(tmp_path, CAMPAIGN.replace("mismatch = [0, 10]", "mismatch = [-10, 0, 10]")))
    assert set(ids) < {s.run_id for s in expand(wider)} and wider.size == 36
    scales = {s.params["mismatch"]: s.scenario["controller"]["mass_scale"] for s in expand(wider)}
    assert scales == {-10: pytest.approx(0.9), 0: 1.0, 10: pytest.approx(1.1)}


@pytest.mark.parametrize(("edit", "message"), [
    (("seed = 11", "seed = 11\nsed = 1"), "sed is not a known key (known: analysis, base, cases,"),
    (("mismatch = [0, 10]", "mismatch = 5"), "grid.mismatch must be a non-empty list"),
    (('"plant.torque_noise"', '"plant.torque_nois"'),
     "random.plant.torque_nois is not a scenario key (known under plant:"),
    (("choice = [0.0, 0.005]", "normal = [0.0, 0.005]"), "random.plant.torque_noise is not a distribution"),
    (("uniform = [150.0, 250.0]", "uniform = [250.0, 150.0]"), "needs lo <= hi"),
    (('base = "paper"', 'base = "nosuch"'), "base 'nosuch' is neither a scenario file nor a bundled"),
    (("stiffness = 50.0", "stiffness = -50.0"), "plant.obstacles[0].stiffness is invalid"),
    (("repeats = 3", "repeats = 3\n[analysis]\ngroup = 'K'"), "analysis.group 'K' is not a [grid] or [random] key"),
])
def test_malformed_campaign_file_names_key_and_file(tmp_path, edit, message):
    path = _write(tmp_path, CAMPAIGN.replace(*edit))
    with pytest.raises(ScenarioError) as err:
        expand(load_campaign(path))
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value)


def test_cli_reports_a_malformed_campaign_in_one_line(tmp_path, capsys):
    path = _write(tmp_path, CAMPAIGN.replace("seed = 11", "seed = -1"))
    assert main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{path}: seed is invalid" in err
    assert main(["campaign", str(tmp_path / "missing.toml")]) == 2


def test_a_campaign_always_has_runs_without_contact():
    c = parse_campaign({"name": "only", "base": "paper", "repeats": 1})
    assert list(c.cases) == ["base", "none"] and c.cases["none"] == [] and c.cases["base"][0]["radius"] == 0.2


def crash_on_link1(spec: dict) -> dict:
    """A task that kills its worker process for link-1 runs (a segfaulting FMU, say)."""
    if spec["scenario"]["name"].endswith("-link1"):
        os._exit(1)
    return run_one(spec)


@pytest.mark.slow
def test_a_worker_crash_is_retried_once_then_recorded(tmp_path, client):
    one = load_campaign(_write(tmp_path, CAMPAIGN.replace("repeats = 3", "repeats = 1")
                               .replace("mismatch = [0, 10]", "mismatch = [0]")))
    run = run_campaign(expand(one), tmp_path / "out", client, runner=crash_on_link1)
    status = {r["case"]: r["status"] for r in run.rows}
    assert status == {"link1": "failed", "link2": "ok", "none": "ok", "diverge": "failed"}
    crashed = next(r for r in run.rows if r["case"] == "link1")
    assert crashed["error"].startswith("KilledWorker") and "died" in crashed["error"]


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_campaign_against_a_separate_scheduler(tmp_path):
    """`--scheduler ADDRESS`: the same campaign on a scheduler and workers in other processes
    (loopback here; another machine's address works the same), with the local cluster's results."""
    import subprocess
    import sys
    import time

    dask = str(Path(sys.executable).with_name("dask"))
    address = f"tcp://127.0.0.1:{_free_port()}"
    host, port = address[6:].split(":")
    procs = [subprocess.Popen([dask, "scheduler", "--host", host, "--port", port, "--dashboard-address", ":0"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(2.0)
        procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", "2", "--nthreads", "1",
                                       "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        path = _write(tmp_path, CAMPAIGN.replace("repeats = 3", "repeats = 1").replace(
            "[cases.diverge]\nobstacles = [{ center = [0.4, 0.0], radius = 0.2, stiffness = 1e9 }]\n", ""))
        assert main(["campaign", str(path), "--scheduler", address, "--out", str(tmp_path / "remote")]) == 0
        assert main(["campaign", str(path), "--workers", "2", "--out", str(tmp_path / "local")]) == 0
    finally:
        for p in reversed(procs):
            p.terminate()
            p.wait(timeout=30)
    remote = json.loads((tmp_path / "remote" / "campaign.json").read_text())
    local = json.loads((tmp_path / "local" / "campaign.json").read_text())
    assert len(read_rows(tmp_path / "remote" / TABLE)) == 6
    assert remote["operating_point"] == local["operating_point"] and remote["confusion"] == local["confusion"]


def _row(i: int, struck: int, isolated: int, delay: float | None) -> dict:
    """A finished run of a synthetic campaign: ``struck`` 0 is a run without contact."""
    t_contact = 0.5 if struck else None
    return {"run_id": f"r{i}", "case": f"link{struck}", "status": "ok", "error": "", "true_link": struck,
            "t_first_contact": t_contact, "isolated_link": isolated, "false_alarms": 0,
            "t_detect": None if delay is None else 0.5 + delay, "detection_delay": delay,
            "r_peak_free": 0.01, "r_peak_contact": 0.05 if struck else None, "contact_peak": 3.0 if struck else None,
            "wall_time_s": 0.1}


def test_statistics_report_and_plots_cover_every_link_of_a_three_joint_arm(tmp_path):
    rows = [_row(0, 0, 0, None), _row(1, 1, 1, 0.02), _row(2, 2, 2, 0.03), _row(3, 3, 3, 0.04),
            _row(4, 3, 2, 0.05)]
    stats = analyze(rows, np.geomspace(0.005, 0.1, 5), 0.02, None, [], CONTACT_WINDOW, n_links=3)
    assert stats["links"] == [0, 1, 2, 3]
    assert stats["confusion"] == [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]
    assert stats["delays"] == {"1": [0.02], "2": [0.03], "3": [0.04, 0.05]}
    assert stats["placement"]["link3"] == {"0": 0, "1": 0, "2": 0, "3": 2}
    figures = write_plots(stats, tmp_path)
    assert figures["isolation"].stat().st_size > 0 and figures["delays"].stat().st_size > 0
    text = campaign_markdown("three", "", stats, {"new": 5, "wall_time_s": 1.0, "workers": 1, "throughput": 5.0,
                                                  "stop_time": 1.0}, figures)
    assert "| **link 3** | 0 | 0 | 1 | 1 |" in text
    assert "link 3: median 45 ms" in text
    # without the joint count, the links the runs reached; a robot's unreached links still get a row
    assert analyze(rows[:3], np.geomspace(0.005, 0.1, 5), 0.02, None, [], CONTACT_WINDOW)["links"] == [0, 1, 2]
    assert analyze(rows[:3], np.geomspace(0.005, 0.1, 5), 0.02, None, [], CONTACT_WINDOW, n_links=3)["links"] == [
        0, 1, 2, 3]
