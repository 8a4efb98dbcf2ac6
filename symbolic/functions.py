"""Named CasADi functions of one arm: the single list that code generation and tests share.

Three groups, each generated into one C file by :mod:`codegen.generate`:

* ``dynamics`` - the contract functions with the robot's parameters baked in
  (``<name>_mass_matrix(q)->M`` ...): the model's public interface in the generated C,
  for users who want the model alone;
* ``model`` - the plant's terms with the parameter vector ``theta`` as an input
  (forward dynamics, contact with one obstacle, energy), used by the plant FMU;
* ``laws`` - one sample of each controller law with ``theta`` as an input, used by the
  controller library (so model mismatch is a run-time choice).
"""

from __future__ import annotations

import casadi as ca

from . import laws
from .arm import PlanarArm
from .contact import OBSTACLE_FIELDS, link_contacts
from .identification import identify_any
from .parameters import ArmParameters

__all__ = ["GROUPS", "build"]

GROUPS = ("dynamics", "model", "laws")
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


def _model(arm: PlanarArm, prefix: str) -> list[ca.Function]:
    q, dq, tau, th = arm.q, arm.dq, arm.tau, arm.theta
    obstacle = ca.SX.sym("obstacle", len(OBSTACLE_FIELDS))
    contact = link_contacts(arm, obstacle)
    return [
        _fn(f"{prefix}_plant_ddq", {"q": q, "dq": dq, "tau": tau, "theta": th}, {"ddq": arm.forward_dynamics()}),
        _fn(f"{prefix}_contact", {"q": q, "dq": dq, "theta": th, "obstacle": obstacle}, contact),
        _fn(f"{prefix}_energy", {"q": q, "dq": dq, "theta": th}, {"E": arm.energy}),
        _fn(f"{prefix}_point", {"q": q, "theta": th},
            {"joints": ca.horzcat(*[arm.joint(k) for k in range(1, arm.n + 2)])}),
    ]


def _laws(arm: PlanarArm, prefix: str) -> list[ca.Function]:
    n, th = arm.n, arm.theta
    sym = ca.SX.sym
    q, v, q_hat, v_hat, q_meas = sym("q", n), sym("v", n), sym("q_hat", n), sym("v_hat", n), sym("q_meas", n)
    tau, r, integ, K = sym("tau", n), sym("r", n), sym("integral", n), sym("K", n)
    omega, Ts, thr = sym("omega"), sym("Ts"), sym("threshold")
    q_d, dq_d, ddq_d, Kp, Kd = sym("q_d", n), sym("dq_d", n), sym("ddq_d", n), sym("Kp", n), sym("Kd", n)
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
    for model in ("internal", "tip"):
        est = arm.bind(ca.vertcat(*identify_any(arm, r, thr, model)), q=q)
        out.append(_fn(f"{prefix}_identify_{model}", {"q": q, "r": r, "threshold": thr, "theta": th},
                       {"estimate": est}))
    return out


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
    arm = PlanarArm(params.n)
    return {
        "dynamics": _dynamics(arm, prefix, params.vector()),
        "model": _model(arm, prefix),
        "laws": _laws(arm, prefix),
    }
