"""Campaign files: a base scenario plus grids and distributions over its parameters.

A campaign TOML names a base scenario (bundled name or path, relative paths resolved
against the campaign file), the run length, a campaign seed and ``repeats``; ``[set]``
edits the base, ``[grid]`` lists values whose every combination is run, ``[random]``
gives distributions drawn afresh for each run (``{choice = [...]}`` or
``{uniform = [lo, hi]}``, lo/hi scalars or equal-length lists), and ``[cases.<name>]``
place obstacles (their fields may be distributions too) so that link 1 or link 2 is
struck (or ``strike = {link, along, fraction}`` in place of a centre: :mod:`.strikes`
places the obstacle on the run's path, for a planar or a spatial arm). Keys are dotted scenario keys (``controller.K``)
or ``mismatch``: the controller's masses and inertias off by that percentage from the
plant's. A case without obstacles,
``none``, is part of every campaign (added if absent) to count false alarms. The file is
checked against :data:`SCHEMA`; every fault raises :class:`~cosim.scenario.ScenarioError`
naming the key and the file.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import jsonschema

from codegen.robot_file import read_toml
from symbolic.parameters import ParameterError

from ..scenario import NAME_PATTERN, scenario_path
from ..scenario import SCHEMA as SCENARIO_SCHEMA
from ..scenario import _robot_reference as robot_reference
from ..validation import ScenarioError, check_schema

__all__ = [
    "DEFAULT_THRESHOLDS",
    "DETECTOR",
    "MAX_RUNS",
    "MISMATCH",
    "NO_CONTACT",
    "SCHEMA",
    "Campaign",
    "load_campaign",
    "parse_campaign",
    "set_key",
]

#: Pseudo key: percentage by which the controller's masses and inertias differ from the plant's.
MISMATCH = "mismatch"
#: Pseudo key: the detector, ``"<model>-<threshold mode>"`` (``nominal-fixed``, ``identified-fixed``,
#: ``identified-dynamic``): sets ``controller.model`` and ``controller.threshold_mode``. Runs that differ
#: only in it share their random draws, so detectors are compared on the same runs.
DETECTOR = "detector"
DETECTORS = ("nominal-fixed", "nominal-dynamic", "identified-fixed", "identified-dynamic")
#: The case without obstacles that every campaign has.
NO_CONTACT = "none"
#: Most runs a campaign may have: expanding and validating one takes about 2 ms, so this many
#: take a few minutes before the first run starts (with a progress line); larger is split.
MAX_RUNS = 100_000
#: Thresholds of the offline ROC sweep (N m), geometric from 2 mN m to 0.5 N m.
DEFAULT_THRESHOLDS = {"min": 0.002, "max": 0.5, "count": 60}

_num = {"type": "number"}
_numlist = {"type": "array", "items": _num, "minItems": 1}
_bound = {"anyOf": [_num, _numlist]}
_distribution = {"type": "object", "minProperties": 1, "maxProperties": 1, "additionalProperties": False,
                 "properties": {"choice": {"type": "array", "minItems": 1},
                                "uniform": {"type": "array", "items": _bound, "minItems": 2, "maxItems": 2}}}
_params = {"type": "object"}  # keys are checked against the scenario schema by _check_key


def _table(props: dict, required: tuple = ()) -> dict:
    return {"type": "object", "properties": props, "additionalProperties": False, "required": list(required)}


_strike = _table({"link": {"type": "integer", "minimum": 1}, "along": {}, "fraction": {}},
                 ("link", "along", "fraction"))
# an obstacle has a centre, or a strike that places it on the path (.strikes)
_obstacle = {**_table({k: {} for k in ("center", "radius", "stiffness", "damping")} | {"strike": _strike},
                      ("radius", "stiffness")),
             "oneOf": [{"required": ["center"]}, {"required": ["strike"]}]}

SCHEMA = _table({
    "name": {"type": "string", "pattern": NAME_PATTERN},
    "description": {"type": "string"},
    "base": {"type": "string"},
    "stop_time": {"type": "number", "exclusiveMinimum": 0},
    "seed": {"type": "integer", "minimum": 0},
    "repeats": {"type": "integer", "minimum": 1},
    "set": _params, "grid": _params, "random": _params,
    "cases": {"type": "object", "propertyNames": {"pattern": NAME_PATTERN},
              "additionalProperties": _table({"obstacles": {"type": "array", "items": _obstacle}})},
    "analysis": _table({
        "thresholds": _table({"min": {"type": "number", "exclusiveMinimum": 0},
                              "max": {"type": "number", "exclusiveMinimum": 0},
                              "count": {"type": "integer", "minimum": 2}}, ("min", "max", "count")),
        "group": {"type": "string"},
        # what each level of the group should reach: rates as fractions, the median delay in s
        "targets": _table({"false_alarm_rate": {"type": "number", "minimum": 0, "maximum": 1},
                           "detection_rate": {"type": "number", "minimum": 0, "maximum": 1},
                           "isolation": {"type": "number", "minimum": 0, "maximum": 1},
                           "median_delay": {"type": "number", "exclusiveMinimum": 0}}),
    }),
}, ("name", "base", "repeats"))


@dataclass(frozen=True)
class Campaign:
    """A validated campaign.

    Attributes
    ----------
    base : dict
        The base scenario mapping with ``stop_time`` and ``[set]`` applied.
    grid : dict
        Dotted key -> list of values; every combination is run ``repeats`` times per case.
    random : dict
        Dotted key -> distribution (``{"choice": [...]}`` or ``{"uniform": [lo, hi]}``).
    cases : dict
        Case name -> list of obstacle mappings whose fields may be distributions.
    thresholds : dict
        ``min``, ``max`` (N m) and ``count`` of the offline threshold sweep.
    group : str
        Parameter whose levels get one ROC curve each (default ``mismatch`` if swept).
    targets : dict
        ``[analysis] targets``: what each level of ``group`` should reach (:mod:`.scorecard`).
    """

    name: str
    description: str
    source: str
    base: dict
    seed: int
    repeats: int
    grid: dict
    random: dict
    cases: dict
    thresholds: dict
    group: str | None
    targets: dict = dataclasses.field(default_factory=dict)

    @property
    def size(self) -> int:
        """Number of runs."""
        n = len(self.cases) * self.repeats
        for values in self.grid.values():
            n *= len(values)
        return n


def _is_distribution(value) -> bool:
    return isinstance(value, dict) and len(value) == 1 and next(iter(value)) in ("choice", "uniform")


def _is_leaf(key: str) -> bool:
    """``key`` names a scenario value (not a table) or is :data:`MISMATCH`."""
    node = SCENARIO_SCHEMA
    for part in key.split("."):
        node = node.get("properties", {}).get(part)
        if node is None:
            return False
    return "properties" not in node


def _flatten(table: dict, prefix: str = "") -> dict:
    """``{"controller": {"K": v}}`` and ``{"controller.K": v}`` both -> ``{"controller.K": v}``."""
    out = {}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict) and not _is_distribution(value) and not _is_leaf(path) and path not in (MISMATCH,
                                                                                                          DETECTOR):
            out.update(_flatten(value, f"{path}."))
        else:
            out[path] = value
    return out


def _check_key(key: str, where: str, source: str) -> None:
    if key in (MISMATCH, DETECTOR):
        return
    node, seen = SCENARIO_SCHEMA, []
    for part in key.split("."):
        props = node.get("properties")
        if props is None or part not in props:
            known = ", ".join(sorted(props)) if props else "none: it is a value"
            raise ScenarioError(f"{where}.{key}", f"is not a scenario key (known under "
                                f"{'.'.join(seen) or 'the top level'}: {known}; or '{MISMATCH}')", source)
        node, seen = props[part], [*seen, part]
    if key in ("plant.obstacles", "name"):
        raise ScenarioError(f"{where}.{key}", "cannot be set here (obstacles are placed by [cases.*])", source)


def _check_distribution(value, field: str, source: str) -> None:
    try:
        jsonschema.validate(value, _distribution)
    except jsonschema.ValidationError as exc:
        raise ScenarioError(field, f"is not a distribution ({{choice = [...]}} or {{uniform = [lo, hi]}}): "
                            f"{exc.message}", source) from None
    if "uniform" in value:
        lo, hi = value["uniform"]
        if isinstance(lo, list) != isinstance(hi, list) or (isinstance(lo, list) and len(lo) != len(hi)):
            raise ScenarioError(field, "uniform bounds must both be numbers or lists of one length", source)
        if any(a > b for a, b in zip(*(([lo], [hi]) if not isinstance(lo, list) else (lo, hi)), strict=True)):
            raise ScenarioError(field, f"uniform needs lo <= hi, got {lo} and {hi}", source)


def _check_strike(strike: dict, field: str, source: str) -> None:
    """``along`` within [0, 1] and ``fraction`` within (0, 1), as numbers or as distributions' bounds."""
    for key, lo, hi in (("along", 0.0, 1.0), ("fraction", 0.0, 1.0)):
        value = strike[key]
        if isinstance(value, dict):
            _check_distribution(value, f"{field}.{key}", source)
            values = value.get("choice") or value["uniform"]
        else:
            values = [value]
        if not all(isinstance(v, int | float) and lo <= v <= hi for v in values) or (key == "fraction" and 0 in values):
            raise ScenarioError(f"{field}.{key}", f"must be a number in {'(0' if key == 'fraction' else '[0'}, 1] "
                                f"or a distribution of such numbers, got {value}", source)


def set_key(mapping: dict, key: str, value) -> None:
    """Set a dotted scenario key (or :data:`MISMATCH`, a percentage) in a scenario mapping."""
    if key == MISMATCH:
        scale = 1.0 + float(value) / 100.0
        for k in ("mass_scale", "inertia_scale"):
            mapping.setdefault("controller", {})[k] = scale
        return
    if key == DETECTOR:
        if value not in DETECTORS:
            raise ScenarioError(DETECTOR, f"must be one of {', '.join(DETECTORS)}, got {value!r}")
        model, mode = value.split("-")
        mapping.setdefault("controller", {}).update(model=model, threshold_mode=mode)
        return
    *parents, last = key.split(".")
    for p in parents:
        mapping = mapping.setdefault(p, {})
    mapping[last] = value


def _base(data: dict, path: Path | None, source: str) -> dict:
    name = data["base"]
    candidate = scenario_path(name)
    if path is not None and candidate.suffix == ".toml" and not candidate.is_absolute():
        candidate = path.parent / candidate
    try:
        base = read_toml(candidate)
    except ParameterError:
        raise ScenarioError("base", f"'{name}' is neither a scenario file nor a bundled scenario", source) from None
    if isinstance(base.get("robot"), str):  # a robot file is relative to the base scenario, as in `cosim run`
        base["robot"] = str(robot_reference(base["robot"], str(candidate)))
    if "stop_time" in data:
        base["stop_time"] = data["stop_time"]
    for key, value in _flatten(data.get("set", {})).items():
        _check_key(key, "set", source)
        set_key(base, key, value)
    return base


def parse_campaign(data: dict, source: str = "<campaign>", path: Path | None = None) -> Campaign:
    """Validate a parsed campaign mapping; ``path`` (the file) resolves a relative ``base``."""
    check_schema(data, SCHEMA, source, "campaign")
    grid, random = _flatten(data.get("grid", {})), _flatten(data.get("random", {}))
    for key, values in grid.items():
        _check_key(key, "grid", source)
        if not isinstance(values, list) or not values:
            raise ScenarioError(f"grid.{key}", "must be a non-empty list of values", source)
    for key, dist in random.items():
        _check_key(key, "random", source)
        _check_distribution(dist, f"random.{key}", source)
        if key in grid:
            raise ScenarioError(f"random.{key}", "is also in [grid]; sweep it in one of them", source)
    base = _base(data, path, source)
    cases = {name: copy.deepcopy(case.get("obstacles", [])) for name, case in data.get("cases", {}).items()}
    if not cases:
        cases["base"] = copy.deepcopy(base.get("plant", {}).get("obstacles", []))
    if not any(not obstacles for obstacles in cases.values()):
        cases[NO_CONTACT] = []
    for name, obstacles in cases.items():
        for i, ob in enumerate(obstacles):
            for field, value in ob.items():
                if field == "strike":
                    _check_strike(value, f"cases.{name}.obstacles[{i}].strike", source)
                elif isinstance(value, dict):
                    _check_distribution(value, f"cases.{name}.obstacles[{i}].{field}", source)
    th = {**DEFAULT_THRESHOLDS, **data.get("analysis", {}).get("thresholds", {})}
    if th["min"] >= th["max"]:
        raise ScenarioError("analysis.thresholds", f"needs min < max, got {th['min']} and {th['max']}", source)
    group = data.get("analysis", {}).get("group", MISMATCH if MISMATCH in grid or MISMATCH in random else None)
    if group is not None and group not in grid and group not in random:
        raise ScenarioError("analysis.group", f"'{group}' is not a [grid] or [random] key", source)
    campaign = Campaign(name=data["name"], description=data.get("description", ""), source=source, base=base,
                        seed=int(data.get("seed", 0)), repeats=int(data["repeats"]), grid=grid, random=random,
                        cases=cases, thresholds=th, group=group, targets=data.get("analysis", {}).get("targets", {}))
    if campaign.size > MAX_RUNS:
        raise ScenarioError("repeats", f"gives {campaign.size:,} runs ({len(cases)} cases x "
                            f"{campaign.size // (len(cases) * campaign.repeats):,} grid points x {campaign.repeats:,} "
                            f"repeats), more than the {MAX_RUNS:,} a campaign may have: split it", source)
    return campaign


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign TOML; errors name the key and the file."""
    path = Path(path)
    try:
        data = read_toml(path)
    except ParameterError as exc:
        raise ScenarioError(exc.field, exc.rule, str(path)) from None
    return parse_campaign(data, str(path), path)
