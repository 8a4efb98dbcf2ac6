"""The scenario keys of the reaction to a detected collision, validated and turned into a ReactionConfig.

``controller.reaction`` chooses what the controller does once the residual crosses the
collision threshold (``codegen/c/sensorless_reaction.h`` has each law and its source):
``none`` (keep the task, only flag), ``stop``, ``reflex``, ``admittance``, ``retract``, or
``hybrid`` (the paper's: wait until quasi-static, then eqs. 11-17). Left out, it is
``hybrid`` when the scenario has a ``[controller.hybrid]`` table and the switch enabled (the
paper's scenario), else ``none``. Each strategy's parameters sit in its own table:
``[controller.reflex] K_R`` (dimensionless, per joint), ``[controller.admittance] K_R``
(rad/(N m s), per joint), ``[controller.retract] time`` (s); ``[controller.release]
threshold`` (N m, at most ``controller.threshold``) and ``dwell`` (s) end the contact, and
``controller.after_release`` (``hold`` | ``resume``) says what follows. A strategy's table is
required when it is chosen; bad values raise :class:`ScenarioError` naming the key.
"""

from __future__ import annotations

from codegen.binding import ReactionConfig

from .defaults import default
from .validation import ScenarioError

__all__ = ["REACTIONS", "SCHEMA", "enable_hybrid", "reaction_config", "reaction_name"]

#: Every value of ``controller.reaction``: the controller library's strategies and the paper's.
REACTIONS = (*ReactionConfig.STRATEGIES, "hybrid")

_gain_vector = {"type": "array", "minItems": 1, "items": {"type": "number", "minimum": 0.0, "maximum": 1e6}}


def _table(props: dict, required: tuple) -> dict:
    return {"type": "object", "properties": props, "additionalProperties": False, "required": list(required)}


#: The keys this module adds to the scenario's ``[controller]`` table (JSON Schema).
SCHEMA = {
    "reaction": {"enum": list(REACTIONS)},
    "after_release": {"enum": list(ReactionConfig.AFTER_RELEASE)},
    "reflex": _table({"K_R": _gain_vector}, ("K_R",)),
    "admittance": _table({"K_R": _gain_vector}, ("K_R",)),
    # s: 0 is no retraction; an hour is beyond any path a controller keeps
    "retract": _table({"time": {"type": "number", "exclusiveMinimum": 0.0, "maximum": 3600.0}}, ("time",)),
    "release": _table({"threshold": {"type": "number", "exclusiveMinimum": 0.0, "maximum": 1e4},
                       "dwell": {"type": "number", "minimum": 0.0, "maximum": 1e4}}, ()),
}

#: The strategy tables a chosen strategy needs.
_NEEDS = {"reflex": "reflex", "admittance": "admittance", "retract": "retract"}


def reaction_name(data: dict) -> str:
    """``controller.reaction`` of a scenario mapping, or its default (see the module docstring)."""
    c = data["controller"]
    if "reaction" in c:
        return c["reaction"]
    return "hybrid" if bool(default(data, "controller.switch.enabled")) and bool(c.get("hybrid")) else "none"


def enable_hybrid(data: dict) -> bool:
    """Whether the paper's hybrid switch is on: the reaction is ``hybrid``."""
    return reaction_name(data) == "hybrid"


def reaction_config(data: dict, n: int, source: str | None) -> ReactionConfig:
    """The :class:`ReactionConfig` of a schema-checked scenario mapping for an arm of ``n`` joints."""
    c = data["controller"]
    name = reaction_name(data)
    table = _NEEDS.get(name)
    if table and table not in c:
        raise ScenarioError(f"controller.{table}", f"is required with controller.reaction = '{name}'", source)
    for key in ("reflex", "admittance"):
        if key in c and len(c[key]["K_R"]) != n:
            raise ScenarioError(f"controller.{key}.K_R", f"has {len(c[key]['K_R'])} values but the robot has {n} "
                                "joints", source)
    release = c.get("release", {})
    if release.get("threshold", 0.0) > c["threshold"]:
        raise ScenarioError("controller.release.threshold", f"must be <= controller.threshold ({c['threshold']}), "
                            f"got {release['threshold']}", source)
    return ReactionConfig(
        strategy=name if name != "hybrid" else "none",
        after_release=default(data, "controller.after_release"),
        K_R=tuple(float(k) for k in c[name]["K_R"]) if name in ("reflex", "admittance") else (),
        retract_time=float(c["retract"]["time"]) if name == "retract" else 0.0,
        release_threshold=release.get("threshold"),
        release_dwell=float(default(data, "controller.release.dwell")),
    )
