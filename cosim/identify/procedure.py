"""The whole identification of one scenario's plant: plan, run, estimate, make physical, validate.

:func:`identify` plans an optimised excitation within the scenario's ``[identify]`` limits
(:mod:`.excitation`), runs it on the obstacle-free plant (:mod:`.experiment`), estimates
the base parameters from the momentum form (:mod:`.estimate`), maps them to a physically
consistent robot, and predicts the torque of a second, separate trajectory with the
result. Everything is returned in an :class:`Identification`; writing files and plotting
are :mod:`.report`'s. The truth of the plant (its robot file, friction and payload) is
used only to report the errors, never by the estimate.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from symbolic.friction import JointFriction
from symbolic.parameters import ArmParameters, Link
from symbolic.regressor import BaseParameters, base_parameters, momentum_regressor, pi_names, pi_of, regressor
from symbolic.spatial_parameters import SpatialParameters
from symbolic.spatial_regressor import spatial_pi_names, spatial_pi_of, spatial_robot_of

from ..defaults import default
from ..scenario import Scenario
from .design_cache import cached_design, design_key
from .estimate import LeastSquares, Samples, least_squares, momentum_samples, physical_set
from .excitation import ExcitationError, FourierExcitation, Limits, check, optimise, random_excitation
from .experiment import Record, run_excitation
from .spatial import spatial_limits, spatial_physical_set, spatial_prior
from .thresholds import DynamicThreshold, compensation_velocity, fit_threshold

__all__ = ["SINGULAR_CONDITION", "Identification", "RegressorError", "identify", "limits_of", "robot_of"]

#: A base regressor whose condition number exceeds this is singular for our purpose: the
#: estimate would amplify the encoder noise by more than that.
SINGULAR_CONDITION = 1e4
#: Windows where a joint moves slower than this many Coulomb smoothing velocities are left out.
SLOW = 3.0


class RegressorError(ValueError):
    """The experiment does not determine the base parameters (too short, or too little motion)."""


@dataclass(frozen=True)
class Identification:
    """Result of :func:`identify` (SI units).

    Attributes
    ----------
    robot : ArmParameters or SpatialParameters
        The identified robot (physically consistent full set) with its friction.
    base : BaseParameters
    fit : LeastSquares
        Base parameters, their standard deviations, the condition number.
    truth, prior : ndarray
        ``pi`` of the plant (for the report only) and of the model one had before.
    identified : ndarray
        ``pi`` of :attr:`robot`.
    excitation, validation : FourierExcitation
    samples, validation_samples : Samples
        Momentum-form rows of the excitation and of the validation run.
    records : tuple of Record
        The excitation and validation experiments.
    threshold : DynamicThreshold
        The dynamic threshold's coefficients fitted on the validation run.
    velocity_noise : ndarray
        RMS noise of the controller's velocity estimate on the validation run (rad/s, per joint),
        which sets the friction compensation's smoothing (:func:`.thresholds.compensation_velocity`).
    truth_robot : ArmParameters or SpatialParameters
        The plant as a robot file (payload folded into the last link), for the report only.
    timings : dict
        Wall time (s) of each step, in order.
    """

    robot: ArmParameters | SpatialParameters
    base: BaseParameters
    fit: LeastSquares
    truth: np.ndarray
    prior: np.ndarray
    identified: np.ndarray
    excitation: FourierExcitation
    validation: FourierExcitation
    samples: Samples
    validation_samples: Samples
    records: tuple[Record, Record]
    threshold: DynamicThreshold
    velocity_noise: np.ndarray
    truth_robot: ArmParameters | SpatialParameters
    timings: dict[str, float]

    @property
    def validation_error(self) -> np.ndarray:
        """RMS error (N m, per joint) of the torque predicted with :attr:`identified` on the validation run."""
        n = self.robot.n
        error = self.validation_samples.W @ self.identified - self.validation_samples.tau
        return np.sqrt(np.mean(error.reshape(-1, n) ** 2, axis=0))


def _setting(scenario: Scenario, key: str):
    return default(scenario.raw, f"identify.{key}")


def limits_of(scenario: Scenario) -> Limits:
    """The joint window, speed and torque limits of the scenario's ``[identify]`` table (a spatial arm's
    within its URDF's limits, :func:`.spatial.spatial_limits`)."""
    n = scenario.robot.n
    q0 = np.asarray(scenario.raw["plant"].get("q_start", [0.0] * n), float)
    r = float(_setting(scenario, "q_range"))
    table = scenario.raw.get("identify", {})
    if isinstance(scenario.robot, SpatialParameters):
        q_min, q_max, speed, torque = spatial_limits(scenario.robot, q0, r, float(_setting(scenario, "limit_fraction")),
                                                     table.get("speed_limit"), table.get("torque_limit"))
    else:
        q_min, q_max = q0 - r, q0 + r
        speed, torque = float(_setting(scenario, "speed_limit")), float(_setting(scenario, "torque_limit"))
    q_min = np.asarray(table.get("q_min", q_min), float)
    q_max = np.asarray(table.get("q_max", q_max), float)
    bad = np.flatnonzero(q_max <= q_min)
    if bad.size:
        raise ExcitationError(f"identify.q_max[{bad[0]}] must exceed identify.q_min[{bad[0]}]")
    return Limits(q_min, q_max, speed, torque)


def _plant_friction(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, float]:
    p, n = scenario.plant_parameters, scenario.robot.n
    viscous = np.array([p.get(f"friction_viscous[{i}]", 0.0) for i in range(1, n + 1)])
    coulomb = np.array([p.get(f"friction_coulomb[{i}]", 0.0) for i in range(1, n + 1)])
    return viscous, coulomb, float(p.get("friction_velocity", default(scenario.raw, "plant.friction_velocity")))


def robot_of(pi: np.ndarray, template: ArmParameters, velocity: float) -> ArmParameters:
    """The robot file values of a full ``pi`` (lengths and gravity of ``template``)."""
    n = template.n
    m, s, J, b, c = (pi[i * n:(i + 1) * n] for i in range(5))
    links = tuple(Link(float(m[k]), template.links[k].l, float(J[k] - s[k] ** 2 / m[k]), float(s[k] / m[k]))
                  for k in range(n))
    return ArmParameters(links, template.g0, template.name, JointFriction(tuple(map(float, b)), tuple(map(float, c)),
                                                                          velocity))


def _check_limits(record: Record, limits: Limits) -> None:
    """The excitation run must stay in the joint window (tracking error included)."""
    for i in range(record.q.shape[1]):
        low, high = np.min(record.q_meas[:, i]), np.max(record.q_meas[:, i])
        if low < limits.q_min[i] or high > limits.q_max[i]:
            raise ExcitationError(f"the excitation run left joint {i + 1}'s position limits [{limits.q_min[i]:.4g}, "
                                  f"{limits.q_max[i]:.4g}] rad (reached [{low:.4g}, {high:.4g}]): widen "
                                  "identify.q_min/q_max or lower identify.speed_limit")


def identify(scenario: Scenario, excitation: FourierExcitation | None = None) -> Identification:
    """Identify the plant of ``scenario``; ``excitation`` replaces the optimised one (e.g. a cached one).

    Raises
    ------
    ExcitationError
        No excitation within the limits, or the run left them.
    RegressorError
        The data do not determine the base parameters (too short an experiment).
    ConsistencyError
        The estimate admits no physically consistent robot.
    """
    robot, seed = scenario.robot, int(_setting(scenario, "seed"))
    viscous, coulomb, v_s = _plant_friction(scenario)
    clock = _Clock()
    Y, Yph = regressor(robot, v_s), momentum_regressor(robot, v_s)
    kind = _kind(scenario, v_s)
    base = base_parameters(Y, robot.n, names=kind.names)
    prior = kind.prior
    limits = limits_of(scenario)
    omega = 2 * np.pi * float(_setting(scenario, "base_frequency"))
    harmonics = int(_setting(scenario, "harmonics"))
    clock.lap("regressors and base parameters")
    if excitation is None:
        iterations = int(_setting(scenario, "iterations"))
        key = design_key(robot.urdf if isinstance(robot, SpatialParameters) else repr(robot), limits.q_min,
                         limits.q_max, limits.speed, limits.torque, prior, harmonics, omega, seed, iterations)
        excitation = cached_design(key, lambda: optimise(Y, base, prior, limits, harmonics, omega, seed=seed,
                                                         iterations=iterations)[0])
    check(excitation, Y, prior, limits)
    validation = random_excitation(Y, prior, limits, harmonics, omega, seed=seed + 1)
    clock.lap("excitation design")
    cutoff, window = float(_setting(scenario, "cutoff")), float(_setting(scenario, "window"))
    records, samples = [], []
    # the fit leaves out windows near a velocity reversal; the validation keeps every window
    for traj, duration, slowest, label in ((excitation, "duration", SLOW * v_s, "excitation"),
                                           (validation, "validation_duration", 0.0, "validation")):
        record = run_excitation(scenario, traj, float(_setting(scenario, duration)), seed)
        _check_limits(record, limits)
        records.append(record)
        clock.lap(f"co-simulated {label} run")
        samples.append(momentum_samples(record, Yph, cutoff, window, window / 4, slowest))
    fit = _fit(base, samples[0], robot.n, float(_setting(scenario, "duration")))
    pi = kind.physical(base, fit.beta, prior)
    clock.lap("estimate and physical set")
    truth = kind.truth(viscous, coulomb, float(scenario.plant_parameters.get("payload", 0)))
    identified, noise = compensation_velocity(kind.robot_of(pi), scenario.controller, records[1], cutoff)
    threshold = fit_threshold(identified, scenario.controller, records[1], float(_setting(scenario, "margin")))
    clock.lap("dynamic threshold fit")
    return Identification(identified, base, fit, truth, prior, pi, excitation, validation, samples[0], samples[1],
                          tuple(records), threshold, noise, kind.robot_of(truth), clock.laps)


class _Clock:
    """Wall time (s) of each step of an identification, for identify.md."""

    def __init__(self):
        self.laps: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = now - self._last
        self._last = now


@dataclass(frozen=True)
class _Kind:
    """What differs between a planar and a spatial arm's identification (the estimate does not)."""

    names: list[str]
    prior: np.ndarray
    truth: Callable[[np.ndarray, np.ndarray, float], np.ndarray]  # (viscous, coulomb, payload) -> pi
    physical: Callable[[BaseParameters, np.ndarray, np.ndarray], np.ndarray]  # (base, beta, prior) -> pi
    robot_of: Callable[[np.ndarray], ArmParameters | SpatialParameters]


def _kind(scenario: Scenario, v_s: float) -> _Kind:
    robot, theta, n = scenario.robot, scenario.controller.theta, scenario.robot.n
    if isinstance(robot, SpatialParameters):
        from symbolic.spatial import SpatialArm  # adam-robotics: ~1 s to import, spatial arms only

        tip = np.array(SpatialArm(robot).tip_offset()).ravel()
        return _Kind(spatial_pi_names(n), spatial_pi_of(spatial_prior(robot, theta)),
                     lambda b, c, p: spatial_pi_of(robot, b, c, p, tip),
                     lambda base, beta, prior: spatial_physical_set(base, beta, prior, n),
                     lambda pi: spatial_robot_of(pi, robot, v_s))
    model = ArmParameters.from_mapping({"g0": robot.g0, "links": [
        {"m": theta[k], "l": robot.links[k].l, "I": theta[2 * n + k], "h": theta[3 * n + k]} for k in range(n)]})
    return _Kind(pi_names(n), pi_of(model), lambda b, c, p: pi_of(robot, b, c, p),
                 lambda base, beta, prior: physical_set(base, beta, prior, [k.l for k in robot.links]),
                 lambda pi: robot_of(pi, robot, v_s))


def _fit(base: BaseParameters, samples: Samples, n: int, duration: float) -> LeastSquares:
    if len(samples.tau) < 4 * len(base.columns):
        raise RegressorError(f"singular regressor: {len(samples.tau) // n} usable windows for {len(base.columns)} base "
                             f"parameters; the excitation of identify.duration = {duration:g} s is too short")
    fit = least_squares(base, samples, n)
    if not fit.cond < SINGULAR_CONDITION:
        raise RegressorError(f"singular regressor: condition number {fit.cond:.3g} >= {SINGULAR_CONDITION:g}; the "
                             f"excitation of identify.duration = {duration:g} s is too short or moves too little")
    return fit
