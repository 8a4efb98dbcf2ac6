"""Campaign runs in batches (several runs per Dask task): every run still gets its own row, its own
error and its own retry; a run that kills its worker fails alone; each worker process opens the
plant FMU and loads the controller library once for all the runs it executes."""

from __future__ import annotations

import os

import pytest

from codegen.binding import _LIBS
from cosim.campaign import dask_client, expand, load_campaign, run_campaign
from cosim.campaign import worker as campaign_worker
from cosim.campaign.driver import BATCH, batch_size, run_batch
from cosim.campaign.table import TABLE, read_rows
from cosim.master import SimulationError

pytestmark = pytest.mark.cosim

#: 3 cases x 4 repeats = 12 runs of 0.3 s: batches of 2 on 2 workers.
CAMPAIGN = """
name = "batches"
base = "paper"
stop_time = 0.3
seed = 5
repeats = 4

[random]
"plant.torque_noise" = { choice = [0.0, 0.005] }

[cases.link2]
obstacles = [{ center = [0.4, 0.0], radius = 0.2, stiffness = 50.0 }]

[cases.none]

[cases.far]
obstacles = [{ center = [0.9, 0.9], radius = 0.1, stiffness = 50.0 }]
"""


@pytest.fixture(scope="module")
def specs(tmp_path_factory):
    path = tmp_path_factory.mktemp("batches") / "batches.toml"
    path.write_text(CAMPAIGN)
    return expand(load_campaign(path))


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


def test_batch_size_keeps_four_tasks_per_worker_and_at_most_batch_runs():
    assert batch_size(1008, 2) == BATCH == 16
    assert batch_size(12, 2) == 2 and batch_size(8, 2) == 1 and batch_size(1, 4) == 1 and batch_size(0, 2) == 1


class _Flaky:
    """Fails the first call for each run id in ``once``, every call for those in ``always``."""

    def __init__(self, once=(), always=()):
        self.once, self.always, self.calls = set(once), set(always), []

    def __call__(self, spec):
        self.calls.append(spec["run_id"])
        if spec["run_id"] in self.always or spec["run_id"] in self.once:
            self.once.discard(spec["run_id"])
            raise SimulationError(f"{spec['run_id']} diverged", 0.1, 100)
        return {"id": spec["run_id"]}


def test_run_batch_retries_each_run_once_and_keeps_order_and_ids():
    runner = _Flaky(once={"b"}, always={"c"})
    out = run_batch(runner, [{"run_id": k} for k in "abcd"])
    assert [r[0] for r in out] == list("abcd")
    assert out[0] == ("a", {"id": "a"}, None) and out[1] == ("b", {"id": "b"}, None)  # b: its retry worked
    assert out[2] == ("c", None, "SimulationError: t = 0.1000 s: c diverged")
    assert out[3] == ("d", {"id": "d"}, None)
    assert runner.calls == ["a", "b", "b", "c", "c", "d"]  # each failing run twice, the others once


def probe(spec: dict) -> dict:
    """The run, and which process, plant instance and controller library ran it."""
    result = campaign_worker.run_one(spec)
    plants = [id(p) for p in campaign_worker._PLANTS.values()]
    return {**result, "pid": os.getpid(), "plants": plants, "libraries": sorted(map(id, _LIBS.values()))}


def test_each_worker_process_opens_the_plant_and_loads_the_library_once(client, specs):
    size = batch_size(len(specs), 2)
    futures = [client.submit(run_batch, probe, [{"run_id": s.run_id, "scenario": s.scenario}
                                                for s in specs[i:i + size]], pure=False)
               for i in range(0, len(specs), size)]
    results = [r for batch in client.gather(futures) for r in batch]
    assert [r[0] for r in results] == [s.run_id for s in specs] and all(r[2] is None for r in results)
    by_pid: dict[int, set] = {}
    for _, result, _ in results:
        # a forked worker also holds what its parent had loaded before the fork: what counts is that no run adds one
        assert len(result["plants"]) == 1 and len(result["libraries"]) >= 1
        by_pid.setdefault(result["pid"], set()).add((result["plants"][0], *result["libraries"]))
    assert all(len(instances) == 1 for instances in by_pid.values()), by_pid  # the same plant, libraries per process
    assert sum(r[1]["pid"] == pid for r in results for pid in by_pid) == len(specs)


def _set_crash_run(run_id: str) -> None:
    os.environ["COSIM_TEST_CRASH_RUN"] = run_id


def crash_on_one(spec: dict) -> dict:
    """Kills its worker process for one run (a segfaulting FMU, say); the others run."""
    if spec["run_id"] == os.environ.get("COSIM_TEST_CRASH_RUN"):
        os._exit(1)
    return campaign_worker.run_one(spec)


@pytest.mark.slow
def test_a_run_that_kills_its_batch_worker_fails_alone(client, specs, tmp_path):
    victim = specs[5].run_id
    client.run(_set_crash_run, victim)  # the workers running now...
    _set_crash_run(victim)  # ...and those their nannies (in this process) start after a crash
    try:
        run = run_campaign(specs, tmp_path, client, runner=crash_on_one)
    finally:
        os.environ.pop("COSIM_TEST_CRASH_RUN")
    assert [r["run_id"] for r in run.rows] == [s.run_id for s in specs]
    failed = [r for r in run.rows if r["status"] == "failed"]
    assert [r["run_id"] for r in failed] == [victim]
    assert failed[0]["error"].startswith("KilledWorker") and "died" in failed[0]["error"]
    table = read_rows(tmp_path / TABLE)
    assert sorted(r["run_id"] for r in table) == sorted(s.run_id for s in specs)
    assert {r["run_id"]: r["status"] for r in table} == {r["run_id"]: r["status"] for r in run.rows}
