"""Expanding a campaign into run specifications: seeded, deterministic, and stable under edits.

Runs are the product cases x grid points x ``repeats``. Each run draws its ``[random]``
parameters, its obstacles' distributed fields (a ``strike`` is placed on the run's path by
:mod:`.strikes` once the run's parameters are set) and its scenario ``seed`` (torque noise) from
a generator seeded by the campaign seed and a hash of (case, grid point, repeat index), so
adding a grid value or a case leaves every other run's draws, and therefore its id,
unchanged; runs that differ only in the ``detector`` draw the same values. A run's id is a
hash of its complete scenario mapping and of the builds it runs with (:mod:`.keys`: the
robot file's content, the plant FMU, the controller library): the results table is keyed
by it, which is what lets ``--resume`` skip finished runs and never reuse a result of
another robot or build.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from dataclasses import dataclass, field, replace

import numpy as np

from codegen.robot_file import DEFAULT_ROBOT

from ..scenario import Scenario, ScenarioError, from_mapping
from .campaign_file import DETECTOR, Campaign, set_key
from .keys import build_key
from .strikes import STRIKE, place_strike

__all__ = ["RunSpec", "expand", "run_id"]

#: Scenario seeds are drawn from [0, SEED_RANGE).
SEED_RANGE = 2**31


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign.

    Attributes
    ----------
    run_id : str
        16 hex digits, a hash of ``scenario`` and its :func:`~cosim.campaign.keys.build_key`.
    case : str
        The campaign case (obstacle placement) it belongs to.
    params : dict
        Campaign key -> the value this run uses (grid and random keys, plus ``seed``).
    scenario : dict
        The complete scenario mapping, valid for :func:`cosim.scenario.from_mapping`.
    checked : Scenario or None
        ``scenario`` as :func:`expand` built it when it checked it (``None`` unchecked): the worker runs it
        as it is rather than building and checking it again (~1.5 ms of a ~6 ms run of ``example.toml``).
    """

    run_id: str
    case: str
    params: dict
    scenario: dict
    checked: Scenario | None = field(default=None, compare=False, repr=False)


def _canonical(value) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def run_id(scenario: dict, builds: dict | None = None) -> str:
    """Stable id of a run: the first 16 hex digits of the SHA-256 of its scenario and builds (canonical JSON)."""
    key = scenario if builds is None else [scenario, builds]
    return hashlib.sha256(_canonical(key).encode()).hexdigest()[:16]


def _draw(rng: np.random.Generator, value):
    """A value, or a draw from a ``choice`` / ``uniform`` distribution (floats as Python floats)."""
    if not isinstance(value, dict):
        return value
    if "choice" in value:
        return copy.deepcopy(value["choice"][int(rng.integers(len(value["choice"])))])
    lo, hi = value["uniform"]
    x = rng.uniform(np.asarray(lo, float), np.asarray(hi, float))
    return np.asarray(x).tolist()


def _draw_field(rng: np.random.Generator, field: str, value):
    """An obstacle field's draw; a ``strike`` table's fields each drawn in turn (sorted by name)."""
    if field == STRIKE:
        return {k: _draw(rng, value[k]) for k in sorted(value)}
    return _draw(rng, value)


def _rng(campaign: Campaign, case: str, point: dict, repeat: int) -> np.random.Generator:
    point = {k: v for k, v in point.items() if k != DETECTOR}  # detectors are compared on the same draws
    key = hashlib.sha256(_canonical([case, point, repeat]).encode()).digest()
    return np.random.default_rng([campaign.seed, int.from_bytes(key[:8], "little")])


def _spec(campaign: Campaign, case: str, point: dict, repeat: int, builds: dict) -> RunSpec:
    rng = _rng(campaign, case, point, repeat)
    params = dict(point)
    params.update({key: _draw(rng, campaign.random[key]) for key in sorted(campaign.random)})
    obstacles = [{field: _draw_field(rng, field, ob[field]) for field in sorted(ob)} for ob in campaign.cases[case]]
    params.setdefault("seed", int(rng.integers(SEED_RANGE)))
    scenario = copy.deepcopy(campaign.base)
    scenario["name"] = f"{campaign.name}-{case}"
    scenario.setdefault("plant", {})["obstacles"] = []
    for key, value in params.items():
        set_key(scenario, key, value)
    scenario["plant"]["obstacles"] = [place_strike(scenario, ob, f"cases.{case}.obstacles[{i}]", campaign.source)
                                      if STRIKE in ob else ob for i, ob in enumerate(obstacles)]
    robot = scenario.get("robot", DEFAULT_ROBOT)
    if robot not in builds:  # one digest of each file per expansion
        builds[robot] = build_key(scenario)
    return RunSpec(run_id(scenario, builds[robot]), case, params, scenario)


def expand(campaign: Campaign, validate: bool = True, progress=None) -> list[RunSpec]:
    """All runs of ``campaign`` in a fixed order (case, grid point, repeat).

    ``progress``, if given, is called with no argument after each run is expanded.

    Raises
    ------
    ScenarioError
        If a run's scenario is invalid (``validate``); names the campaign file, the
        scenario key and the run's case and parameters.
    """
    keys = list(campaign.grid)
    specs, builds = [], {}
    for case in campaign.cases:
        for values in itertools.product(*(campaign.grid[k] for k in keys)):
            point = dict(zip(keys, values, strict=True))
            for repeat in range(campaign.repeats):
                spec = _spec(campaign, case, point, repeat, builds)
                if validate:
                    try:
                        spec = replace(spec, checked=from_mapping(spec.scenario, campaign.source))
                    except ScenarioError as exc:
                        raise ScenarioError(exc.field, f"{exc.rule} (case '{case}', parameters "
                                            f"{_canonical(spec.params)})", campaign.source) from None
                specs.append(spec)
                if progress is not None:
                    progress()
    if len({s.run_id for s in specs}) < len(specs):
        raise ScenarioError("repeats", "gives identical runs: let a [random] parameter or the seed vary",
                            campaign.source)
    return specs
