"""The MuJoCo plant FMU's variable list: the native plant's naming contract, generalised to n joints and 3D.

Inputs ``tau[1..n]``; outputs ``q_meas[i]`` (encoder readings), ``q[i]``, ``dq[i]``,
``tau_contact[i]`` (J_c^T F over MuJoCo's active contacts), ``contact.active``, ``contact.link``,
``contact.force``, ``contact.x/y/z``, ``contact.angle`` and ``energy``, named as the native
plant's (:mod:`cosim.plant.variables`) so the master (:func:`cosim.master.required_inputs`,
:func:`cosim.master.verify_outputs`) drives either plant unchanged. Parameters: those of the
native plant where it has them (a planar arm's ``m[i]``, ``l[i]``, ``I[i]``, ``h[i]``, ``g0``,
``q_start[i]``, ``dq_start[i]``, ``encoder_resolution[i]``, ``integration_step`` and the
obstacles' ``center_x/y``, ``radius``, ``stiffness``, ``damping``: a scenario written for the
native plant runs on this one as it is), and MuJoCo's own: obstacle shape (sphere, capsule,
box), ``center_z``, orientation, half sizes, friction; the joints' friction under the native
plant's names ``friction_viscous[i]`` and ``friction_coulomb[i]``, which the FMU writes into
MuJoCo's joint ``damping`` and ``frictionloss`` (the latter a dry-friction constraint, not the
native plant's smooth ``c tanh(dq / v_s)``: README, MuJoCo plant), a ``payload`` point mass at
the tip, the links' capsule radius, the contact impedance and the integrator.
"""

from __future__ import annotations

from functools import cache

from codegen.robot_file import load_robot
from cosim.defaults import DEFAULTS
from symbolic.parameters import FIELDS as LINK_FIELDS
from symbolic.parameters import ArmParameters

from .mjcf import LINK_RADIUS, MAX_OBSTACLES
from .variables import _LINK, Variable, output_rows, table

__all__ = ["INTEGRATORS", "SHAPES", "variables"]

#: Obstacle shapes: ``obstacle[k].shape`` value -> name (MuJoCo geom type).
SHAPES = {0: "sphere", 1: "capsule", 2: "box"}
#: ``integrator`` value -> MuJoCo integrator (mjtIntegrator).
INTEGRATORS = {0: "Euler", 1: "RK4", 2: "implicit", 3: "implicitfast"}
#: Start value of ``contact_impedance``, MuJoCo's solimp d (dmin = dmax) of every contact:
#: MuJoCo's smallest (mjMINIMP), so the contact force is the spring-damper K_c depth + D_c rate
#: to within O(d A / w) (mujoco.c, contact_solref; README, contact laws); near 1 the contact
#: is a stiff constraint with a slow reference spring instead.
CONTACT_IMPEDANCE = 1e-4

_OBSTACLE = {  # field: (type, unit, description, rule), in the FMU's order
    "shape": ("Integer", "", "shape of obstacle {k}: 0 sphere, 1 capsule (axis: local z), 2 box", "none"),
    "center_x": ("Real", "m", "x of the centre of obstacle {k}", "finite"),
    "center_y": ("Real", "m", "y of the centre of obstacle {k}", "finite"),
    "center_z": ("Real", "m", "z of the centre of obstacle {k}", "finite"),
    "rotation_x": ("Real", "rad", "x of the rotation vector of obstacle {k}'s frame", "finite"),
    "rotation_y": ("Real", "rad", "y of the rotation vector of obstacle {k}'s frame", "finite"),
    "rotation_z": ("Real", "rad", "z of the rotation vector of obstacle {k}'s frame", "finite"),
    "radius": ("Real", "m", "radius of obstacle {k} (sphere, capsule; 0: absent)", "nonnegative"),
    "half_size_x": ("Real", "m", "half size along local x of obstacle {k} (box; > 0: present)", "nonnegative"),
    "half_size_y": ("Real", "m", "half size along local y of obstacle {k} (box)", "nonnegative"),
    "half_size_z": ("Real", "m", "half size along local z of obstacle {k} (box; capsule: half length)",
                    "nonnegative"),
    "stiffness": ("Real", "N/m", "contact stiffness K_c of obstacle {k} (static, normal)", "nonnegative"),
    "damping": ("Real", "N.s/m", "contact damping D_c of obstacle {k}", "nonnegative"),
    "friction": ("Real", "", "Coulomb friction coefficient of obstacle {k} (0: frictionless)", "nonnegative"),
}


@cache
def variables(robot: str) -> tuple[Variable, ...]:
    """All variables of ``robot``'s MuJoCo plant FMU in value-reference order (``time`` is 0)."""
    params = load_robot(robot)
    n, planar = params.n, isinstance(params, ArmParameters)
    starts: dict = {"g0": params.g0}
    rows: list[tuple] = [("time", "Real", "independent", "s", "simulation time", "none")]

    def vector(name, unit, description, causality="output", rule="none", kind="Real", start=None):
        rows.extend((f"{name}[{i}]", kind, causality, unit, description.format(i=i), rule) for i in range(1, n + 1))
        if start is not None:
            starts.update({f"{name}[{i}]": start for i in range(1, n + 1)})

    if planar:
        for f in LINK_FIELDS:
            vector(f, *_LINK[f][:2], causality="parameter", rule=_LINK[f][2])
            starts.update({f"{f}[{i}]": getattr(link, f) for i, link in enumerate(params.links, 1)})
    down = "-y" if planar else "-z of the base"
    rows.append(("g0", "Real", "parameter", "m/s2", f"gravity acceleration along {down}", "finite"))
    for k in range(1, MAX_OBSTACLES + 1):
        for f, (kind, unit, description, rule) in _OBSTACLE.items():
            rows.append((f"obstacle[{k}].{f}", kind, "parameter", unit, description.format(k=k), rule))
            starts[f"obstacle[{k}].{f}"] = 0 if kind == "Integer" else 0.0
    vector("encoder_resolution", "rad", "encoder resolution of joint {i} (0: no quantisation)", "parameter",
           "nonnegative", start=0.0)
    vector("q_start", "rad", "initial angle of joint {i}", "parameter", "finite", start=0.0)
    vector("dq_start", "rad/s", "initial velocity of joint {i}", "parameter", "finite", start=0.0)
    vector("friction_viscous", "N.m.s/rad", "viscous friction of joint {i} (MuJoCo joint damping)", "parameter",
           "nonnegative", start=0.0)
    vector("friction_coulomb", "N.m", "Coulomb friction of joint {i} (MuJoCo frictionloss, dry)", "parameter",
           "nonnegative", start=0.0)
    rows += [
        ("payload", "Real", "parameter", "kg", "point mass at the tip", "nonnegative"),
        ("link_radius", "Real", "parameter", "m", "radius of the links' collision capsules", "positive"),
        ("contact_impedance", "Real", "parameter", "", "MuJoCo solimp d of every contact, in (0, 1)", "positive"),
        ("integration_step", "Real", "parameter", "s", "MuJoCo timestep inside doStep", "positive"),
        ("integrator", "Integer", "parameter", "", "0 Euler, 1 RK4, 2 implicit, 3 implicitfast", "none"),
    ]
    starts |= {"payload": 0.0, "contact_impedance": CONTACT_IMPEDANCE,
               "link_radius": LINK_RADIUS["planar" if planar else "spatial"],
               "integration_step": DEFAULTS["plant.integration_step"], "integrator": 1}
    vector("tau", "N.m", "commanded torque of joint {i}", "input", "finite", start=0.0)
    return table(rows + output_rows(n, "xyz"), starts)
