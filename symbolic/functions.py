"""Named CasADi functions of one arm: the single list that code generation and tests share.

Three groups, each generated into one C file by :mod:`codegen.generate`:

* ``dynamics`` - the contract functions with the robot's parameters baked in
  (``<name>_mass_matrix(q)->M`` ...): the model's public interface in the generated C,
  for users who want the model alone;
* ``model`` - the plant's terms with the parameter vector ``theta`` as an input
  (forward dynamics with joint friction and a payload at the tip, contact with one
  obstacle, energy, and one RK4 substep of all of it), used by the planar plant FMU
  (planar arms only: a spatial arm's plant is a physics engine's, not ours);
* ``laws`` - one sample of each controller law with ``theta`` as an input, used by the
  controller library (so model mismatch is a run-time choice).

The same laws serve a planar arm (:class:`symbolic.arm.PlanarArm`) and a spatial arm from
a URDF (:class:`symbolic.spatial.SpatialArm`): they need only the joint-space terms. What
differs is the Sect. III contact estimate: the planar ``internal`` and ``tip`` models, or on
a spatial arm the Cartesian force at the tip of the isolated link
(:mod:`symbolic.spatial_identification`), all with one signature; a spatial arm also gets
``<name>_identify_point``, the same estimate at a contact point per link given as an input
(a scenario that knows where its obstacle strikes the arm).
"""

from __future__ import annotations

import casadi as ca

from . import laws, reactions
from .arm import PlanarArm
from .contact import OBSTACLE_FIELDS, link_contacts
from .friction import friction_size, friction_torque
from .identification import identify_any, isolated_link
from .parameters import ArmParameters
from .payload import LoadedPlanarArm
from .spatial_parameters import SpatialParameters

__all__ = ["GROUPS", "build", "link_tips", "model_of"]

GROUPS = ("dynamics", "model", "laws", "scene")
_OPTS = {"cse": True}


def _fn(name, inputs: dict, outputs: dict) -> ca.Function:
    return ca.Function(name, list(inputs.values()), list(outputs.values()), list(inputs), list(outputs), _OPTS)


def _dynamics(arm: PlanarArm, prefix: str, theta0) -> list[ca.Function]:
    q, dq, tau = arm.q, arm.dq, arm.tau

    def baked(expr):
        return arm.bind(expr, theta=ca.DM(theta0))

    return [
        _fn(f"{prefix}_mass_matrix", {"q": q}, {"M": baked(arm.M)}),
        _fn(f"{prefix}_coriolis", {"q": q, "dq": dq}, {"c": baked(arm.c)}),
        _fn(f"{prefix}_gravity", {"q": q}, {"g": baked(arm.g)}),
        _fn(f"{prefix}_alpha", {"q": q, "dq": dq}, {"alpha": baked(arm.alpha)}),
        _fn(f"{prefix}_momentum", {"q": q, "dq": dq}, {"p": baked(arm.p)}),
        _fn(f"{prefix}_forward_dynamics", {"q": q, "dq": dq, "tau": tau}, {"ddq": baked(arm.forward_dynamics())}),
    ]


def _model(arm: LoadedPlanarArm, prefix: str) -> list[ca.Function]:
    q, dq, tau, th, payload = arm.q, arm.dq, arm.tau, arm.theta, arm.payload
    obstacle = ca.SX.sym("obstacle", len(OBSTACLE_FIELDS))
    friction = ca.SX.sym("friction", friction_size(arm.n))
    contact = link_contacts(arm, obstacle)
    ddq = arm.forward_dynamics(tau - friction_torque(dq, friction))
    plant_ddq = _fn(f"{prefix}_plant_ddq", {"q": q, "dq": dq, "tau": tau, "theta": th, "friction": friction,
                                            "payload": payload}, {"ddq": ddq})
    contact_fn = _fn(f"{prefix}_contact", {"q": q, "dq": dq, "theta": th, "obstacle": obstacle}, contact)
    return [
        plant_ddq,
        contact_fn,
        _rk4(prefix, plant_ddq, contact_fn),
        _fn(f"{prefix}_energy", {"q": q, "dq": dq, "theta": th, "payload": payload}, {"E": arm.energy}),
        _fn(f"{prefix}_point", {"q": q, "theta": th},
            {"joints": ca.horzcat(*[arm.joint(k) for k in range(1, arm.n + 2)])}),
    ]


def _rk4(prefix: str, plant_ddq: ca.Function, contact: ca.Function) -> ca.Function:
    """``<prefix>_rk4``: one classical RK4 substep of h seconds of x = [q, dq] under eq. (1) with the
    torque tau plus the contact torque of eq. (2) of one obstacle (its radius 0: none), the plant's
    whole substep as one function (its stages share the parameter terms and each stage's sin/cos
    between the contact and the dynamics). The same operations in the same order as the plant's
    per-stage calls of ``plant_ddq`` and ``contact`` (cosim/plant/c/model.c)."""
    n = plant_ddq.size1_in(0)
    x, h = ca.SX.sym("x", 2 * n), ca.SX.sym("h")
    ins = {name: ca.SX.sym(name, plant_ddq.sparsity_in(name)) for name in ("tau", "theta", "friction", "payload")}
    obstacle = ca.SX.sym("obstacle", contact.sparsity_in("obstacle"))

    def rate(xs):
        q, dq = xs[:n], xs[n:]
        tau_c = contact(q=q, dq=dq, theta=ins["theta"], obstacle=obstacle)["tau_c"]
        ddq = plant_ddq(q=q, dq=dq, tau=ins["tau"] + tau_c, theta=ins["theta"], friction=ins["friction"],
                        payload=ins["payload"])["ddq"]
        return ca.vertcat(dq, ddq)

    k1 = rate(x)
    k2 = rate(x + 0.5 * h * k1)
    k3 = rate(x + 0.5 * h * k2)
    k4 = rate(x + h * k3)
    x_next = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return _fn(f"{prefix}_rk4", {"x": x, **ins, "obstacle": obstacle, "h": h}, {"x_next": x_next})


def _laws(arm: PlanarArm, prefix: str) -> list[ca.Function]:
    n, th = arm.n, arm.theta
    sym = ca.SX.sym
    q, v, q_hat, v_hat, q_meas = sym("q", n), sym("v", n), sym("q_hat", n), sym("v_hat", n), sym("q_meas", n)
    tau, r, integ, K = sym("tau", n), sym("r", n), sym("integral", n), sym("K", n)
    omega, Ts, thr = sym("omega"), sym("Ts"), sym("threshold", n)
    q_d, dq_d, ddq_d, Kp, Kd = sym("q_d", n), sym("dq_d", n), sym("ddq_d", n), sym("Kp", n), sym("Kd", n)
    friction, thr0, coef_v, coef_t = sym("friction", friction_size(n)), sym("threshold0", n), sym("a", n), sym("b", n)
    coef_s, v_w = sym("stick", n), sym("stick_velocity", n)
    obs = laws.velocity_observer(arm, q_meas, q_hat, v_hat, tau, r, omega, Ts)
    res = laws.residual_step(arm, q, v, tau, r, integ, K, Ts)
    out = [
        _fn(f"{prefix}_velocity_observer",
            {"q_meas": q_meas, "q_hat": q_hat, "v_hat": v_hat, "tau": tau, "r": r, "omega": omega, "Ts": Ts,
             "theta": th},
            {"q_hat_next": obs[0], "v_hat_next": obs[1]}),
        _fn(f"{prefix}_residual_step",
            {"q": q, "v": v, "tau_prev": tau, "r_prev": r, "integral": integ, "K": K, "Ts": Ts, "theta": th},
            {"integral_next": res[0], "r": res[1]}),
        _fn(f"{prefix}_isolated_link", {"r": r, "threshold": thr}, {"link": isolated_link(r, thr)}),
        _fn(f"{prefix}_friction", {"dq": v, "friction": friction}, {"tau_f": friction_torque(v, friction)}),
        _fn(f"{prefix}_threshold",
            {"q": q, "v": v, "tau": tau, "theta": th, "threshold0": thr0, "coef_velocity": coef_v,
             "coef_torque": coef_t, "coef_stick": coef_s, "stick_velocity": v_w},
            {"threshold": laws.dynamic_threshold(arm, q, v, tau, thr0, coef_v, coef_t, coef_s, v_w)}),
        _fn(f"{prefix}_momentum_theta", {"q": q, "v": v, "theta": th}, {"p": arm.bind(arm.p, q=q, dq=v)}),
        _fn(f"{prefix}_computed_torque",
            {"q": q, "v": v, "q_d": q_d, "dq_d": dq_d, "ddq_d": ddq_d, "Kp": Kp, "Kd": Kd, "theta": th},
            {"tau": laws.computed_torque(arm, q, v, q_d, dq_d, ddq_d, Kp, Kd)}),
    ]
    if n >= 2:
        s_d, ds_d, f_d, xi, gains = sym("s_d", n - 1), sym("ds_d", n - 1), sym("f_d"), sym("xi", n), sym("gains", 4)
        hyb = laws.hybrid_torque(arm, q, v, r, s_d, ds_d, f_d, xi, gains, Ts)
        out.append(_fn(f"{prefix}_hybrid_torque",
                       {"q": q, "v": v, "r": r, "s_d": s_d, "ds_d": ds_d, "f_d": f_d, "xi": xi, "gains": gains,
                        "Ts": Ts, "theta": th},
                       dict(zip(("tau", "s", "f", "xi_next"), hyb, strict=True))))
    for model, estimate in _estimates(arm, r, thr).items():
        out.append(_fn(f"{prefix}_identify_{model}", {"q": q, "r": r, "threshold": thr, "theta": th},
                       {"estimate": arm.bind(ca.vertcat(*estimate), q=q)}))
    if not isinstance(arm, PlanarArm):
        out.append(_point_law(arm, prefix, q, r, thr))
    return out + reactions.reaction_functions(arm, prefix, _fn)


def _point_law(arm, prefix: str, q, r, threshold) -> ca.Function:
    """Sect. III at a contact point the caller knows: ``contact_point`` (3 x n, m) holds one point per link,
    column k-1 in link k's frame; the law isolates the link (eq. 8) and estimates F at that link's point."""
    from .spatial_identification import identify_any_point

    points = ca.SX.sym("contact_point", 3, arm.n)
    estimate = identify_any_point(arm, r, threshold, points)
    return _fn(f"{prefix}_identify_point",
               {"q": q, "r": r, "threshold": threshold, "theta": arm.theta, "contact_point": points},
               {"estimate": arm.bind(ca.vertcat(*estimate), q=q)})


def _estimates(arm, r, threshold) -> dict:
    """The contact estimates of Sect. III the arm supports, by model name (C: ``contact_model``)."""
    if not isinstance(arm, PlanarArm):
        from .spatial_identification import identify_any_point

        return {"tip": identify_any_point(arm, r, threshold, link_tips(arm))}
    return {model: identify_any(arm, r, threshold, model) for model in ("internal", "tip")}


def link_tips(arm) -> ca.DM:
    """3 x n: the tip of each link in its own frame (the next joint's origin; the chain's tip for link n)."""
    q0 = ca.DM.zeros(arm.n)
    cols = []
    for k in range(1, arm.n):
        H_k, H_next = (ca.Function("H", [arm.q], [arm.frame(j)])(q0) for j in (k, k + 1))
        cols.append(ca.mtimes(H_k[:3, :3].T, H_next[:3, 3] - H_k[:3, 3]))
    return ca.horzcat(*cols, arm.tip_offset())


def model_of(params: ArmParameters | SpatialParameters):
    """The symbolic model of the arm ``params`` describes: planar, or spatial from its URDF.

    adam-robotics is imported only for a spatial arm (it costs ~1 s of start-up).
    """
    if isinstance(params, SpatialParameters):
        from .spatial import SpatialArm

        return SpatialArm(params)
    return PlanarArm(params.n)


def build(params: ArmParameters, prefix: str | None = None) -> dict[str, list[ca.Function]]:
    """All named functions of the arm ``params`` describes, by group.

    Parameters
    ----------
    params : ArmParameters
        Robot whose values are baked into the ``dynamics`` group.
    prefix : str, optional
        C symbol prefix; defaults to ``params.name`` (``arm2r`` for the paper's arm).
    """
    prefix = prefix or params.name
    arm = model_of(params)
    groups = {"dynamics": _dynamics(arm, prefix, params.vector())}
    if isinstance(arm, PlanarArm):
        groups["model"] = _model(LoadedPlanarArm(arm.n), prefix)
    groups["laws"] = _laws(arm, prefix)
    from .scene_kinematics import scene_functions

    groups["scene"] = scene_functions(arm, prefix)  # the 3D topics of the run log (cosim/c/scene_rows.c)
    return groups
