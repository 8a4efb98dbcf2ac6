"""A recorded closed-loop run of the paper's scenario: encoder counts in, host controller outputs out.

The on-target test needs a realistic sequence of encoder readings that drives the controller
through free motion, collision and the hybrid phase. Until the co-simulation records one, it is
made here by a plain Python loop: the host library (:class:`codegen.binding.Controller`) closes
the loop around the CasADi plant (``arm2r_plant_ddq`` plus the obstacle's ``arm2r_contact``)
integrated by RK4 under a zero-order hold. Readings are kept as integer encoder counts, so the
target rebuilds exactly the host's ``q_meas = count * quantum`` (bit-exact in double). The run
also keeps the host's outputs at every sample, the reference the target is compared with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from symbolic.functions import build

from ..binding import Controller, ControllerConfig
from ..robot_file import load_robot

__all__ = ["OBSTACLE", "QUANTUM", "Recording", "paper_config", "record", "write_c"]

#: Encoder resolution of joints 1 and 2, rad per count.
QUANTUM = (math.pi / 4096, math.pi / 2048)
#: Circular obstacle of the paper's Sect. VI: centre x, y (m), radius (m), K_c (N/m), D_c (N s/m).
OBSTACLE = (0.4, 0.0, 0.2, 50.0, 0.0)
RK4_SUBSTEPS = 4


def paper_config() -> ControllerConfig:
    """Controller parameters of the paper's Sect. VI simulation (SI units)."""
    omega = 2.9  # computed-torque bandwidth, rad/s
    return ControllerConfig(
        theta=load_robot().vector(), Ts=1e-3, K=[50.0, 50.0], threshold=0.02, q_d=[math.pi / 2, 0.0],
        Kp=[omega**2] * 2, Kd=[2 * omega] * 2, v_threshold=0.015, dwell=0.175, f_d=0.1,
        s_amplitude=0.2, s_frequency=0.1, gains=[2.0, 1.0, 0.01, 0.1], observer_omega=150.0)


@dataclass
class Recording:
    """One closed-loop run sampled every ``Ts``.

    Attributes
    ----------
    counts : ndarray of int, (steps, 2)
        Encoder counts; ``q_meas = counts * QUANTUM`` (rad).
    t : ndarray, (steps,)
        Sample times, s.
    tau, r : ndarray, (steps, 2)
        Host controller's torque and residual, N m.
    f : ndarray, (steps,)
        ``||r||`` outside HYBRID, the hybrid law's ``f`` inside, N m.
    mode, status : ndarray of int, (steps,)
        Supervisor mode and step status.
    """

    config: ControllerConfig
    counts: np.ndarray
    t: np.ndarray
    tau: np.ndarray
    r: np.ndarray
    f: np.ndarray
    mode: np.ndarray
    status: np.ndarray


def _plant_step(Ts: float) -> ca.Function:
    """``(q, dq, tau) -> (q, dq)`` after ``Ts`` seconds of RK4 with the obstacle's contact torque."""
    params = load_robot()
    model = {f.name(): f for f in build(params)["model"]}
    theta = ca.DM(params.vector())
    x, tau = ca.SX.sym("x", 4), ca.SX.sym("tau", 2)

    def rate(state):
        q, dq = state[:2], state[2:]
        tau_c = model["arm2r_contact"](q, dq, theta, ca.DM(OBSTACLE))[0]
        return ca.vertcat(dq, model["arm2r_plant_ddq"](q, dq, tau + tau_c, theta))

    h, state = Ts / RK4_SUBSTEPS, x
    for _ in range(RK4_SUBSTEPS):
        k1 = rate(state)
        k2 = rate(state + h / 2 * k1)
        k3 = rate(state + h / 2 * k2)
        k4 = rate(state + h * k3)
        state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("plant_step", [x, tau], [state])


def record(duration: float = 6.0, config: ControllerConfig | None = None) -> Recording:
    """Run the closed loop from rest at ``q = (0, 0)`` (hanging down) for ``duration`` seconds."""
    config = config or paper_config()
    steps = round(duration / config.Ts)
    ctl, plant = Controller(config), _plant_step(config.Ts)
    quantum = np.array(QUANTUM)
    x = np.zeros(4)
    rec = Recording(config, np.zeros((steps, 2), dtype=np.int64), np.arange(steps) * config.Ts,
                    np.zeros((steps, 2)), np.zeros((steps, 2)), np.zeros(steps),
                    np.zeros(steps, dtype=np.int64), np.zeros(steps, dtype=np.int64))
    for k in range(steps):
        rec.counts[k] = np.round(x[:2] / quantum)
        out = ctl.step(float(rec.t[k]), (rec.counts[k] * quantum).tolist(), strict=False)
        rec.tau[k], rec.r[k], rec.f[k], rec.mode[k], rec.status[k] = out.tau, out.r, out.f, out.mode, ctl.status
        x = np.asarray(plant(x, rec.tau[k])).ravel()
    return rec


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
        f"const casadi_real rec_quantum[SENSORLESS_N] = {_c_value(list(QUANTUM))};",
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
