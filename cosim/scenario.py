"""Scenario files: one TOML per experiment, validated once, turned into plant and controller settings.

A scenario names a robot (``codegen/robots``), the plant's start state, encoders and
obstacles, and the controller's gains, estimator and supervisor settings. The file is
checked against :data:`SCHEMA` (JSON Schema, via ``jsonschema``): unknown keys, wrong
types and out-of-range values raise :class:`ScenarioError` naming the key and the file.
:func:`load_scenario` accepts a bundled name (``paper``) or a path; :func:`from_mapping`
takes an already-parsed mapping (campaigns build variants that way). Computed-torque gains
come from one bandwidth ``omega``: ``Kp = omega^2``, ``Kd = 2 omega`` (critically damped).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import jsonschema

from codegen.binding import ControllerConfig
from codegen.robot_file import DEFAULT_ROBOT, load_robot, read_toml
from symbolic.parameters import ArmParameters, ParameterError

__all__ = [
    "INTEGRATION_STEP",
    "MAX_OBSTACLES",
    "SCENARIOS_DIR",
    "SCHEMA",
    "Scenario",
    "ScenarioError",
    "from_mapping",
    "load_scenario",
    "scenario_path",
]

SCENARIOS_DIR = Path(__file__).resolve().parent / "scenarios"
MAX_OBSTACLES = 4
#: Default RK4 substep of the plant inside each communication step, s.
INTEGRATION_STEP = 1e-4

_num = {"type": "number"}
_pos = {"type": "number", "exclusiveMinimum": 0}
_nonneg = {"type": "number", "minimum": 0}
#: Per-joint vectors: any length here; :func:`_check_sizes` holds them to the robot's joint count.
_JOINT_VECTORS = ("plant.q_start", "plant.dq_start", "plant.encoder_resolution", "controller.K",
                  "controller.free_motion.q_d")
_vec = {"type": "array", "items": _num, "minItems": 1}
_vec2 = {"type": "array", "items": _num, "minItems": 2, "maxItems": 2}  # planar points, m


def _vec_of(item):
    return {"type": "array", "items": item, "minItems": 1}


def _table(props: dict, required: tuple = ()) -> dict:
    return {"type": "object", "properties": props, "additionalProperties": False, "required": list(required)}


SCHEMA = _table({
    "name": {"type": "string"},
    "description": {"type": "string"},
    "robot": {"type": "string"},
    "stop_time": _pos,
    "seed": {"type": "integer", "minimum": 0},
    "plant": _table({
        "q_start": _vec, "dq_start": _vec,
        "encoder_resolution": _vec_of(_nonneg),
        "integration_step": {"type": "number", "exclusiveMinimum": 0, "maximum": 0.01},
        "torque_noise": _nonneg,
        "obstacles": {"type": "array", "maxItems": MAX_OBSTACLES, "items": _table({
            "center": _vec2, "radius": _pos, "stiffness": _pos, "damping": _nonneg,
        }, ("center", "radius", "stiffness"))},
    }),
    "controller": _table({
        "sample_time": {"type": "number", "exclusiveMinimum": 0, "maximum": 0.1},
        "K": _vec_of(_pos),
        "threshold": _pos,
        "estimator": {"enum": ["observer", "difference", "filtered"]},
        "observer_omega": _pos,
        "contact_model": {"enum": ["internal", "tip"]},
        "mass_scale": _pos, "inertia_scale": _pos,
        "free_motion": _table({"q_d": _vec, "omega": _pos}, ("q_d", "omega")),
        "switch": _table({"enabled": {"type": "boolean"}, "v_threshold": _pos, "dwell": _nonneg}),
        "hybrid": _table({k: _pos for k in ("K_Ps", "K_Is", "K_Pf", "K_If")} | {
            "f_d": _num, "s_amplitude": _num, "s_frequency": _nonneg}),
    }, ("sample_time", "K", "threshold", "free_motion")),
}, ("name", "stop_time", "plant", "controller"))

_DEFAULTS = {
    "switch": {"enabled": True, "v_threshold": 0.015, "dwell": 0.175},
}


class ScenarioError(ParameterError):
    """A scenario file or mapping is invalid; ``str()`` names the file and the key."""


def _key_path(error: jsonschema.ValidationError) -> str:
    parts = ""
    for p in error.absolute_path:
        parts += f"[{p}]" if isinstance(p, int) else (f".{p}" if parts else str(p))
    return parts or "scenario"


def _non_finite(value, path: str = "") -> tuple[str, float] | None:
    """The first (key, value) holding nan or inf: TOML allows them and JSON Schema's bounds let them pass."""
    if isinstance(value, float) and not math.isfinite(value):
        return path or "scenario", value
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        found = _non_finite(item, f"{path}[{key}]" if isinstance(key, int) else (f"{path}.{key}" if path else key))
        if found:
            return found
    return None


def _validate(data: dict, source: str | None) -> None:
    bad = _non_finite(data)
    if bad:
        raise ScenarioError(bad[0], f"must be finite, got {bad[1]}", source)
    validator = jsonschema.Draft202012Validator(SCHEMA)
    errors = sorted(validator.iter_errors(data), key=lambda e: (list(map(str, e.absolute_path)), e.message))
    if not errors:
        return
    err = errors[0]
    if err.validator == "additionalProperties":
        known = ", ".join(sorted(err.schema.get("properties", {})))
        extra = sorted(set(err.instance) - set(err.schema.get("properties", {})))
        path = _key_path(err)
        key = f"{path}.{extra[0]}" if path != "scenario" else extra[0]
        raise ScenarioError(key, f"is not a known key (known: {known})", source)
    if err.validator == "required":
        missing = err.message.split("'")[1]
        path = _key_path(err)
        raise ScenarioError(f"{path}.{missing}" if path != "scenario" else missing, "is missing", source)
    raise ScenarioError(_key_path(err), f"is invalid: {err.message}", source)


@dataclass
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    plant_parameters : dict
        FMU parameter name (Modelica scalar name, e.g. ``m[1]``) to value.
    controller : ControllerConfig
        Ready for :class:`codegen.binding.Controller`.
    """

    name: str
    source: str
    stop_time: float
    robot: ArmParameters
    plant_parameters: dict
    controller: ControllerConfig
    obstacles: list[dict]
    torque_noise: float = 0.0
    seed: int = 0
    raw: dict = field(default_factory=dict, repr=False)

    @property
    def sample_time(self) -> float:
        """Controller sample time and communication step, s."""
        return self.controller.Ts


def _plant_parameters(robot: ArmParameters, plant: dict, obstacles: list[dict]) -> dict:
    out = {}
    for i, link in enumerate(robot.links, start=1):
        out.update({f"m[{i}]": link.m, f"l[{i}]": link.l, f"I[{i}]": link.I, f"h[{i}]": link.h})
    out["g0"] = robot.g0
    for key in ("q_start", "dq_start", "encoder_resolution"):
        for i, v in enumerate(plant.get(key, []), start=1):
            out[f"{key}[{i}]"] = float(v)
    if "integration_step" in plant:
        out["integration_step"] = float(plant["integration_step"])
    for k in range(1, MAX_OBSTACLES + 1):
        ob = obstacles[k - 1] if k <= len(obstacles) else None
        out[f"obstacle[{k}].radius"] = float(ob["radius"]) if ob else 0.0
        if ob:
            out[f"obstacle[{k}].center_x"], out[f"obstacle[{k}].center_y"] = map(float, ob["center"])
            out[f"obstacle[{k}].stiffness"] = float(ob["stiffness"])
            out[f"obstacle[{k}].damping"] = float(ob.get("damping", 0.0))
    return out


def _controller(robot: ArmParameters, c: dict) -> ControllerConfig:
    model = robot.scaled(c.get("mass_scale", 1.0), c.get("inertia_scale", 1.0))
    fm, sw = c["free_motion"], {**_DEFAULTS["switch"], **c.get("switch", {})}
    hy = c.get("hybrid", {})
    w = float(fm["omega"])
    return ControllerConfig(
        theta=model.vector(), Ts=float(c["sample_time"]), K=[float(k) for k in c["K"]],
        threshold=float(c["threshold"]), q_d=[float(v) for v in fm["q_d"]], Kp=[w * w] * robot.n,
        Kd=[2 * w] * robot.n, v_threshold=float(sw["v_threshold"]), dwell=float(sw["dwell"]),
        f_d=float(hy.get("f_d", 0.0)), s_amplitude=float(hy.get("s_amplitude", 0.0)),
        s_frequency=float(hy.get("s_frequency", 0.0)),
        gains=[float(hy.get(k, 1.0)) for k in ("K_Ps", "K_Is", "K_Pf", "K_If")],
        observer_omega=float(c.get("observer_omega", 150.0)), estimator=c.get("estimator", "observer"),
        contact_model=c.get("contact_model", "internal"), enable_hybrid=bool(sw["enabled"]) and bool(hy),
        robot=robot.name,
    )


def _check_sizes(data: dict, robot: ArmParameters, source: str | None) -> None:
    """Every per-joint vector has one value per joint of the scenario's robot."""
    for key in _JOINT_VECTORS:
        node = data
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if node is not None and len(node) != robot.n:
            raise ScenarioError(key, f"must have {robot.n} values (one per joint of robot {robot.name}), "
                                f"got {len(node)}", source)


def _check_consistency(data: dict, source: str | None) -> None:
    c = data["controller"]
    Ts = c["sample_time"]
    for i, k in enumerate(c["K"]):
        if k * Ts >= 2:
            raise ScenarioError(f"controller.K[{i}]", f"must satisfy K*sample_time < 2 for a stable discrete "
                                f"residual, got {k}*{Ts} = {k * Ts:g}", source)
    step = data["plant"].get("integration_step", INTEGRATION_STEP)
    if step > Ts:
        raise ScenarioError("plant.integration_step", f"must be <= controller.sample_time ({Ts}), got {step}",
                            source)
    if not math.isfinite(data["stop_time"]) or data["stop_time"] < Ts:
        raise ScenarioError("stop_time", f"must be >= controller.sample_time ({Ts})", source)


def from_mapping(data: dict, source: str | None = None) -> Scenario:
    """Validate a parsed scenario mapping and build the :class:`Scenario`."""
    data = copy.deepcopy(data)
    _validate(data, source)
    _check_consistency(data, source)
    try:
        base = load_robot(_robot_reference(data.get("robot", DEFAULT_ROBOT), source))
    except ParameterError as exc:
        raise ScenarioError("robot", f"cannot be loaded: {exc}", source) from None
    _check_sizes(data, base, source)
    plant, robot = data["plant"], base
    obstacles = plant.get("obstacles", [])
    return Scenario(
        name=data["name"], source=source or "<mapping>", stop_time=float(data["stop_time"]), robot=robot,
        plant_parameters=_plant_parameters(robot, plant, obstacles), controller=_controller(base, data["controller"]),
        obstacles=obstacles, torque_noise=float(plant.get("torque_noise", 0.0)), seed=int(data.get("seed", 0)),
        raw=data,
    )


def _robot_reference(robot: str, source: str | None) -> str | Path:
    """A bundled robot's name as it is; a robot file path relative to the scenario file's folder."""
    if robot.endswith(".toml") and source and not Path(robot).is_absolute():
        return Path(source).parent / robot
    return robot


def scenario_path(name_or_path: str | Path) -> Path:
    """Bundled scenario by name, or the given TOML path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    return SCENARIOS_DIR / f"{name_or_path}.toml"


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read and validate a scenario; errors name the key and the file."""
    path = scenario_path(name_or_path)
    if not path.exists():
        bundled = ", ".join(sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml")))
        raise ScenarioError("scenario", f"'{name_or_path}' is neither a file nor a bundled scenario ({bundled})")
    try:
        data = read_toml(path)
    except ParameterError as exc:
        raise ScenarioError(exc.field, exc.rule, str(path)) from None
    return from_mapping(data, str(path))
