"""The plant FMU's variable list: the single table its C header and both modelDescriptions come from.

Each scalar variable has a Modelica-style name (``tau[1]``, ``obstacle[2].radius``,
``contact.force``; this naming is a contract with the co-simulation master), a type, a
causality, a unit, a description, a validity rule and a value reference (its position in
:data:`VARIABLES`). The C struct member of a variable is its name with 0-based indices
(``obstacle[2].radius`` -> ``obstacle[1].radius``), so the generated struct mirrors the
names. There is one table per robot (one FMU per planar robot, its vectors sized by the robot's
joint count). Start values are not typed here: the robot's come from its robot file
(``codegen/robots/<name>.toml``); the plant settings are neutral (at rest, exact encoders,
obstacles absent, the default RK4 step): a co-simulation sets every parameter from its
scenario.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache

from codegen.robot_file import DEFAULT_ROBOT, load_robot
from cosim.defaults import DEFAULTS
from cosim.scenario import MAX_OBSTACLES
from symbolic.contact import OBSTACLE_FIELDS
from symbolic.parameters import FIELDS as LINK_FIELDS

__all__ = ["OBSTACLE_UNITS", "RULES", "Variable", "by_name", "n_joints", "n_obstacles", "output_rows", "table",
           "variables"]

#: Validity rules: C enumerator (``model.c`` checks it and words the message), modelDescription ``min``.
RULES = {
    "none": ("PLANT_RULE_NONE", None),
    "finite": ("PLANT_RULE_FINITE", None),
    "nonnegative": ("PLANT_RULE_NONNEGATIVE", "0"),
    "positive": ("PLANT_RULE_POSITIVE", "0"),
}

_LINK = {  # unit, description, rule of the robot parameters of symbolic.parameters.Link
    "m": ("kg", "mass of link {i}", "positive"),
    "l": ("m", "length of link {i}", "positive"),
    "I": ("kg.m2", "moment of inertia of link {i} about its centre of mass", "nonnegative"),
    "h": ("m", "distance of the centre of mass of link {i} from joint {i}", "finite"),
}

#: Unit, description and rule of each obstacle field, in the order of ``symbolic.contact``.
OBSTACLE_UNITS = {
    "center_x": ("m", "x of the centre of obstacle {k}", "finite"),
    "center_y": ("m", "y of the centre of obstacle {k}", "finite"),
    "radius": ("m", "radius of obstacle {k} (0: absent)", "nonnegative"),
    "stiffness": ("N/m", "contact stiffness K_c of obstacle {k}", "nonnegative"),
    "damping": ("N.s/m", "contact damping D_c of obstacle {k}", "nonnegative"),
}


@dataclass(frozen=True)
class Variable:
    """One scalar variable of the plant FMU.

    Attributes
    ----------
    name : str
        Modelica-style scalar name, 1-based indices.
    type : str
        ``Real``, ``Integer`` or ``Boolean`` (FMI 3: Float64, Int32, Boolean).
    causality : str
        ``independent``, ``parameter``, ``input`` or ``output``.
    unit, description : str
    start : float, int, bool or None
        Start value (None for outputs and the independent variable, which are calculated).
    rule : str
        Key of :data:`RULES`, checked on set (inputs) and when initialisation ends (parameters).
    vr : int
        Value reference.
    """

    name: str
    type: str
    causality: str
    unit: str
    description: str
    start: float | int | bool | None
    rule: str
    vr: int

    @property
    def c_field(self) -> str:
        """Member of the generated ``PlantValues`` struct, 0-based indices."""
        return re.sub(r"\[(\d+)\]", lambda m: f"[{int(m[1]) - 1}]", self.name)

    @property
    def variability(self) -> str:
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"

    @property
    def initial(self) -> str | None:
        """FMI ``initial`` attribute (inputs and the independent variable have none)."""
        return {"parameter": "exact", "output": "calculated"}.get(self.causality)


def n_joints(robot: str = DEFAULT_ROBOT) -> int:
    """Number of joints of the plant's robot."""
    return load_robot(robot).n


def n_obstacles() -> int:
    """Number of obstacle slots of the FMU (the scenario format's limit)."""
    return MAX_OBSTACLES


@cache
def variables(robot: str = DEFAULT_ROBOT) -> tuple[Variable, ...]:
    """All variables of ``robot``'s plant FMU in value-reference order (``time`` is 0).

    Raises
    ------
    ValueError
        If a parameter has no start value.
    """
    params = load_robot(robot)
    n, n_obs = params.n, n_obstacles()
    starts = {f"{f}[{i}]": getattr(link, f) for f in LINK_FIELDS for i, link in enumerate(params.links, 1)}
    starts["g0"] = params.g0
    starts |= {f"{key}[{i}]": 0.0 for key in ("q_start", "dq_start", "encoder_resolution") for i in range(1, n + 1)}
    starts |= {f"obstacle[{k}].{f}": 0.0 for k in range(1, n_obs + 1) for f in OBSTACLE_FIELDS}
    starts["integration_step"] = DEFAULTS["plant.integration_step"]
    rows: list[tuple] = [("time", "Real", "independent", "s", "simulation time", "none")]

    def vector(name, unit, description, causality="output", rule="none", kind="Real"):
        rows.extend((f"{name}[{i}]", kind, causality, unit, description.format(i=i), rule) for i in range(1, n + 1))

    for f in LINK_FIELDS:
        vector(f, *_LINK[f][:2], causality="parameter", rule=_LINK[f][2])
    rows.append(("g0", "Real", "parameter", "m/s2", "gravity acceleration along -y", "finite"))
    for k in range(1, n_obs + 1):
        rows.extend((f"obstacle[{k}].{f}", "Real", "parameter", OBSTACLE_UNITS[f][0],
                     OBSTACLE_UNITS[f][1].format(k=k), OBSTACLE_UNITS[f][2]) for f in OBSTACLE_FIELDS)
    vector("encoder_resolution", "rad", "encoder resolution of joint {i} (0: no quantisation)", "parameter",
           "nonnegative")
    vector("q_start", "rad", "initial angle of joint {i}", "parameter", "finite")
    vector("dq_start", "rad/s", "initial velocity of joint {i}", "parameter", "finite")
    rows.append(("integration_step", "Real", "parameter", "s", "fixed RK4 step inside doStep", "positive"))
    vector("tau", "N.m", "commanded torque of joint {i}", "input", "finite")
    starts |= {f"tau[{i}]": 0.0 for i in range(1, n + 1)}
    return table(rows + output_rows(n), starts)


def output_rows(n: int, axes: str = "xy") -> list[tuple]:
    """The output rows of a plant FMU of ``n`` joints, either engine (the master's contract), in
    value-reference order: encoder readings, states, contact torque, the contact (its point along
    ``axes``), the energy."""
    vectors = (("q_meas", "rad", "encoder reading of joint {i}: round(q/res)*res"),
               ("q", "rad", "true angle of joint {i}"), ("dq", "rad/s", "true velocity of joint {i}"),
               ("tau_contact", "N.m", "true contact torque J_c^T F_c on joint {i}"))
    rows = [(f"{name}[{i}]", "Real", "output", unit, description.format(i=i), "none")
            for name, unit, description in vectors for i in range(1, n + 1)]
    rows += [
        ("contact.active", "Boolean", "output", "", "a link touches an obstacle", "none"),
        ("contact.link", "Integer", "output", "", "link in contact (0: none); the largest force if several", "none"),
        ("contact.force", "Real", "output", "N", "normal contact force magnitude", "none"),
        *((f"contact.{a}", "Real", "output", "m", f"{a} of the contact point", "none") for a in axes),
        ("contact.angle", "Real", "output", "rad", "atan2 of the contact point about the obstacle centre", "none"),
        ("energy", "Real", "output", "J", "kinetic plus potential energy of the arm", "none"),
    ]
    return rows


def table(rows: list[tuple], starts: dict) -> tuple[Variable, ...]:
    """Variables from ``(name, type, causality, unit, description, rule)`` rows in value-reference
    order and the start values of the parameters and inputs (name -> value; all used up).

    Raises
    ------
    ValueError
        If a parameter or input has no start value, or a start value no variable.
    """
    starts = dict(starts)
    out = []
    for vr, (name, kind, causality, unit, description, rule) in enumerate(rows):
        start = starts.pop(name, None) if causality in ("parameter", "input") else None
        if causality in ("parameter", "input") and start is None:
            raise ValueError(f"Variable {name} has no start value")
        out.append(Variable(name, kind, causality, unit, description, start, rule, vr))
    if starts:
        raise ValueError(f"start values {sorted(starts)} have no variable in the plant FMU")
    return tuple(out)


def by_name(robot: str = DEFAULT_ROBOT) -> dict[str, Variable]:
    """The variables of ``robot``'s plant keyed by name."""
    return {v.name: v for v in variables(robot)}
