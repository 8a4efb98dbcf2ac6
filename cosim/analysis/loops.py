"""The scenario's control loops: computed torque, the hybrid s and f loops of eqs. (16)-(17), the contact mode.

Free motion is computed torque, per joint ``omega^2/(s + omega)^2`` from ``q_d`` to ``q``.
In contact the law (15) makes ``ds/dt = u_s`` and ``f = u_f`` (eq. 16), closed by the PI
laws (17). The ideal s loop has the error dynamics ``s^2 + K_Ps s + K_Is``; with the
feed-forward ``ds_d/dt`` it tracks exactly. The f loop measures ``f = ||r||``, a filtered
copy of the contact torque, so its loop gain is ``L_f = C_f H`` with
``C_f = (K_Pf - 1) + K_If/s`` and ``H`` the residual filter, and ``f/f_d = (1 + C_f)/(1 + L_f)``;
with ``H = K/(s + K)`` the closed-loop characteristic polynomial is
``s^2 + K K_Pf s + K K_If`` instead of the ideal ``K_Pf s + K_If``. Both loops are also
formed in discrete time with the library's integrators (``xi += Ts e`` before use) and
its residual (:func:`cosim.analysis.filters.implemented_residual`). :func:`contact_mode`
linearises the computed-torque loop with the obstacle's spring at a contact configuration
(near 53 rad/s for the paper's arm and obstacle).
"""

from __future__ import annotations

import math
import warnings

import casadi as ca
import control as ct
import numpy as np

from .filters import HALF_POWER_DB, bandwidth

__all__ = ["HALF_POWER_DB", "computed_torque_loop", "contact_mode", "f_loop", "loop_figures", "s_loop"]



def _poles(sys) -> list:
    return [complex(p) for p in sys.poles()]


def _continuous_poles(sys) -> list:
    """Poles as continuous-time equivalents (``ln(z)/Ts`` for discrete systems), 1/s."""
    p = sys.poles()
    if sys.isdtime():
        p = np.log(p.astype(complex)) / sys.dt
    return [complex(x) for x in p]


def loop_figures(T, L=None, t_final: float = 20.0) -> dict:
    """Poles, bandwidth (rad/s), step figures and, given the loop gain ``L``, margins."""
    T = ct.minreal(T, verbose=False)
    cp = _continuous_poles(T)
    slowest = min(cp, key=lambda p: -p.real) if cp else 0j
    damping = min((-p.real / abs(p) for p in cp if abs(p) > 0), default=1.0)
    info = ct.step_info(T, T=np.arange(0, t_final, T.dt) if T.isdtime() else np.linspace(0, t_final, 4001))
    out = {
        "poles": [[p.real, p.imag] for p in _poles(T)],
        "poles_continuous_equivalent": [[p.real, p.imag] for p in cp],
        "min_damping": float(damping),
        "slowest_pole": [slowest.real, slowest.imag],
        "bandwidth_rad_s": bandwidth(T, HALF_POWER_DB),
        "step": {k: float(info[k]) for k in ("RiseTime", "SettlingTime", "Overshoot", "Peak", "SteadyStateValue")},
        "stable": bool(np.all(np.abs(T.poles()) < 1) if T.isdtime() else np.all(T.poles().real < 0)),
    }
    out["bandwidth_hz"] = out["bandwidth_rad_s"] / (2 * math.pi)
    if L is not None:
        with warnings.catch_warnings():
            # python-control announces its (more accurate) fallback to the 'frd' method
            warnings.filterwarnings("ignore", "stability_margins: Falling back", UserWarning)
            gm, pm, sm, wpc, wgc, wms = ct.stability_margins(L, returnall=False)
        out["margins"] = {"gain_margin": float(gm), "phase_margin_deg": float(pm), "stability_margin": float(sm),
                          "w_phase_crossover": float(wpc), "w_gain_crossover": float(wgc),
                          "w_stability_margin": float(wms)}
    return out


def computed_torque_loop(omega: float) -> ct.TransferFunction:
    """``omega^2/(s + omega)^2``: q_d to q under critically damped computed torque (rad/s)."""
    return ct.tf([omega**2], [1.0, 2 * omega, omega**2], inputs="q_d", outputs="q", name="computed_torque")


def s_loop(K_Ps: float, K_Is: float, Ts: float | None = None) -> dict:
    """The s loop of eqs. (16)-(17): plant ``1/s``, PI ``K_Ps + K_Is/s`` (no feed-forward).

    Returns ``{"T": closed loop s_d -> s, "L": loop gain, "S": sensitivity}``; discrete
    with the ZOH plant ``Ts/(z - 1)`` and the library's integral ``K_Is Ts z/(z - 1)``
    when ``Ts`` is given.
    """
    if Ts is None:
        P = ct.tf([1.0], [1.0, 0.0])
        C = ct.tf([K_Ps, K_Is], [1.0, 0.0])
    else:
        P = ct.tf([Ts], [1.0, -1.0], Ts)
        C = K_Ps + ct.tf([K_Is * Ts, 0.0], [1.0, -1.0], Ts)
    L = C * P
    return {"T": ct.feedback(L, 1), "L": L, "S": ct.feedback(1, L)}


def f_loop(K_Pf: float, K_If: float, H, Ts: float | None = None) -> dict:
    """The f loop of eqs. (16)-(17) with the residual ``H`` (continuous or discrete) as sensor.

    Returns ``{"T": f_d -> f, "L": C_f H, "C": C_f, "T_ideal": with H = 1}``.
    """
    if Ts is None:
        C = (K_Pf - 1) + ct.tf([K_If], [1.0, 0.0])
    else:
        C = (K_Pf - 1) + ct.tf([K_If * Ts, 0.0], [1.0, -1.0], Ts)
    L = C * H
    T = ct.minreal((1 + C) * ct.feedback(1, L), verbose=False)
    T_ideal = ct.minreal((1 + C) * ct.feedback(1, C), verbose=False)
    return {"T": T, "L": L, "C": C, "T_ideal": T_ideal}


def contact_mode(scenario, q, link_obstacle: int = 0) -> dict:
    """Least-damped mode of computed torque plus the obstacle's spring at configuration ``q``.

    ``M s^2 + M Kd s + M Kp + K_q`` with ``K_q = -d tau_c/d q`` (N m/rad) the joint-space
    stiffness of the compliant contact (from the CasADi contact model).

    Returns
    -------
    dict
        ``w_n`` (rad/s), ``zeta``, ``f_hz`` of the least-damped mode, ``K_q`` and ``M``.
    """
    from .linearize import _fn

    robot, c = scenario.robot, scenario.controller
    ob = scenario.obstacles[link_obstacle]
    obstacle = [*ob["center"], ob["radius"], ob["stiffness"], ob.get("damping", 0.0)]
    n = robot.n
    qs = ca.SX.sym("q", n)
    contact = _fn(robot, "contact")
    tau_c = contact(q=qs, dq=ca.DM.zeros(n), theta=ca.DM(robot.vector()), obstacle=ca.DM(obstacle))["tau_c"]
    Kq = -np.asarray(ca.Function("kq", [qs], [ca.jacobian(tau_c, qs)])(q))
    Mm = np.column_stack([np.asarray(_fn(robot, "momentum_theta")(q, ca.DM.eye(n)[:, j], robot.vector())).ravel()
                          for j in range(n)])
    Kp, Kd = np.diag(c.Kp), np.diag(c.Kd)
    Minv = np.linalg.inv(Mm)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-(Kp + Minv @ Kq), -Kd]])
    ev = np.linalg.eigvals(A)
    ev = ev[np.abs(ev) > 0]
    zeta = -ev.real / np.abs(ev)
    i = int(np.argmin(zeta + (np.abs(ev.imag) < 1e-12)))  # least damped oscillatory mode
    w_n = float(abs(ev[i]))
    return {"w_n": w_n, "f_hz": w_n / (2 * math.pi), "zeta": float(zeta[i]), "K_q": Kq.tolist(), "M": Mm.tolist(),
            "q": list(map(float, q))}
