"""What a reaction to a collision did to the contact, measured on one run's columns.

A safety engineer choosing a reaction asks how hard and how long the arm pressed on what it
hit: :func:`measure` answers from the plant's true contact (never the controller's estimate)
and the arm's geometry against the scenario's obstacles. The instants come from the
controller's mode: detection (FREE -> COLLISION), the reaction's start (the detection sample
for every strategy but the paper's hybrid, whose law starts at the switch), and the release
(COLLISION -> FREE, the controller's own judgement that the contact is over). Pure numpy, no
I/O: ``cosim run`` and ``cosim report`` give the same numbers.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from symbolic.parameters import ArmParameters
from symbolic.spatial_parameters import SpatialParameters

from .defaults import default
from .reaction_config import reaction_name
from .spatial_kinematics import chain_points
from .summary import joint_positions

__all__ = ["ReactionMeasures", "clearance", "measure", "reaction_summary"]


@dataclass(frozen=True)
class ReactionMeasures:
    """The figures of merit of one run's reaction (SI units; None where the run has no such event).

    Attributes
    ----------
    strategy, after_release : str
        ``controller.reaction`` and ``controller.after_release`` as run.
    first_link : int
        The link the plant reports at the first contact (0: no contact).
    t_detect, t_react, t_release : float or None
        Detection, start of the reaction's law, first release after the detection, s.
    impact_speed : float or None
        Approach speed of the arm's surface towards the obstacle just before the first contact,
        m/s (the rate at which the clearance closed over the last sample).
    force_at_detection, peak_force : float or None
        True normal contact force at the detection sample and its largest value in the run, N.
    peak_force_after_detection : float or None
        The largest force from the detection on, N: the part of the contact the reaction
        governs (an impact shorter than the detection delay peaks before any reaction starts).
    contact_time_after_detection : float
        Time the arm touched an obstacle from the detection on, s.
    impulse : float
        Integral of the normal contact force over the run, N s.
    max_penetration : float
        Deepest overlap of a link with an obstacle, m.
    moved_away : float or None
        Clearance at the end minus clearance at the detection (negative while penetrating), m:
        positive when the arm ended farther from the obstacle than where it felt it.
    time_to_rest : float or None
        From the detection until the true joint speed stays below ``rest_speed`` to the end, s.
    rest_speed : float
        The speed that counts as rest, rad/s (the scenario's quasi-static ``v_threshold``).
    """

    strategy: str
    after_release: str
    first_link: int
    t_detect: float | None
    t_react: float | None
    t_release: float | None
    impact_speed: float | None
    force_at_detection: float | None
    peak_force: float | None
    peak_force_after_detection: float | None
    contact_time_after_detection: float
    impulse: float
    max_penetration: float
    moved_away: float | None
    time_to_rest: float | None
    rest_speed: float


def _links(robot: ArmParameters | SpatialParameters, q: np.ndarray) -> tuple[np.ndarray, float]:
    """Points along the chain (rows, points, 2 or 3; m) and the links' thickness around the segments
    between them (m): a planar arm's joints (segments, as the native plant has them), a spatial arm's
    chain from the derived kinematics with the MuJoCo plant's capsule radius."""
    if isinstance(robot, SpatialParameters):
        from .plant.mjcf import LINK_RADIUS  # its import loads MuJoCo: spatial arms only

        return chain_points(robot, q), LINK_RADIUS["spatial"]
    return joint_positions(robot, q), 0.0


def clearance(robot: ArmParameters | SpatialParameters, q: np.ndarray, obstacles: list[dict],
              t: np.ndarray) -> np.ndarray:
    """Signed distance (m) from the arm's links to the nearest obstacle surface, per row of ``q``.

    Negative inside an obstacle (the penetration); +inf without obstacles. Links are the
    segments between consecutive joints (thickened to capsules on a spatial arm), obstacles
    circles or spheres (``center``, ``radius``); an obstacle with ``t_end`` counts at the times
    ``t`` (s) before it only, as in the plant.
    """
    joints, thickness = _links(robot, q)
    a, b = joints[:, :-1, :], joints[:, 1:, :]
    ab = b - a
    best = np.full(joints.shape[0], np.inf)
    for ob in obstacles:
        c = np.asarray(ob["center"], dtype=float)
        length2 = np.maximum(np.sum(ab * ab, axis=2), 1e-300)
        s = np.clip(np.sum((c - a) * ab, axis=2) / length2, 0.0, 1.0)
        d = np.linalg.norm(c - (a + s[..., None] * ab), axis=2) - float(ob["radius"]) - thickness
        present = t < ob["t_end"] if ob.get("t_end") else np.ones(t.shape, bool)
        best = np.minimum(best, np.where(present, d.min(axis=1), np.inf))
    return best


def _first_index(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def _time_to_rest(t, speed, k_detect, rest_speed) -> float | None:
    moving = np.flatnonzero(speed[k_detect:] >= rest_speed)
    if moving.size == 0:
        return 0.0
    last = k_detect + int(moving[-1])
    return None if last + 1 >= t.size else float(t[last + 1] - t[k_detect])


def measure(data, robot: ArmParameters, obstacles: list[dict], strategy: str, after_release: str,
            rest_speed: float) -> ReactionMeasures:
    """The :class:`ReactionMeasures` of a run's columns (``data``: :class:`~cosim.run_data.RunData`)."""
    t, mode = data["t"], data["command.mode"]
    force = data["contact.force"]
    active = data["contact.active"].astype(bool)
    Ts = float(t[1] - t[0]) if t.size > 1 else 0.0
    gap = clearance(robot, data["state.q"], obstacles, t)
    k_contact, k_detect = _first_index(active), _first_index(mode >= 1)
    k_switch = _first_index(mode == 2)
    k_release = None
    if k_detect is not None:
        back = _first_index(mode[k_detect:] == 0)
        k_release = None if back is None else k_detect + back
    k_react = k_switch if strategy == "hybrid" else k_detect
    speed = np.linalg.norm(data["state.dq"], axis=1)

    def at(k):
        return None if k is None else float(t[k])

    impact = None
    if k_contact is not None and k_contact > 0 and np.isfinite(gap[k_contact - 1]):
        impact = float((gap[k_contact - 1] - gap[k_contact]) / Ts)
    after = t >= t[k_detect] if k_detect is not None else np.zeros(t.size, bool)
    return ReactionMeasures(
        strategy=strategy, after_release=after_release,
        first_link=0 if k_contact is None else int(data["contact.link"][k_contact]),
        t_detect=at(k_detect), t_react=at(k_react),
        t_release=at(k_release), impact_speed=impact,
        force_at_detection=None if k_detect is None else float(force[k_detect]),
        peak_force=float(force.max()) if active.any() else None,
        peak_force_after_detection=float(force[after].max()) if after.any() else None,
        contact_time_after_detection=float(np.count_nonzero(active & after) * Ts),
        impulse=float(np.sum(force) * Ts),
        max_penetration=float(max(0.0, -gap.min())) if np.isfinite(gap).any() else 0.0,
        moved_away=None if k_detect is None or not np.isfinite(gap[k_detect]) else float(gap[-1] - gap[k_detect]),
        time_to_rest=None if k_detect is None else _time_to_rest(t, speed, k_detect, rest_speed),
        rest_speed=float(rest_speed),
    )


def reaction_summary(data, scenario) -> dict:
    """The ``reaction`` entry of a run's summary: :func:`measure` for a :class:`~cosim.scenario.Scenario`."""
    m = measure(data, scenario.robot, scenario.obstacles, reaction_name(scenario.raw),
                default(scenario.raw, "controller.after_release"), scenario.controller.v_threshold)
    return asdict(m)
