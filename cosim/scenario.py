"""Scenario files: one TOML per experiment, validated once, turned into plant and controller settings.

A scenario names a robot (``codegen/robots``), the plant's start state, encoders and
obstacles, and the controller's gains, estimator and supervisor settings. The file is
checked against :data:`SCHEMA` (JSON Schema, via ``jsonschema``): unknown keys, wrong
types and out-of-range values raise :class:`ScenarioError` naming the key and the file;
the schema bounds every physical value to a plausible range (a typo of orders of magnitude
is refused, not simulated), a ``name`` is an identifier (it becomes a folder name), and an
obstacle around the base or on the start pose is refused (:mod:`cosim.obstacles`). Keys a
file leaves out take their value from :data:`cosim.defaults.DEFAULTS`. ``plant.engine`` picks
the plant FMU's physics (:mod:`cosim.engines`): a spatial robot needs ``mujoco``, its obstacle
centres have three coordinates, and ``controller.contact_point`` gives the point the ``point``
contact model assumes on one link.
:func:`load_scenario` accepts a bundled name (``paper``) or a path; :func:`from_mapping`
takes an already-parsed mapping (campaigns build variants that way). Computed-torque gains
come from one bandwidth ``omega``: ``Kp = omega^2``, ``Kd = 2 omega`` (critically damped).

Bad samples: ``controller.v_max`` (rad/s) is the joint speed no reading may imply (a reading
farther than ``v_max * sample_time`` from the estimate is an encoder glitch the controller
rejects; it must exceed twice the encoder resolution per sample), ``controller.max_missed``
how many rejected or missed samples in a row the controller bridges by integrating over the
elapsed time (``K * (max_missed + 1) * sample_time < 2`` keeps the residual stable). Unset,
they take :class:`codegen.binding.ControllerConfig`'s defaults, which no reading of the
bundled scenarios comes near.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

from codegen.binding import ControllerConfig, ReactionConfig, structs
from codegen.robot_file import DEFAULT_ROBOT, load_robot, read_toml, robot_path
from symbolic.parameters import ArmParameters, ParameterError
from symbolic.spatial_parameters import SpatialParameters

from . import reaction_config
from .defaults import default
from .engines import DEFAULT_ENGINE, ENGINES
from .obstacles import obstacle_fault
from .validation import ScenarioError, check_schema

__all__ = [
    "MAX_OBSTACLES",
    "NAME_PATTERN",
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


def _range(lo: float, hi: float, exclusive_lo: bool = False) -> dict:
    low = {"exclusiveMinimum": lo} if exclusive_lo else {"minimum": lo}
    return {"type": "number", **low, "maximum": hi}


def _point_of(item):
    """A point, m: of the arm's plane (2) or of space (3); which one the robot needs is checked after."""
    return {"type": "array", "items": item, "minItems": 2, "maxItems": 3}


def _vec_of(item):
    return {"type": "array", "items": item, "minItems": 1}


def _table(props: dict, required: tuple = ()) -> dict:
    return {"type": "object", "properties": props, "additionalProperties": False, "required": list(required)}


#: A name becomes part of a folder name (``runs/<name>-<time>``): letters, digits, ``_``, ``-``
#: and ``.``, not starting with a dot, so that it can never climb out of ``runs/``.
NAME_PATTERN = r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}$"

# Bounds of physical values. They are wide (a plausible bench arm sits well inside each) and
# exist to refuse what no experiment means: a typo of many orders of magnitude that would
# otherwise fail mid-run or give a run reported "ok" that models nothing.
_angle = _range(-100.0, 100.0)           # rad: 16 turns; the controller refuses |q| > 1e6 rad
_speed = _range(-100.0, 100.0)           # rad/s: ~1000 rpm, beyond any arm joint
_position = _range(-100.0, 100.0)        # m: obstacle centres, far beyond any arm's reach
_gain = _range(0.0, 1e6, exclusive_lo=True)   # dimensionless or 1/s gains of the hybrid law
SCHEMA = _table({
    "name": {"type": "string", "pattern": NAME_PATTERN},
    "description": {"type": "string"},
    "robot": {"type": "string"},
    # s: bounded by the memory and disk a run needs, checked before it starts (cosim.resources)
    "stop_time": {"type": "number", "exclusiveMinimum": 0},
    "seed": {"type": "integer", "minimum": 0},
    "plant": _table({
        # which physics computes the plant: the native FMU (planar arms) or the MuJoCo FMU (any arm)
        "engine": {"enum": list(ENGINES)},
        "q_start": _vec_of(_angle), "dq_start": _vec_of(_speed),
        # rad: pi/2 is a 4-count encoder; anything coarser is no position sensor
        "encoder_resolution": _vec_of(_range(0.0, 1.6)),
        # s: RK4 substep; 1 us is 1e5 substeps of the slowest sample time, inside the FMU's limit
        # of 1e6 substeps per step, and 100 times finer than the default
        "integration_step": _range(1e-6, 0.01),
        "torque_noise": _range(0.0, 100.0),  # N m, standard deviation
        # joint friction of symbolic.friction and a point mass at the tip (kg): a real arm's
        "friction_viscous": _vec_of(_range(0.0, 100.0)),    # N m s/rad
        "friction_coulomb": _vec_of(_range(0.0, 100.0)),    # N m
        "friction_velocity": _range(1e-6, 10.0),            # rad/s, the Coulomb smoothing v_s
        "payload": _range(0.0, 1e3),                        # kg
        "obstacles": {"type": "array", "maxItems": MAX_OBSTACLES, "items": _table({
            "center": _point_of(_position),
            "radius": _range(0.0, 100.0, exclusive_lo=True),      # m
            "stiffness": _range(0.0, 1e12, exclusive_lo=True),    # N/m: steel on steel is ~1e9
            "damping": _range(0.0, 1e9),                          # N s/m
            "t_end": _range(0.0, 1e9, exclusive_lo=True),         # s: absent from then on (a short-lived contact)
        }, ("center", "radius", "stiffness"))},
    }),
    "controller": _table({
        "sample_time": _range(0.0, 0.1, exclusive_lo=True),    # s: 10 Hz is the slowest useful loop
        "K": _vec_of(_range(0.0, 1e6, exclusive_lo=True)),    # 1/s, and K*sample_time < 2 (checked)
        "threshold": _range(0.0, 1e4, exclusive_lo=True),      # N m
        "estimator": {"enum": ["observer", "difference", "filtered"]},
        "observer_omega": _range(0.0, 1e6, exclusive_lo=True),  # rad/s
        "v_max": _range(0.0, 1e6, exclusive_lo=True),          # rad/s, and v_max*sample_time > 2 counts
        "max_missed": {"type": "integer", "minimum": 0, "maximum": 1000},  # samples bridged in a row
        "contact_model": {"enum": list(ControllerConfig.CONTACT_MODELS)},
        # the point a spatial arm is assumed struck at (contact_model "point"): link, and m in its frame
        "contact_point": _table({"link": {"type": "integer", "minimum": 1},
                                 "offset": {**_point_of(_position), "minItems": 3}}, ("link", "offset")),
        # the controller's model masses/inertias: 1/100 to 100 times the plant's
        "mass_scale": _range(0.01, 100.0), "inertia_scale": _range(0.01, 100.0),
        # the controller's model: a robot file (e.g. written by cosim identify) instead of the plant's,
        # or "identified": identify the plant first (cosim.identify.cache) and use the result
        "robot": {"type": "string"},
        "model": {"enum": ["nominal", "identified"]},
        # collision thresholds: theta_0 per joint (else `threshold` on every joint), and the dynamic
        # bound theta_0,i + D_i max(0, 1 - |v_i|/v_w,i) + a_i |v_i| + b_i |tau_i - g_i(q)|
        # (N m, rad/s, N m s/rad, -); contact flag level
        "thresholds": _vec_of(_range(0.0, 1e4, exclusive_lo=True)),
        "threshold_mode": {"enum": ["fixed", "dynamic"]},
        "threshold_velocity": _vec_of(_range(0.0, 1e4)), "threshold_torque": _vec_of(_range(0.0, 1e3)),
        "threshold_stick": _vec_of(_range(0.0, 1e4)),
        "threshold_stick_velocity": _vec_of(_range(0.0, 1e4, exclusive_lo=True)),
        "contact_fraction": _range(0.0, 1.0, exclusive_lo=True),
        "free_motion": _table({"q_d": _vec_of(_angle), "omega": _range(0.0, 1e4, exclusive_lo=True)},
                              ("q_d", "omega")),
        "switch": _table({"enabled": {"type": "boolean"}, "v_threshold": _range(0.0, 100.0, exclusive_lo=True),
                          "dwell": _range(0.0, 1e4)}),
        "hybrid": _table({k: _gain for k in ("K_Ps", "K_Is", "K_Pf", "K_If")} | {
            "f_d": _range(-1e4, 1e4), "s_amplitude": _speed, "s_frequency": _range(0.0, 1e3)}),
        **reaction_config.SCHEMA,
    }, ("sample_time", "K", "threshold", "free_motion")),
    "identify": _table({  # cosim identify: defaults in cosim.defaults
        "harmonics": {"type": "integer", "minimum": 1, "maximum": 20},
        "base_frequency": _range(0.0, 10.0, exclusive_lo=True),      # Hz
        "duration": _range(0.0, 3600.0, exclusive_lo=True),          # s
        "validation_duration": _range(0.0, 3600.0, exclusive_lo=True),  # s
        "q_range": _range(0.0, 10.0, exclusive_lo=True),             # rad
        "q_min": _vec_of(_angle), "q_max": _vec_of(_angle),          # rad, per joint
        "speed_limit": _range(0.0, 100.0, exclusive_lo=True),        # rad/s
        "torque_limit": _range(0.0, 1e4, exclusive_lo=True),         # N m
        "limit_fraction": _range(0.0, 1.0, exclusive_lo=True),       # of a URDF arm's limits
        "iterations": {"type": "integer", "minimum": 0, "maximum": 10000},  # of the excitation's optimiser
        "cutoff": _range(0.0, 500.0, exclusive_lo=True),             # Hz
        "window": _range(0.0, 10.0, exclusive_lo=True),              # s
        "margin": _range(1.0, 100.0),
        "seed": {"type": "integer", "minimum": 0},
    }),
}, ("name", "stop_time", "plant", "controller"))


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
    robot: ArmParameters | SpatialParameters
    plant_parameters: dict
    controller: ControllerConfig
    obstacles: list[dict]
    torque_noise: float = 0.0
    seed: int = 0
    raw: dict = field(default_factory=dict, repr=False)
    engine: str = DEFAULT_ENGINE

    @property
    def sample_time(self) -> float:
        """Controller sample time and communication step, s."""
        return self.controller.Ts


def _plant_parameters(robot: ArmParameters | SpatialParameters, plant: dict, obstacles: list[dict]) -> dict:
    """FMU parameters, named as the native plant's (one contract, both engines, joint friction included): a
    planar arm's numbers (both engines take them), a spatial arm's come with the MuJoCo plant's model (built
    from the robot file); a 3-D centre sets ``center_z``.
    Friction, payload and an obstacle's ``t_end`` are passed only when the scenario sets them."""
    out = {}
    if isinstance(robot, ArmParameters):
        for i, link in enumerate(robot.links, start=1):
            out.update({f"m[{i}]": link.m, f"l[{i}]": link.l, f"I[{i}]": link.I, f"h[{i}]": link.h})
        out["g0"] = robot.g0
    for key in ("q_start", "dq_start", "encoder_resolution", "friction_viscous", "friction_coulomb"):
        for i, v in enumerate(plant.get(key, []), start=1):
            out[f"{key}[{i}]"] = float(v)
    for key in ("integration_step", "friction_velocity", "payload"):
        if key in plant:
            out[key] = float(plant[key])
    for k in range(1, MAX_OBSTACLES + 1):
        ob = obstacles[k - 1] if k <= len(obstacles) else None
        out[f"obstacle[{k}].radius"] = float(ob["radius"]) if ob else 0.0
        if ob:
            for axis, value in zip("xyz", ob["center"], strict=False):
                out[f"obstacle[{k}].center_{axis}"] = float(value)
            out[f"obstacle[{k}].stiffness"] = float(ob["stiffness"])
            out[f"obstacle[{k}].damping"] = float(ob.get("damping", 0.0))
            if "t_end" in ob:
                out[f"obstacle[{k}].t_end"] = float(ob["t_end"])
    return out


def _contact_points(robot: ArmParameters | SpatialParameters, data: dict) -> list[float] | None:
    """The point law's contact point of every link: each link's tip, the scenario's point on its link."""
    given = data["controller"].get("contact_point")
    if given is None:
        return None
    points = list(structs(robot.name).sizes.contact_point)
    k = given["link"]
    points[3 * (k - 1):3 * k] = map(float, given["offset"])
    return points


def _model_robot(robot: ArmParameters | SpatialParameters, data: dict,
                 source: str | None) -> ArmParameters | SpatialParameters:
    """The controller's model before mismatch: ``controller.robot`` (same robot and joints, other values) or the
    plant's."""
    if "robot" not in data["controller"]:
        return robot
    try:
        model = load_robot(_robot_reference(data["controller"]["robot"], source))
    except ParameterError as exc:
        raise ScenarioError("controller.robot", f"cannot be loaded: {exc}", source) from None
    same = getattr(model, "joint_names", None) == getattr(robot, "joint_names", None)
    if type(model) is not type(robot) or model.name != robot.name or model.n != robot.n or not same:
        raise ScenarioError("controller.robot", f"must describe the plant's robot {robot.name} ({robot.n} joints) "
                            f"with other values, got {getattr(model, 'name', model)}", source)
    return model


def _friction_vector(model: ArmParameters | SpatialParameters) -> list[float] | None:
    """The controller model's joint friction ``[b_i, c_i, v_s]``, None when its robot file has none."""
    friction = getattr(model, "friction", None)
    return friction.vector() if friction else None


def _controller(robot: ArmParameters | SpatialParameters, data: dict, reaction: ReactionConfig,
                source: str | None = None) -> ControllerConfig:
    c = data["controller"]

    def get(key: str):
        return default(data, f"controller.{key}")

    model = _model_robot(robot, data, source).scaled(float(get("mass_scale")), float(get("inertia_scale")))
    fm = c["free_motion"]
    w = float(fm["omega"])
    return ControllerConfig(
        theta=model.vector(), Ts=float(c["sample_time"]), K=[float(k) for k in c["K"]],
        threshold=float(c["threshold"]), q_d=[float(v) for v in fm["q_d"]], Kp=[w * w] * robot.n,
        Kd=[2 * w] * robot.n, v_threshold=float(get("switch.v_threshold")), dwell=float(get("switch.dwell")),
        f_d=float(get("hybrid.f_d")), s_amplitude=float(get("hybrid.s_amplitude")),
        s_frequency=float(get("hybrid.s_frequency")),
        gains=[float(get(f"hybrid.{k}")) for k in ("K_Ps", "K_Is", "K_Pf", "K_If")],
        observer_omega=float(get("observer_omega")), estimator=get("estimator"),
        contact_model=get("contact_model"), enable_hybrid=reaction_config.enable_hybrid(data),
        v_max=float(get("v_max")), max_missed=int(get("max_missed")), robot=robot.name,
        contact_point=_contact_points(robot, data),
        reaction=reaction,
        thresholds=_floats(c.get("thresholds")), friction=_friction_vector(model),
        threshold_mode=get("threshold_mode"), threshold_velocity=_floats(c.get("threshold_velocity")),
        threshold_torque=_floats(c.get("threshold_torque")), contact_fraction=float(get("contact_fraction")),
        threshold_stick=_floats(c.get("threshold_stick")),
        threshold_stick_velocity=_floats(c.get("threshold_stick_velocity")),
    )


def _floats(values) -> list[float] | None:
    return None if values is None else [float(v) for v in values]


def _check_consistency(data: dict, source: str | None) -> None:
    c = data["controller"]
    Ts = c["sample_time"]
    m = default(data, "controller.max_missed")
    for i, k in enumerate(c["K"]):
        if k * (m + 1) * Ts >= 2:
            raise ScenarioError(f"controller.K[{i}]", f"must satisfy K*(max_missed + 1)*sample_time < 2 for a "
                                f"stable discrete residual over the longest bridged gap, got {k}*({m} + 1)*{Ts} = "
                                f"{k * (m + 1) * Ts:g} (lower K or controller.max_missed)", source)
    v_max = default(data, "controller.v_max")
    quantum = max(data["plant"].get("encoder_resolution", [0.0]))
    if v_max * Ts <= 2 * quantum:
        raise ScenarioError("controller.v_max", f"must exceed twice the encoder resolution per sample: "
                            f"v_max*sample_time = {v_max}*{Ts} = {v_max * Ts:g} rad <= 2*{quantum:g} rad", source)
    step = default(data, "plant.integration_step")
    if step > Ts:
        raise ScenarioError("plant.integration_step", f"must be <= controller.sample_time ({Ts}), got {step}",
                            source)
    if data["stop_time"] < Ts:
        raise ScenarioError("stop_time", f"must be >= controller.sample_time ({Ts})", source)


#: Scenario keys that hold one value per joint.
PER_JOINT = ("plant.q_start", "plant.dq_start", "plant.encoder_resolution", "plant.friction_viscous",
             "plant.friction_coulomb", "identify.q_min", "identify.q_max", "controller.K", "controller.thresholds",
             "controller.threshold_velocity", "controller.threshold_torque", "controller.threshold_stick",
             "controller.threshold_stick_velocity",
             "controller.free_motion.q_d")


def _check_joint_counts(robot: ArmParameters, data: dict, robot_file: str, source: str | None) -> None:
    for key in PER_JOINT:
        node = data
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if node is not None and len(node) != robot.n:
            raise ScenarioError(key, f"has {len(node)} values but the robot {robot_file} has {robot.n} joints",
                                source)


def _check_mujoco_keys(data: dict, source: str | None) -> None:
    """Keys of the native plant the MuJoCo plant has no counterpart for: refused, not ignored."""
    if "friction_velocity" in data["plant"]:
        raise ScenarioError("plant.friction_velocity", "is the native plant's Coulomb smoothing; the mujoco engine's "
                            "frictionloss is a dry-friction constraint without one: leave it out", source)
    for i, ob in enumerate(data["plant"].get("obstacles", [])):
        if "t_end" in ob:
            raise ScenarioError(f"plant.obstacles[{i}].t_end", "obstacles that vanish are a native-plant feature; "
                                "the mujoco engine keeps every obstacle for the whole run", source)


def _check_robot_fit(robot: ArmParameters | SpatialParameters, data: dict, robot_file: str,
                     source: str | None) -> None:
    """The engine models the robot, obstacle centres are points of its space, the contact point is on a link."""
    spatial = isinstance(robot, SpatialParameters)
    engine = default(data, "plant.engine")
    if spatial and engine == DEFAULT_ENGINE:
        raise ScenarioError("plant.engine", f"is '{engine}' (the default), whose plant models planar arms only, but "
                            f"the robot {robot_file} is spatial: set plant.engine = \"mujoco\"", source)
    if engine == "mujoco":
        _check_mujoco_keys(data, source)
    dims = 3 if spatial else 2
    for i, ob in enumerate(data["plant"].get("obstacles", [])):
        if len(ob["center"]) != dims:
            raise ScenarioError(f"plant.obstacles[{i}].center", f"has {len(ob['center'])} values but the robot "
                                f"{robot_file} is {'spatial' if spatial else 'planar'}: give {dims} (m)", source)
    point, model = data["controller"].get("contact_point"), default(data, "controller.contact_model")
    if (point is not None) != (model == "point"):
        raise ScenarioError("controller.contact_point", "must be given exactly when controller.contact_model = "
                            f"\"point\" (contact_model is '{model}')", source)
    if point is not None and point["link"] > robot.n:
        raise ScenarioError("controller.contact_point.link", f"is {point['link']} but the robot {robot_file} has "
                            f"{robot.n} links", source)


def _check_obstacles(robot: ArmParameters | SpatialParameters, plant: dict, source: str | None) -> None:
    q_start = plant.get("q_start", [0.0] * robot.n)
    for i, ob in enumerate(plant.get("obstacles", [])):
        fault = obstacle_fault(robot, q_start, ob)
        if fault:
            raise ScenarioError(f"plant.obstacles[{i}]", fault, source)


def from_mapping(data: dict, source: str | None = None) -> Scenario:
    """Validate a parsed scenario mapping and build the :class:`Scenario`."""
    data = copy.deepcopy(data)
    check_schema(data, SCHEMA, source, "scenario")
    _check_consistency(data, source)
    try:
        robot = load_robot(_robot_reference(data.get("robot", DEFAULT_ROBOT), source))
    except ParameterError as exc:
        raise ScenarioError("robot", f"cannot be loaded: {exc}", source) from None
    plant = data["plant"]
    robot_file = str(robot_path(_robot_reference(data.get("robot", DEFAULT_ROBOT), source)))
    _check_joint_counts(robot, data, robot_file, source)
    _check_robot_fit(robot, data, robot_file, source)
    _check_obstacles(robot, plant, source)
    obstacles = plant.get("obstacles", [])
    reaction = reaction_config.reaction_config(data, robot.n, source)
    try:
        controller = _controller(robot, data, reaction, source)
        controller.to_struct()  # sizes of the library's parameter struct
    except ScenarioError:
        raise
    except ValueError as exc:  # the robot file does not fit the controller library that was built
        raise ScenarioError("robot", f"'{data.get('robot', DEFAULT_ROBOT)}' does not fit the built controller "
                            f"library: {exc}", source) from None
    return Scenario(
        name=data["name"], source=source or "<mapping>", stop_time=float(data["stop_time"]), robot=robot,
        plant_parameters=_plant_parameters(robot, plant, obstacles),
        controller=controller, obstacles=obstacles, torque_noise=float(default(data, "plant.torque_noise")),
        seed=int(default(data, "seed")), raw=data, engine=default(data, "plant.engine"),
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
    if path.is_dir():
        raise ScenarioError("scenario", "is a folder, not a scenario file", str(path))
    if not path.exists():
        bundled = ", ".join(sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml")))
        raise ScenarioError("scenario", f"'{name_or_path}' is neither a file nor a bundled scenario ({bundled})")
    try:
        data = read_toml(path)
    except ParameterError as exc:
        raise ScenarioError(exc.field, exc.rule, str(path)) from None
    from .identify.cache import identified_mapping  # identifies first when controller.model = "identified"

    return from_mapping(identified_mapping(data, str(path)), str(path))
