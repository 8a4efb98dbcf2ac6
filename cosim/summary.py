"""The figures of merit of one run, computed from its columns alone.

Everything :func:`summarize` reports is defined here once: detection (first contact,
detection time and delay, false alarms, isolated link), the Sect. III contact estimate
against the plant's true contact, the switch time, and the hybrid phase (f and s
tracking, Cartesian normal force, contact-point excursion, contact kept). Pure numpy, no
I/O, so ``cosim run`` and ``cosim report RUN.mcap`` give the same numbers.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from symbolic.arm import PlanarArm
from symbolic.parameters import ArmParameters
from symbolic.spatial_parameters import SpatialParameters
from symbolic.vectorized import evaluate

__all__ = ["FALSE_ALARM_MEMORY", "HYBRID_SETTLE", "estimated_force", "joint_positions", "phase_times", "summarize",
           "true_contact_distance"]

#: Time after the switch before the hybrid phase is judged (s): the f integrator
#: (K_If = 0.1) and the s loop need a few seconds to settle from the switch transient.
HYBRID_SETTLE = 5.0


def _first(t: np.ndarray, mask: np.ndarray):
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else None


def phase_times(data) -> dict:
    """``t_detect`` and ``t_switch`` (s, None if never): the first rows in collision mode or later, in hybrid mode."""
    t, mode = data["t"], data["command.mode"]
    return {"t_detect": _first(t, mode >= 1), "t_switch": _first(t, mode == 2)}


@functools.cache
def _joints_function(n: int) -> ca.Function:
    """CasADi function (q, theta) -> joint positions (2 x n+1) of :class:`symbolic.PlanarArm`."""
    arm = PlanarArm(n)
    return ca.Function("joints", [arm.q, arm.theta], [ca.horzcat(*[arm.joint(k) for k in range(1, n + 2)])])


def joint_positions(robot: ArmParameters, q: np.ndarray) -> np.ndarray:
    """Joint positions (m) for rows of ``q``: shape (rows, n + 1, 2), base first.

    The symbolic model's kinematics (:meth:`symbolic.PlanarArm.joint`), its CasADi algorithm run
    over all rows at once (:func:`symbolic.vectorized.evaluate`).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    rows, n = q.shape
    if rows == 0:
        return np.zeros((0, n + 1, 2))
    out = evaluate(_joints_function(n), q.T, np.array(robot.vector()))[0]  # (2 (n+1)) x rows, column-major
    return out.reshape(n + 1, 2, rows).transpose(2, 0, 1)


def true_contact_distance(robot: ArmParameters, data, use: np.ndarray | None = None) -> np.ndarray:
    """Distance (m) of the plant's contact point from the joint of the link in contact (NaN if none), at the
    rows ``use`` (a boolean mask) or all; the kinematics are evaluated at those rows only."""
    use = slice(None) if use is None else use
    joints = joint_positions(robot, data["state.q"][use])
    link = data["contact.link"][use].astype(int)
    rows = np.arange(len(link))
    base = joints[rows, np.clip(link - 1, 0, robot.n - 1)]
    point = np.stack([data["contact.x"][use], data["contact.y"][use]], axis=1)
    d = np.linalg.norm(point - base, axis=1)
    return np.where(link > 0, d, np.nan)


#: A threshold crossing counts as a false alarm when no contact was active during this many
#: residual time constants 1/K before it: the residual of eq. (6) still remembers a contact
#: that just ended (e.g. a bounce right after the impact) for a few 1/K.
FALSE_ALARM_MEMORY = 5.0


def _false_alarms(data, K: float) -> int:
    alarm = np.any(np.abs(data["residual.r"]) > data["residual.threshold"], axis=1)
    rising = np.flatnonzero(alarm & ~np.concatenate([[False], alarm[:-1]]))
    t, active = data["t"], data["contact.active"].astype(bool)
    contact_times = t[active]
    count = 0
    for k in rising:
        recent = contact_times[(contact_times <= t[k]) & (contact_times >= t[k] - FALSE_ALARM_MEMORY / K)]
        count += recent.size == 0
    return count


def _contact_estimate(robot: ArmParameters, data, v_threshold: float) -> dict:
    quiet = np.linalg.norm(data["state.dq"], axis=1) < v_threshold
    use = (data["command.mode"] >= 1) & data["contact.active"].astype(bool) & quiet
    use &= data["estimate.identifiable"].astype(bool) & (data["estimate.link"] == data["contact.link"])
    if not np.any(use):
        return {"samples": 0, "distance_error": None, "force_error": None}
    f_true, f_est = data["contact.force"][use], estimated_force(data)[use]
    out = {"samples": int(use.sum()), "force_true": float(np.median(f_true)),
           "force_estimated": float(np.median(f_est)), "force_error": float(np.median(np.abs(f_est - f_true)))}
    if isinstance(robot, SpatialParameters):  # the contact point is given, not estimated: no distance
        return out | {"distance_error": None}
    d_true = true_contact_distance(robot, data, use)
    d_est = data["estimate.distance"][use]
    return out | {"distance_true": float(np.median(d_true)), "distance_estimated": float(np.median(d_est)),
                  "distance_error": float(np.median(np.abs(d_est - d_true)))}


def estimated_force(data) -> np.ndarray:
    """The estimated contact force to compare with the plant's normal force (N): |F_n| of a planar arm's
    estimate, the norm of a spatial arm's Cartesian F (a frictionless contact's force is normal)."""
    planar = np.abs(data["estimate.force_normal"])
    spatial = np.linalg.norm(np.column_stack([data[f"estimate.force_{a}"] for a in "xyz"]), axis=1)
    return np.where(np.isfinite(planar), planar, spatial)


#: Moving-mean window (s) of the hybrid-phase contact estimate: 2.5 residual time constants 1/K
#: at K = 50 1/s, long enough to average the residual's quantisation noise, short against the
#: contact point's sliding (s_d has a 10 s period in the paper's scenario).
ESTIMATE_AVERAGE = 0.05


def _moving_mean(values: np.ndarray, valid: np.ndarray, width: int) -> np.ndarray:
    kernel = np.ones(width)
    total = np.convolve(np.where(valid, values, 0.0), kernel, "same")
    return total / np.maximum(np.convolve(valid.astype(float), kernel, "same"), 1.0)


def _contact_estimate_hybrid(robot: ArmParameters, data, t_switch, Ts: float) -> dict | None:
    """The Sect. III estimate judged over the settled hybrid phase, where the normal force is ~10x
    that of the wait before the switch and the arm slides slowly (|dq| <= ~0.2 rad/s): relative
    errors of the distance and the normal force, per sample and after a :data:`ESTIMATE_AVERAGE`
    moving mean of the estimate."""
    if t_switch is None:
        return None
    use = (data["t"] >= t_switch + HYBRID_SETTLE) & (data["command.mode"] == 2) & data["contact.active"].astype(bool)
    use &= data["estimate.identifiable"].astype(bool) & (data["estimate.link"] == data["contact.link"])
    if not np.any(use):
        return None
    f_true, f_est = data["contact.force"], estimated_force(data)
    width = max(1, round(ESTIMATE_AVERAGE / Ts))

    def rel(est, true, at=use):  # ``true`` given at every row, or (``at=slice(None)``) at the rows used only
        return float(np.median(np.abs(est[use] - true[at]) / true[at]))

    out = {"samples": int(use.sum()), "average_s": width * Ts, "force_true": float(np.median(f_true[use])),
           "force_rel_error": rel(f_est, f_true), "force_rel_error_averaged": rel(_moving_mean(f_est, use, width),
                                                                                f_true)}
    if isinstance(robot, SpatialParameters):
        return out
    d_true, d_est, every = true_contact_distance(robot, data, use), data["estimate.distance"], slice(None)
    return out | {"distance_true": float(np.median(d_true)), "distance_rel_error": rel(d_est, d_true, every),
                  "distance_rel_error_averaged": rel(_moving_mean(d_est, use, width), d_true, every)}


def _hybrid(data, t_switch) -> dict | None:
    if t_switch is None:
        return None
    t = data["t"]
    win = (t >= t_switch + HYBRID_SETTLE) & (data["command.mode"] == 2)
    if not np.any(win):
        return None
    f, f_d = data["command.f"][win], data["command.f_d"][win]
    s, s_d = data["command.s"][win], data["command.s_d"][win]
    active = data["contact.active"][win].astype(bool)
    force = data["contact.force"][win][active]
    angle = np.unwrap(data["contact.angle"][win][active]) if active.any() else np.zeros(1)
    fmean = float(np.mean(force)) if force.size else 0.0
    return {
        "window": [float(t[win][0]), float(t[win][-1])],
        "f_mean": float(np.mean(f)), "f_d": float(np.mean(f_d)),
        "f_rms_error": float(np.sqrt(np.mean((f - f_d) ** 2))),
        "s_rms_error": float(np.sqrt(np.mean((s - s_d) ** 2))),
        "normal_force_mean": fmean,
        "normal_force_peak_to_peak_ratio": float(np.ptp(force) / fmean) if fmean > 0 else None,
        "contact_angle_excursion_deg": float(np.degrees(np.ptp(angle))),
        "contact_lost_fraction": float(1.0 - active.mean()),
    }


def _torque_jump(data, t_detect, t_switch) -> dict:
    """Largest per-sample change of the commanded torque (N m), overall and at the phase changes."""
    dtau = np.max(np.abs(np.diff(data["command.tau"], axis=0)), axis=1) if data["t"].size > 1 else np.zeros(1)
    t = data["t"][1:]

    def near(t0):
        if t0 is None:
            return None
        m = np.abs(t - t0) <= 0.005
        return float(dtau[m].max()) if m.any() else None

    return {"max": float(dtau.max()), "at_detect": near(t_detect), "at_switch": near(t_switch)}


def summarize(data, robot: ArmParameters, v_threshold: float, wall_time_s: float | None = None,
              K: float = 50.0) -> dict:
    """All summary figures of a run (times in s, forces in N, torques in N m).

    Parameters
    ----------
    data : RunData
        The run's columns.
    robot : ArmParameters
        The plant's robot (for the true contact distance).
    v_threshold : float
        The scenario's quasi-static speed, rad/s: the contact estimate is judged where the
        true joint speed is below it.
    wall_time_s : float, optional
        Wall-clock duration of the simulation, for the real-time factor.
    K : float
        The smallest residual gain, 1/s (the memory of :data:`FALSE_ALARM_MEMORY`).
    """
    t = data["t"]
    active = data["contact.active"].astype(bool)
    t_contact = _first(t, active)
    t_detect, t_switch = phase_times(data).values()
    free = t < (t_contact if t_contact is not None else np.inf)
    detected = data["command.detected_link"]
    sim_time = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    return {
        "t_first_contact": t_contact,
        "t_detect": t_detect,
        "detection_delay": (t_detect - t_contact) if (t_detect is not None and t_contact is not None) else None,
        "false_alarms": _false_alarms(data, K),
        "free_motion_residual_max": float(np.max(np.abs(data["residual.r"][free]))) if free.any() else None,
        "isolated_link": int(detected[-1]) if len(detected) else 0,
        "true_link": int(np.max(data["contact.link"])) if active.any() else 0,
        "t_switch": t_switch,
        "contact_estimate": _contact_estimate(robot, data, v_threshold),
        "contact_estimate_hybrid": _contact_estimate_hybrid(robot, data, t_switch, float(t[1] - t[0]) if t.size > 1
                                                            else 1.0),
        "hybrid": _hybrid(data, t_switch),
        "torque_jump": _torque_jump(data, t_detect, t_switch),
        "simulated_time_s": sim_time,
        "wall_time_s": wall_time_s,
        "realtime_factor": (sim_time / wall_time_s) if wall_time_s else None,
    }
