"""A recorded co-simulation of the paper's scenario: encoder counts in, host controller outputs out.

The on-target test needs a realistic sequence of encoder readings that drives the controller
through free motion, collision and the hybrid phase. It comes from a real co-simulation
(:func:`cosim.master.simulate` of the bundled ``paper`` scenario: the plant FMU with its
quantised encoders, the host controller library in the loop). Readings are kept as integer
encoder counts, so the target rebuilds exactly the host's ``q_meas = count * quantum``
(bit-exact in double). The run also keeps the host's outputs at every sample, the reference
the target is compared with.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..binding import ControllerConfig

__all__ = ["Recording", "record", "write_c"]


@dataclass
class Recording:
    """One closed-loop run sampled every ``Ts``.

    Attributes
    ----------
    counts : ndarray of int, (steps, 2)
        Encoder counts; ``q_meas = counts * quantum`` (rad).
    quantum : tuple of float
        Encoder resolution per joint, rad per count.
    t : ndarray, (steps,)
        Sample times, s.
    tau, r : ndarray, (steps, 2)
        Host controller's torque and residual, N m.
    f : ndarray, (steps,)
        ``||r||`` outside HYBRID, the hybrid law's ``f`` inside, N m.
    mode : ndarray of int, (steps,)
        Supervisor mode.
    """

    config: ControllerConfig
    quantum: tuple[float, float]
    counts: np.ndarray
    t: np.ndarray
    tau: np.ndarray
    r: np.ndarray
    f: np.ndarray
    mode: np.ndarray


def record(duration: float = 6.0, scenario: str = "paper") -> Recording:
    """Co-simulate ``scenario`` from its start for ``duration`` seconds (``duration / Ts`` samples)."""
    from cosim.master import simulate  # the co-simulation uses this package, not the other way round
    from cosim.scenario import load_scenario

    sc = load_scenario(scenario)
    steps = round(duration / sc.sample_time)
    data, info = simulate(sc, stop_time=(steps - 1) * sc.sample_time)
    if info.degenerate_steps:
        raise RuntimeError(f"the recorded run had {info.degenerate_steps} degenerate hybrid steps")
    quantum = tuple(sc.plant_parameters[f"encoder_resolution[{i}]"] for i in (1, 2))
    counts = np.round(data["state.q_meas"] / np.array(quantum)).astype(np.int64)
    return Recording(sc.controller, quantum, counts, data["t"].copy(), data["command.tau"].copy(),
                     data["residual.r"].copy(), data["command.f"].copy(), data["command.mode"].astype(np.int64))


def _c_value(value) -> str:
    if isinstance(value, float):
        return f"R({value!r})"
    return "{" + ", ".join(_c_value(v) for v in value) + "}" if isinstance(value, (list, tuple)) else str(value)


def write_c(rec: Recording, path: Path) -> Path:
    """Write the recording as C (``recording.c``) for the target program: params, quanta, counts."""
    params = rec.config.to_struct()
    fields = []
    for name, _ in params._fields_:
        value = getattr(params, name)
        fields.append(f"    .{name} = {_c_value(list(value) if hasattr(value, '__len__') else value)},")
    rows = ",\n".join(f"    {{{a}, {b}}}" for a, b in rec.counts)
    text = "\n".join([
        "/* Recorded by codegen.embedded.recording (closed loop on the host); do not edit. */",
        '#include "recording.h"',
        "#define R(x) ((casadi_real)(x))",
        "const sensorless_params rec_params = {",
        *fields,
        "};",
        f"const casadi_real rec_quantum[SENSORLESS_N] = {_c_value(list(rec.quantum))};",
        f"const casadi_real rec_Ts = R({rec.config.Ts!r});",
        f"const int rec_steps = {len(rec.counts)};",
        f"const int32_t rec_counts[{len(rec.counts)}][SENSORLESS_N] = {{",
        rows,
        "};",
        "",
    ])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path
