"""The value every optional scenario key (and command option) takes when it is left out.

One table, read by the scenario loader, the frequency analysis and the README, so that a
default cannot differ between the run and its analysis. Keys are the scenario's dotted keys.
"""

from __future__ import annotations

from codegen.binding import ControllerConfig, ReactionConfig

from .engines import DEFAULT_ENGINE

__all__ = ["CONNECT_TIMEOUT", "DEFAULTS", "LOG_ENCODING", "LOG_ENCODINGS", "default"]

#: Seconds ``cosim campaign --scheduler`` waits for the address to answer as a Dask scheduler.
CONNECT_TIMEOUT = 30.0
#: Encodings of the run log's topics (``cosim run --log-encoding``): ROS 2 CDR with ros2msg schemas,
#: written in C (cosim.cdr_log), or JSON with jsonschema schemas; Foxglove reads both.
LOG_ENCODINGS = ("cdr", "json")
#: The default: CDR, about 10x cheaper to write than JSON and exact doubles (README, Speed).
LOG_ENCODING = "cdr"

#: Dotted scenario key -> default value (SI units: s, rad/s, N m, N m/s).
DEFAULTS: dict[str, object] = {
    "seed": 0,
    "plant.engine": DEFAULT_ENGINE,  # the project's own plant FMU (cosim.engines)
    # the plant FMU's own start value of integration_step: one RK4 step per 1 ms sample; its
    # one-step error at contact onset is 4e-8 rad, 1/20000 of an encoder count (README, Speed;
    # measured by python -m cosim.bench.substep)
    "plant.integration_step": 1e-3,
    "plant.torque_noise": 0.0,
    # rad/s: the Coulomb friction's smoothing velocity v_s (symbolic.friction): 96 % of c at
    # 0.02 rad/s, and c/v_s stays a mild damping for RK4 at the default step
    "plant.friction_velocity": 0.01,
    "controller.estimator": "observer",
    # rad/s: 150 false-alarms at rest with the paper's encoders (README, velocity estimation)
    "controller.observer_omega": 120.0,
    # rad/s: the joint speed no encoder reading may imply (a jump beyond v_max * h is a glitch,
    # rejected), and the samples in a row the controller bridges after a missed or rejected one:
    # the controller binding's own defaults, for users of the library without scenarios
    "controller.v_max": ControllerConfig.v_max,
    "controller.max_missed": ControllerConfig.max_missed,
    "controller.contact_model": "internal",
    "controller.mass_scale": 1.0,
    "controller.inertia_scale": 1.0,
    "controller.model": "nominal",
    "controller.threshold_mode": "fixed",
    # the contact flag (below a collision) rises at half the collision threshold
    "controller.contact_fraction": 0.5,
    "controller.switch.enabled": True,
    "controller.switch.v_threshold": 0.015,
    "controller.switch.dwell": 0.175,
    "controller.hybrid.f_d": 0.0,
    "controller.hybrid.s_amplitude": 0.0,
    "controller.hybrid.s_frequency": 0.0,
    "controller.hybrid.K_Ps": 1.0,
    "controller.hybrid.K_Is": 1.0,
    "controller.hybrid.K_Pf": 1.0,
    "controller.hybrid.K_If": 1.0,
    # cosim identify (cosim.identify): excitation, experiment and estimation settings
    "identify.harmonics": 5,            # Fourier harmonics per joint
    "identify.base_frequency": 0.1,     # Hz: the excitation's period is 10 s
    "identify.duration": 20.0,          # s of excitation (two periods)
    "identify.validation_duration": 10.0,  # s of the separate validation trajectory
    "identify.q_range": 1.5,            # rad: joints stay within q_start +- q_range unless q_min/q_max say
    "identify.speed_limit": 2.0,        # rad/s
    "identify.torque_limit": 10.0,      # N m, judged with the model the controller has
    "identify.iterations": 150,         # SLSQP iterations of the excitation's optimisation
    "identify.limit_fraction": 0.8,     # a URDF arm: this share of each joint's range, speed and effort limit
    "identify.cutoff": 5.0,             # Hz: zero-phase low-pass of the encoder readings (50x the base)
    "identify.window": 0.1,             # s: integration window of the momentum form
    "identify.margin": 1.5,             # dynamic threshold: this times the largest validation residual
    # after a released contact (cosim.reaction_config): stay where the arm is; a contact ends
    # after this long below the release threshold (s), which defaults to a fraction of the
    # detection threshold (ReactionConfig.RELEASE_FRACTION)
    "controller.after_release": ReactionConfig.after_release,
    "controller.release.dwell": ReactionConfig.release_dwell,
    "identify.seed": 0,                 # excitation start, validation trajectory, torque noise
}


def default(mapping: dict, key: str):
    """The value of dotted ``key`` in a scenario ``mapping``, or its :data:`DEFAULTS` entry."""
    node = mapping
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return DEFAULTS[key]
        node = node[part]
    return node
