"""A recorded co-simulation: encoder counts in, the host controller's outputs out.

Replaying the controller somewhere else (on a microcontroller under an emulator, in another
build) needs a realistic sequence of encoder readings that drives it through free motion,
collision and the hybrid phase, and the host's answers to compare with. Both come from one
real co-simulation (:func:`cosim.master.simulate` of a scenario: the plant FMU with its
quantised encoders, the host controller library in the loop). Readings are kept as integer
encoder counts, so a replay rebuilds exactly the host's ``q_meas = count * quantum``
(bit-exact in double).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from codegen.binding import ControllerConfig

from .master import simulate
from .scenario import load_scenario

__all__ = ["Recording", "record"]


@dataclass
class Recording:
    """One closed-loop run sampled every ``Ts``.

    Attributes
    ----------
    config : ControllerConfig
        The controller's parameters in the run.
    quantum : tuple of float
        Encoder resolution per joint, rad per count.
    counts : ndarray of int, (steps, n)
        Encoder counts; ``q_meas = counts * quantum`` (rad).
    t : ndarray, (steps,)
        Sample times, s.
    tau, r : ndarray, (steps, n)
        Host controller's torque and residual, N m.
    f : ndarray, (steps,)
        ``||r||`` outside HYBRID, the hybrid law's ``f`` inside, N m.
    mode : ndarray of int, (steps,)
        Supervisor mode.
    """

    config: ControllerConfig
    quantum: tuple[float, ...]
    counts: np.ndarray
    t: np.ndarray
    tau: np.ndarray
    r: np.ndarray
    f: np.ndarray
    mode: np.ndarray


def record(duration: float = 6.0, scenario: str = "paper") -> Recording:
    """Co-simulate ``scenario`` from its start for ``duration`` seconds (``duration / Ts`` samples).

    Parameters
    ----------
    duration : float
        Length of the run, s.
    scenario : str
        Bundled scenario name or TOML path.
    """
    sc = load_scenario(scenario)
    steps = round(duration / sc.sample_time)
    data, info = simulate(sc, stop_time=(steps - 1) * sc.sample_time)
    if info.degenerate_steps:
        raise RuntimeError(f"the recorded run had {info.degenerate_steps} degenerate hybrid steps")
    quantum = tuple(sc.plant_parameters[f"encoder_resolution[{i}]"] for i in range(1, sc.robot.n + 1))
    counts = np.round(data["state.q_meas"] / np.array(quantum)).astype(np.int64)
    return Recording(sc.controller, quantum, counts, data["t"].copy(), data["command.tau"].copy(),
                     data["residual.r"].copy(), data["command.f"].copy(), data["command.mode"].astype(np.int64))
