"""What makes ``cosim campaign`` fast, checked for what it must not change: the process leaves without the
interpreter's teardown, the figures drawn by the workers are the figures drawn here, and a worker runs
the scenario the expansion checked (the one it would have built)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from cosim.campaign import dask_client, expand, load_campaign
from cosim.campaign.driver import on_workers
from cosim.campaign.plots import write_plots
from cosim.campaign.worker import run_one

pytestmark = pytest.mark.cosim

#: 3 cases x 2 mismatch levels = 6 runs of 1 s.
CAMPAIGN = """
name = "quick"
base = "paper"
stop_time = 1.0
seed = 5
repeats = 1

[grid]
mismatch = [0, 10]

[random]
"plant.torque_noise" = { choice = [0.0, 0.005] }

[cases.link1]
obstacles = [{ center = [0.085, -0.05], radius = 0.03, stiffness = 200.0 }]

[cases.link2]
obstacles = [{ center = [0.4, 0.0], radius = 0.2, stiffness = 50.0 }]
"""


@pytest.fixture(scope="module")
def path(tmp_path_factory):
    p = tmp_path_factory.mktemp("quick") / "quick.toml"
    p.write_text(CAMPAIGN)
    return p


def test_a_campaign_through_the_entry_leaves_without_teardown_and_with_its_files(path, tmp_path):
    # an exit handler registered before the command would run in the interpreter's teardown; the Dask
    # cluster leaves daemon threads only (its offload thread, tqdm's monitor), which the quick exit ignores
    code = ("import atexit; atexit.register(lambda: print('teardown ran')); "
            "from cosim.cli import entry; entry()")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", code, "campaign", str(path), "--workers", "2", "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "teardown ran" not in proc.stdout
    lines = proc.stdout.splitlines()  # both lines reached the pipe
    assert "6 new runs" in lines[0] and lines[-1].startswith("at θ") and "isolation accuracy" in lines[-1]
    stats = json.loads((out / "campaign.json").read_text())
    assert stats["operating_point"]["contact_runs"] + stats["operating_point"]["free_runs"] == 6
    assert {p.name for p in out.glob("*.png")} >= {"roc.png", "delays.png", "isolation.png", "by-mismatch.png"}


def test_figures_drawn_by_the_workers_are_those_drawn_here_byte_for_byte(path, tmp_path):
    stats = json.loads(json.dumps(_stats(path, tmp_path)))
    here = write_plots(stats, tmp_path / "here")
    with dask_client(workers=2) as client:
        there = write_plots(stats, tmp_path / "there", on_workers(client))
    assert there.keys() == here.keys() and there["breakdown"].keys() == here["breakdown"].keys()
    pairs = [(here[k], there[k]) for k in ("roc", "delays", "isolation", "cross")] + [
        (here["breakdown"][k], there["breakdown"][k]) for k in here["breakdown"]]
    assert all(a.name == b.name and a.read_bytes() == b.read_bytes() for a, b in pairs)
    # roc, delays, isolation, cross and by-<key> of the grid's mismatch and the random choice of torque noise
    assert [a.name for a, _ in pairs] == ["roc.png", "delays.png", "isolation.png", "cross.png", "by-mismatch.png",
                                         "by-plant-torque_noise.png"]


def _stats(path, tmp_path) -> dict:
    from cosim.cli import main

    assert main(["campaign", str(path), "--workers", "1", "--out", str(tmp_path / "stats")]) == 0
    return json.loads((tmp_path / "stats" / "campaign.json").read_text())


def test_a_worker_runs_the_checked_scenario_as_it_would_have_built_it(path):
    specs = expand(load_campaign(path))
    assert all(s.checked is not None for s in specs)
    for spec in specs[:2]:
        given = run_one({"run_id": spec.run_id, "scenario": spec.scenario, "checked": spec.checked})
        built = run_one({"run_id": spec.run_id, "scenario": spec.scenario})
        for result in (given, built):  # the times the run took
            del result["wall_time_s"], result["summary"]["wall_time_s"], result["summary"]["realtime_factor"]
        assert given == built
    assert expand(load_campaign(path), validate=False)[0].checked is None


def _bad_mappings(good: dict) -> list[dict]:
    """``good`` broken in one place each: an unknown key, a wrong type, out of range, a bad enum value, a
    wrong item count, a missing key, a non-integer seed, an obstacle's negative radius, too many values or
    items."""
    import copy

    edits = [lambda m: m["plant"].update(colour=1), lambda m: m.update(stop_time="2"),
             lambda m: m["controller"].update(sample_time=-1e-3), lambda m: m["controller"].update(estimator="magic"),
             lambda m: m["controller"].update(K=[]), lambda m: m.pop("stop_time"), lambda m: m.update(seed=1.5),
             lambda m: m["plant"]["obstacles"][0].update(radius=-0.1),
             lambda m: m["plant"]["obstacles"][0].update(center=[0.4, 0.0, 0.1, 0.2]),
             lambda m: m["plant"].update(obstacles=m["plant"]["obstacles"] * 5)]
    out = []
    for edit in edits:
        m = copy.deepcopy(good)
        edit(m)
        out.append(m)
    return out


def test_a_compiled_schema_refuses_what_jsonschema_refuses_with_the_same_message():
    import copy

    from cosim import validation
    from cosim.scenario import SCHEMA, load_scenario
    from cosim.validation import ScenarioError, check_schema

    good = load_scenario("paper").raw

    def message(mapping, schema):
        with pytest.raises(ScenarioError) as err:
            check_schema(mapping, schema, "s.toml", "scenario")
        return str(err.value)

    bad = _bad_mappings(good)
    expected = [message(m, copy.deepcopy(SCHEMA)) for m in bad]  # a schema checked once: jsonschema alone
    schema = copy.deepcopy(SCHEMA)
    for _ in range(validation.COMPILE_AFTER):
        check_schema(good, schema, "s.toml", "scenario")
    assert validation._compiled[id(schema)][2] is not None  # compiled by now
    assert [message(m, schema) for m in bad] == expected
    assert all("s.toml" in e and " is " in e for e in expected)
