"""The co-simulation master: every sample, encoder readings to the compiled controller, its torque to the plant FMU.

Per control step k (time t = k Ts): read the plant's outputs, call the controller library
(``codegen.binding.Controller``, the C code, not Python) with ``t`` and ``q_meas`` only,
set ``tau`` (plus optional Gaussian torque noise) on the plant, and ``doStep`` it by Ts.
Every row goes into a preallocated :class:`RunData`; an optional log sink receives rows
in blocks as they are produced. A plant that diverges (non-finite outputs or an FMU error)
stops the run with :class:`SimulationError` naming the time, after the rows so far have
been handed to the sink.

The plant is any co-simulation FMU (FMI 2.0 or 3.0) with inputs ``tau[i]`` and outputs
``q_meas[i]``; the verification outputs of the bundled plant (:data:`VERIFY_OUTPUTS`) are
logged when the FMU has them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.binding import Controller, ControllerError, Output

from .kernel import CODES, Report, build_error, load_kernel
from .plant.fmu import PlantFMU
from .run_data import RunData
from .scenario import Scenario

__all__ = [
    "BLOCK",
    "REQUIRED_INPUTS",
    "REQUIRED_OUTPUTS",
    "VERIFY_OUTPUTS",
    "RunInfo",
    "SimulationError",
    "default_plant",
    "simulate",
]

#: Rows handed to the log sink at once (1 s of a 1 kHz run).
BLOCK = 1000
REQUIRED_INPUTS = ("tau[1]", "tau[2]")
REQUIRED_OUTPUTS = ("q_meas[1]", "q_meas[2]")
#: Plant output name -> (column, index within the column or None for a scalar column).
VERIFY_OUTPUTS = {
    "q[1]": ("state.q", 0), "q[2]": ("state.q", 1), "dq[1]": ("state.dq", 0), "dq[2]": ("state.dq", 1),
    "tau_contact[1]": ("contact.tau_contact", 0), "tau_contact[2]": ("contact.tau_contact", 1),
    "contact.active": ("contact.active", None), "contact.link": ("contact.link", None),
    "contact.force": ("contact.force", None), "contact.x": ("contact.x", None), "contact.y": ("contact.y", None),
    "contact.angle": ("contact.angle", None),
}


class SimulationError(RuntimeError):
    """The run could not go on; ``time`` (s) is when it stopped, ``rows`` how many rows are valid."""

    def __init__(self, message: str, time: float, rows: int):
        self.time, self.rows = time, rows
        super().__init__(f"t = {time:.4f} s: {message}")


@dataclass
class RunInfo:
    """What a run did besides its columns."""

    wall_time_s: float
    rows: int
    plant: str
    fmi_version: str
    missing_outputs: tuple[str, ...]
    degenerate_steps: int


def default_plant(fmi_version: str = "3.0") -> Path:
    """The bundled plant FMU built by ``make fmu``."""
    root = Path(__file__).resolve().parent.parent / "build" / "fmus"
    return root / "Arm2RPlant.fmu" if fmi_version.startswith("3") else root / "fmi2" / "Arm2RPlant.fmu"


def _bind(plant: PlantFMU):
    names = plant.variable_names()
    missing = [n for n in REQUIRED_INPUTS + REQUIRED_OUTPUTS if n not in names]
    if missing:
        raise ValueError(f"plant FMU {plant.path} lacks required variables: {', '.join(missing)} "
                         f"(naming contract: inputs tau[i], outputs q_meas[i])")
    verify = [n for n in VERIFY_OUTPUTS if n in names]
    absent = tuple(n for n in VERIFY_OUTPUTS if n not in names)
    return list(REQUIRED_OUTPUTS) + verify, absent


def simulate(scenario: Scenario, plant_path: Path | None = None, stop_time: float | None = None,
             sink=None, progress=None, loop: str = "auto") -> tuple[RunData, RunInfo]:
    """Run one co-simulation of ``scenario``.

    Parameters
    ----------
    plant_path : Path, optional
        Plant FMU (FMI 2.0 or 3.0); default the bundled FMI 3.0 plant.
    stop_time : float, optional
        Overrides the scenario's stop time, s.
    sink : callable(RunData, int), optional
        Called with the data and the number of valid rows after every :data:`BLOCK` rows
        and at the end (also when the run fails), e.g. an MCAP writer's ``write``.
    progress : callable(float), optional
        Called with the simulated time after every block.
    loop : {"auto", "c", "python"}
        Where the per-step loop runs: ``"c"`` in :mod:`cosim.kernel` (the same FMI and
        controller calls without Python in between), ``"python"`` here; ``"auto"`` takes C
        when the kernel can be built. Both give identical rows.

    Raises
    ------
    SimulationError
        When the plant or the controller fails; rows up to then have reached ``sink``.
    """
    Ts = scenario.sample_time
    stop = scenario.stop_time if stop_time is None else stop_time
    steps = round(stop / Ts)
    plant = PlantFMU(plant_path or default_plant())
    outputs, absent = _bind(plant)
    plant.setup(scenario.plant_parameters, start_time=0.0)
    plant.select(inputs=list(REQUIRED_INPUTS), outputs=outputs)
    controller = Controller(scenario.controller)
    data = RunData.allocate(steps + 1)
    data["t"][:] = np.arange(steps + 1) * Ts
    data["residual.threshold"][:] = scenario.controller.threshold
    raw_plant = np.zeros((steps + 1, len(outputs)))
    raw_ctl = np.zeros(steps + 1, dtype=np.dtype(Output))
    out_view = np.frombuffer(controller.output, dtype=np.dtype(Output))  # aliases the reused C struct
    cols = [VERIFY_OUTPUTS[n] for n in outputs[2:]]
    noise = None
    if scenario.torque_noise > 0:
        noise = np.random.default_rng(scenario.seed).normal(0.0, scenario.torque_noise, size=(steps, 2))
    rows, done, degenerate = 0, 0, 0
    if loop not in ("auto", "c", "python"):
        raise ValueError(f"loop must be 'auto', 'c' or 'python', got {loop!r}")
    kernel = load_kernel() if loop != "python" else None
    if loop == "c" and kernel is None:
        raise RuntimeError(f"the C loop (cosim.kernel) could not be built: {build_error()}")

    def flush():
        nonlocal done
        _materialize(data, raw_plant, raw_ctl, cols, done, rows)
        done = rows
        if sink is not None:
            sink(data, rows)

    start = time.perf_counter()
    try:
        if kernel is not None:
            plan = kernel.plan(plant, controller, Ts, noise)
            report = Report()
            k0 = 0
            while k0 <= steps:
                k1 = min(k0 + BLOCK - k0 % BLOCK, steps + 1)
                mark = plant.log_mark
                code = kernel.run_block(plan, k0, k1, steps, raw_plant, raw_ctl, report)
                degenerate += report.degenerate
                k = report.k
                rows = k1 if code == 0 else k + (code >= 4)  # a failed set/doStep leaves row k valid
                if code:
                    controller.status = report.status
                    _kernel_failure(code, report, plant, mark, k * Ts, rows)
                if rows % BLOCK == 0 and rows <= steps:  # as the Python loop: not after the final row
                    flush()
                    if progress is not None:
                        progress((rows - 1) * Ts + Ts)
                k0 = k1
        else:
            for k in range(steps + 1):
                t = k * Ts
                y = plant.read()
                if not np.isfinite(y).all():
                    raise SimulationError("plant outputs are not finite (the simulation diverged)", t, k)
                raw_plant[k] = y
                out = controller.step(t, y, strict=False)
                if controller.status not in (0, 6):  # 6: degenerate hybrid step, safe hold torque
                    raise SimulationError(f"controller: {ControllerError(controller.status, '').args[0]}", t, k)
                degenerate += controller.status == 6
                raw_ctl[k] = out_view[0]
                rows = k + 1
                if k == steps:
                    break
                tau = out.tau if noise is None else np.asarray(out.tau) + noise[k]
                try:
                    plant.step(t, Ts, tau)
                except RuntimeError as exc:
                    raise SimulationError(f"plant doStep failed: {exc}", t, rows) from None
                if rows % BLOCK == 0:
                    flush()
                    if progress is not None:
                        progress(t + Ts)
    finally:
        flush()
        plant.close()
    wall = time.perf_counter() - start
    info = RunInfo(wall, rows, str(plant.path), plant.fmi_version, absent, degenerate)
    return data, info


def _kernel_failure(code: int, report: Report, plant: PlantFMU, mark: int, t: float, rows: int) -> None:
    """Raise what the Python loop raises for the same failure."""
    if code == 1:
        raise SimulationError("plant outputs are not finite (the simulation diverged)", t, rows)
    if code == 2:
        raise SimulationError(f"controller: {ControllerError(report.status, '').args[0]}", t, rows)
    names = ("fmi3GetFloat64", "fmi3GetInt32", "fmi3GetBoolean") if plant.fmi_version.startswith("3") else (
        "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean")
    if code == 3:
        raise plant.failure(names[report.failed_call], mark)
    if code in (4, 5):
        fmi3 = plant.fmi_version.startswith("3")
        name = ("fmi3SetFloat64" if fmi3 else "fmi2SetReal") if code == 4 else ("fmi3DoStep" if fmi3 else "fmi2DoStep")
        raise SimulationError(f"plant doStep failed: {plant.failure(name, mark, t)}", t, rows)
    raise RuntimeError(f"cosim kernel: {CODES.get(code, code)}")


def _materialize(data: RunData, raw_plant, raw_ctl, cols, a: int, b: int) -> None:
    """Copy rows ``a:b`` of the raw per-step records into the named columns."""
    if b <= a:
        return
    y, c = raw_plant[a:b], raw_ctl[a:b]
    data["state.q_meas"][a:b] = y[:, :2]
    for j, (col, idx) in enumerate(cols, start=2):
        if idx is None:
            data[col][a:b] = y[:, j]
        else:
            data[col][a:b, idx] = y[:, j]
    for name in ("tau", "dq_est", "f", "f_d", "mode", "detected_link"):
        data[f"command.{name}"][a:b] = c[name] if c[name].ndim == 1 else c[name][:, :2]
    data["command.s"][a:b], data["command.s_d"][a:b] = c["s"][:, 0], c["s_d"][:, 0]
    data["residual.r"][a:b] = c["r"][:, :2]
    est = c["estimate"]
    data["estimate.link"][a:b] = est[:, 0].astype(np.int32)
    for j, name in enumerate(("distance", "force_normal", "force_tangential", "moment"), start=1):
        data[f"estimate.{name}"][a:b] = est[:, j]
    data["estimate.identifiable"][a:b] = est[:, 5] > 0.5
