"""Benchmark of the MuJoCo plant beside the native one: its doStep cost and the real-time factor of whole runs.

Runs measured in this process one after the other: the ``paper`` scenario on the native plant
and on the MuJoCo plant (the same arm, the same 1 ms step), and every bundled scenario of a
spatial arm (MuJoCo only: the native plant models planar arms). For each, the plant step is
timed by :func:`cosim.bench.plant.bench_plant` (the recorded torques of the run replayed from C,
fmpy and :class:`~cosim.plant.fmu.PlantFMU`) and the run by the C loop without logging, so the
ratios to the native ``paper`` run are what to read on a shared machine.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path

from symbolic.parameters import ArmParameters

from ..master import simulate
from ..scenario import SCENARIOS_DIR, from_mapping, load_scenario
from .plant import bench_plant
from .timing import median

__all__ = ["bench_engines", "cases"]


def cases() -> list[tuple[str, str]]:
    """(scenario, engine) pairs measured, the first one the reference of the ratios: ``paper`` on both
    engines, then each spatial robot once, on the first bundled scenario (by name) that has it."""
    spatial: dict[str, str] = {}
    for path in sorted(SCENARIOS_DIR.glob("*.toml")):
        robot = load_scenario(path).robot
        if not isinstance(robot, ArmParameters):
            spatial.setdefault(robot.name, path.stem)
    return [("paper", "native"), ("paper", "mujoco"), *((name, "mujoco") for name in spatial.values())]


def _scenario(name: str, engine: str):
    base = load_scenario(name)
    data = copy.deepcopy(base.raw)
    data["plant"]["engine"] = engine
    return from_mapping(data, base.source)


def _run_wall(scenario, stop: float, repeats: int) -> tuple[float, object]:
    walls, data = [], None
    for _ in range(repeats):
        data, info = simulate(scenario, stop_time=stop, loop="c")
        walls.append(info.wall_time_s)
    return median(walls), data


def bench_engines(work: Path, quick: bool) -> dict:
    """Plant step and run real-time factor of every :func:`cases` entry; ratios to the first."""
    stop, repeats = (5.0, 1) if quick else (15.0, 3)
    out = {"simulated_s": stop, "cases": []}
    for name, engine in cases():
        print(f"  {name} on the {engine} plant ...", file=sys.stderr, flush=True)
        scenario = _scenario(name, engine)
        wall, data = _run_wall(scenario, stop, repeats)
        plant = bench_plant(scenario, data, work, quick)
        out["cases"].append({"scenario": name, "engine": engine, "robot": scenario.robot.name,
                             "joints": scenario.robot.n, "run_wall_s": wall, "realtime_factor": stop / wall,
                             "plant": plant})
    ref = out["cases"][0]
    for case in out["cases"]:
        case["doStep_ratio"] = case["plant"]["c_doStep_ns"] / ref["plant"]["c_doStep_ns"]
        case["run_ratio"] = case["run_wall_s"] / ref["run_wall_s"]
    return out
