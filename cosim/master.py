"""The co-simulation master: every sample, encoder readings to the compiled controller, its torque to the plant FMU.

Per control step k (time t = k Ts): read the plant's outputs, call the controller library
(``codegen.binding.Controller``, the C code, not Python) with ``t`` and ``q_meas`` only,
set ``tau`` (plus optional Gaussian torque noise) on the plant, and ``doStep`` it by Ts.
Every row goes into a preallocated :class:`RunData`; an optional log sink receives rows
in blocks as they are produced. A plant that diverges (non-finite outputs or an FMU error)
stops the run with :class:`SimulationError` naming the time, after the rows so far have
been handed to the sink.

The plant is any co-simulation FMU (FMI 2.0 or 3.0) with inputs ``tau[i]`` and outputs
``q_meas[i]``; the verification outputs of the bundled plant (:func:`verify_outputs`) are
logged when the FMU has them.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.binding import Controller
from codegen.robot_file import DEFAULT_ROBOT
from symbolic.identification import IDENT_OUTPUTS

from .engines import DEFAULT_ENGINE, plant_fmu
from .kernel import CODES, Report, build_error, load_kernel
from .plant.fmu import PlantFMU
from .run_data import RunData
from .scenario import Scenario

__all__ = [
    "BLOCK",
    "GEOMETRY_ONLY",
    "RunInfo",
    "SimulationError",
    "default_plant",
    "required_inputs",
    "required_outputs",
    "simulate",
    "verify_outputs",
]

#: Rows handed to the log sink at once (1 s of a 1 kHz run).
BLOCK = 1000
_CONTACT_SCALARS = ("active", "link", "force", "x", "y", "z", "angle")
#: Outputs only one kind of plant has (a planar arm's contour angle, a spatial arm's z): not reported missing.
GEOMETRY_ONLY = ("contact.z", "contact.angle")


def required_inputs(n: int) -> tuple[str, ...]:
    """The plant inputs the master sets: ``tau[1..n]`` (N m)."""
    return tuple(f"tau[{i}]" for i in range(1, n + 1))


def required_outputs(n: int) -> tuple[str, ...]:
    """The plant outputs the controller reads: ``q_meas[1..n]`` (rad)."""
    return tuple(f"q_meas[{i}]" for i in range(1, n + 1))


def verify_outputs(n: int) -> dict[str, tuple[str, int | None]]:
    """Plant output name -> (column, index within the column or None for a scalar column)."""
    out = {f"{name}[{i + 1}]": (col, i) for name, col in (("q", "state.q"), ("dq", "state.dq"),
                                                         ("tau_contact", "contact.tau_contact")) for i in range(n)}
    return out | {f"contact.{k}": (f"contact.{k}", None) for k in _CONTACT_SCALARS}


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


def default_plant(fmi_version: str = "3.0", robot: str = DEFAULT_ROBOT, engine: str = DEFAULT_ENGINE) -> Path:
    """The bundled plant FMU of ``robot`` on ``engine`` built by ``make fmu [ENGINE=mujoco]`` (its sanitized
    build under ``SENSORLESS_SANITIZE=1``, as for every default path: :func:`codegen.build.sanitized`)."""
    return plant_fmu(robot, engine, "3.0" if fmi_version.startswith("3") else "2.0")


def _bind(plant: PlantFMU, n: int):
    names = plant.variable_names()
    missing = [v for v in required_inputs(n) + required_outputs(n) if v not in names]
    if missing:
        raise ValueError(f"plant FMU {plant.path} lacks required variables: {', '.join(missing)} "
                         f"(naming contract for {n} joints: inputs tau[i], outputs q_meas[i])")
    verify = [v for v in verify_outputs(n) if v in names]
    absent = tuple(v for v in verify_outputs(n) if v not in names and v not in GEOMETRY_ONLY)
    return list(required_outputs(n)) + verify, absent


def simulate(scenario: Scenario, plant_path: Path | None = None, stop_time: float | None = None,
             sink=None, progress=None, loop: str = "auto", plant: PlantFMU | None = None,
             zeros=None) -> tuple[RunData, RunInfo]:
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
    plant : PlantFMU, optional
        An open instance of the plant FMU to run instead of opening ``plant_path``: it is reset
        (FMI reset: back to its start values) and set up afresh, and left open (a campaign worker
        keeps one for all its runs, :mod:`cosim.campaign.worker`).
    zeros : callable(shape, dtype), optional
        Makes the zero-filled columns of the returned data (:meth:`RunData.allocate`); default ``numpy.zeros``.

    Raises
    ------
    SimulationError
        When the plant or the controller fails; rows up to then have reached ``sink``.
    """
    Ts = scenario.sample_time
    stop = scenario.stop_time if stop_time is None else stop_time
    steps = round(stop / Ts)
    n = scenario.robot.n
    own = plant is None
    if own:
        plant = PlantFMU(plant_path or default_plant(robot=scenario.robot.name, engine=scenario.engine))
    outputs, absent = _bind(plant, n)
    plant.setup(scenario.plant_parameters, start_time=0.0)
    plant.select(inputs=list(required_inputs(n)), outputs=outputs)
    controller = Controller(scenario.controller)
    data = RunData.allocate(steps + 1, n, zeros or np.zeros)
    data["t"][:] = np.arange(steps + 1) * Ts
    raw_plant = np.zeros((steps + 1, len(outputs)))
    output_type = controller.structs.Output
    raw_ctl = np.zeros(steps + 1, dtype=np.dtype(output_type))
    out_view = np.frombuffer(controller.output, dtype=np.dtype(output_type))  # aliases the reused C struct
    cols = [verify_outputs(n)[v] for v in outputs[n:]]
    noise = None
    if scenario.torque_noise > 0:
        noise = np.random.default_rng(scenario.seed).normal(0.0, scenario.torque_noise, size=(steps, n))
    rows, done, degenerate = 0, 0, 0
    if loop not in ("auto", "c", "python"):
        raise ValueError(f"loop must be 'auto', 'c' or 'python', got {loop!r}")
    kernel = load_kernel(scenario.robot.name) if loop != "python" else None
    if loop == "c" and kernel is None:
        raise RuntimeError(f"the C loop (cosim.kernel) could not be built: {build_error()}")

    def flush(upto: int):
        nonlocal done
        _materialize(data, raw_plant, raw_ctl, cols, done, upto)
        done = upto
        if sink is not None:
            sink(data, upto)

    # the C loop releases the GIL: the sink writes block k on a second thread while block k + 1 runs; each
    # hand-over waits for the one before, so the sink sees blocks in order and a kill loses what it would
    background = ThreadPoolExecutor(1, thread_name_prefix="sink") if kernel is not None and sink else None
    handed = None

    def hand_over():
        nonlocal handed
        if handed is not None:
            handed, pending = None, handed
            pending.result()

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
                    _kernel_failure(code, report, plant, controller, mark, k * Ts, rows)
                # as the Python loop: not after the final row; rows nobody reads yet wait for the last flush
                if rows % BLOCK == 0 and rows <= steps and (sink is not None or progress is not None):
                    hand_over()
                    if background is None:
                        flush(rows)
                    else:
                        handed = background.submit(flush, rows)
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
                    raise SimulationError(str(controller.error(controller.status)), t, k)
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
                    flush(rows)
                    if progress is not None:
                        progress(t + Ts)
    finally:
        try:
            hand_over()
        finally:
            if background is not None:
                background.shutdown()
            flush(rows)
        if own:
            plant.close()
    wall = time.perf_counter() - start
    info = RunInfo(wall, rows, str(plant.path), plant.fmi_version, absent, degenerate)
    return data, info


def _kernel_failure(code: int, report: Report, plant: PlantFMU, controller: Controller, mark: int, t: float,
                    rows: int) -> None:
    """Raise what the Python loop raises for the same failure."""
    if code == 1:
        raise SimulationError("plant outputs are not finite (the simulation diverged)", t, rows)
    if code == 2:
        raise SimulationError(str(controller.error(report.status)), t, rows)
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
    y, c, n = raw_plant[a:b], raw_ctl[a:b], data.joints
    data["state.q_meas"][a:b] = y[:, :n]
    for j, (col, idx) in enumerate(cols, start=n):
        if idx is None:
            data[col][a:b] = y[:, j]
        else:
            data[col][a:b, idx] = y[:, j]
    for name in ("tau", "dq_est", "f", "f_d", "mode", "detected_link"):
        data[f"command.{name}"][a:b] = c[name]
    m = n - 1  # s of eq. (12) has n - 1 components; a two-joint arm's is a scalar column
    data["command.s"][a:b] = c["s"][:, 0] if m == 1 else c["s"][:, :m]
    data["command.s_d"][a:b] = c["s_d"][:, 0] if m == 1 else c["s_d"][:, :m]
    data["residual.r"][a:b] = c["r"]
    data["residual.threshold"][a:b] = c["threshold"]
    _materialize_estimate(data, c["estimate"], c["r"], a, b)


def _materialize_estimate(data: RunData, est: np.ndarray, r: np.ndarray, a: int, b: int) -> None:
    """The contact estimate's columns from the law's vector: the planar layout (:data:`IDENT_OUTPUTS`) or the
    spatial one (:data:`IDENT_SPATIAL_OUTPUTS`, told apart by its length); what a layout lacks is NaN."""
    link = est[:, 0].astype(np.int32)
    data["estimate.link"][a:b] = link
    if est.shape[1] == len(IDENT_OUTPUTS):
        for j, name in enumerate(IDENT_OUTPUTS[1:-1], start=1):
            data[f"estimate.{name}"][a:b] = est[:, j]
        for axis in "xyz":
            data[f"estimate.force_{axis}"][a:b] = np.nan
    else:
        from symbolic.spatial_identification import IDENT_SPATIAL_OUTPUTS  # its import loads ADAM: spatial arms only

        fields = dict(zip(IDENT_SPATIAL_OUTPUTS, est.T, strict=True))
        for name in ("distance", "force_normal", "force_tangential"):
            data[f"estimate.{name}"][a:b] = np.nan
        for axis in "xyz":
            data[f"estimate.force_{axis}"][a:b] = fields[f"force_{axis}"]
        rows = np.arange(len(link))
        data["estimate.moment"][a:b] = np.where(link > 0, r[rows, np.clip(link - 1, 0, r.shape[1] - 1)], 0.0)
    data["estimate.identifiable"][a:b] = est[:, -1] > 0.5
