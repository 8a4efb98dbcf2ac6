"""The plant FMUs under an independent FMI master: fmi-sim (Rust, from crates.io) against fmpy and our master.

fmi-sim shares no code with fmpy or with :mod:`cosim.master`: its own zip and XML reading,
its own FMI calls, CSV in and out (outputs written with round-trip precision). Per planar robot
and FMI version:

- a torque trajectory recorded from a real closed-loop run (:func:`cosim.master.simulate`, what
  ``cosim run`` does; the arm hits its obstacle) is replayed open loop under fmi-sim and under
  fmpy's ``simulate_fmu`` with the same inputs and parameters: every output of both is equal bit
  for bit, and equal to the states, encoder readings and contact logged by the closed loop;
- a constant torque, the same comparison with fmpy.

The scenarios are sampled at 2^-10 s (~1 ms) with an RK4 substep of 2^-13 s: fmpy steps by
differences of its communication points, ``(k+1) h - k h``, which for ``h = 1e-3`` differ from
``h`` in the last bits and, amplified by the contact, move states by ~1e-10 and an encoder
reading by a count; with a binary fraction every master passes the same ``h``.

fmi-sim 0.7.0 refuses the FMI 3.0 model description (``unknown field "unit" in element
"FmiFloat64"``), though ``unit`` is a standard Float64 attribute and fmpy's schema validation
of the file is clean. So fmi-sim gets a copy of the FMI 3.0 FMU whose variables lack that one
attribute (same binary, same everything else); fmpy runs the FMU as built.
"""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu

from codegen.robot_file import read_toml
from cosim.master import GEOMETRY_ONLY, required_outputs, simulate, verify_outputs
from cosim.plant.build import build_fmu, planar_robots
from cosim.scenario import SCENARIOS_DIR, from_mapping

FMI_SIM = shutil.which("fmi-sim") or shutil.which(
    "fmi-sim", path=str(Path(os.environ.get("CARGO_HOME", Path.home() / ".cargo")) / "bin"))
pytestmark = [
    pytest.mark.compiler, pytest.mark.cosim,
    pytest.mark.skipif(FMI_SIM is None, reason="fmi-sim is not installed: `cargo install fmi-sim --locked` "
                                               "(.ci/run installs it)"),
]

ROBOTS = planar_robots()
CASES = [(robot, version) for robot in ROBOTS for version in ("2.0", "3.0")]
REPLAY_TIME = 4.0  # s: free motion, the collision and the contact (paper: ~3 s)
STEP = 2.0 ** -10  # s: communication step (~1 ms) whose multiples are exact binary fractions


def scenario_of(robot: str):
    """The first bundled scenario of ``robot`` with an obstacle, sampled at :data:`STEP` (its RK4 substep
    an eighth of it), so that every master's communication points and step sizes are exact."""
    for path in sorted(SCENARIOS_DIR.glob("*.toml")):
        data = read_toml(path)
        if data.get("robot") == robot and data.get("plant", {}).get("obstacles"):
            data["controller"]["sample_time"] = STEP
            data["plant"]["integration_step"] = STEP / 8
            return from_mapping(data, str(path))
    pytest.fail(f"no bundled scenario of {robot} with an obstacle")


def _text(value) -> str:
    return ("true" if value else "false") if isinstance(value, bool) else repr(value)


def for_fmi_sim(fmu: Path, workdir: Path) -> Path:
    """``fmu`` itself (FMI 2.0), or a copy without the Float64 ``unit`` attributes fmi-sim 0.7.0 cannot read."""
    with zipfile.ZipFile(fmu) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    root = ET.fromstring(members["modelDescription.xml"])
    if root.get("fmiVersion") == "2.0":
        return fmu
    for variable in root.iter("Float64"):
        variable.attrib.pop("unit", None)
    members["modelDescription.xml"] = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    copy = workdir / fmu.name
    with zipfile.ZipFile(copy, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return copy


def run_fmi_sim(fmu: Path, t: np.ndarray, tau: np.ndarray, parameters: dict, h: float,
                workdir: Path) -> dict[str, np.ndarray]:
    """fmi-sim co-simulation of ``fmu`` from 0 to ``t[-1]`` in steps ``h`` with inputs ``tau[i]`` at times ``t``."""
    inputs, outputs = workdir / "inputs.csv", workdir / "outputs.csv"
    with inputs.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["time", *(f"tau[{i + 1}]" for i in range(tau.shape[1]))])
        writer.writerows([_text(float(tk)), *map(_text, map(float, row))] for tk, row in zip(t, tau, strict=True))
    cmd = [FMI_SIM, "--model", str(for_fmi_sim(fmu, workdir)), "-i", str(inputs), "-o", str(outputs), "co-simulation",
           "-s", "0", "-f", _text(float(t[-1])), "--step", _text(h), "--output-interval", _text(h), "-n", "0", "-q"]
    for name, value in parameters.items():
        cmd += ["--init-values", f"{name}={_text(value)}"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, f"fmi-sim failed: {proc.stderr[-2000:]}"
    with outputs.open(newline="") as f:
        header, *rows = list(csv.reader(f))
    flags = {"true": 1.0, "false": 0.0}
    return {name: np.array([float(flags.get(r[j], r[j])) for r in rows]) for j, name in enumerate(header)}


def run_fmpy(fmu: Path, t: np.ndarray, tau: np.ndarray, parameters: dict, h: float,
             outputs: list[str]) -> dict[str, np.ndarray]:
    """fmpy's ``simulate_fmu`` with the same inputs, parameters and step."""
    names = [f"tau[{i + 1}]" for i in range(tau.shape[1])]
    signals = np.zeros(len(t), dtype=[("time", float), *((n, float) for n in names)])
    signals["time"] = t
    for i, name in enumerate(names):
        signals[name] = tau[:, i]
    result = simulate_fmu(str(fmu), start_time=0.0, stop_time=float(t[-1]), step_size=h, output_interval=h,
                          start_values=parameters, input=signals, output=outputs)
    return {"time": result["time"], **{name: result[name].astype(float) for name in outputs}}


@pytest.mark.parametrize(("robot", "version"), CASES)
def test_replay_of_a_recorded_closed_loop(robot, version, tmp_path):
    scenario = scenario_of(robot)
    data, _ = simulate(scenario, stop_time=REPLAY_TIME, loop="python")
    assert np.any(data["contact.active"]), "the recorded run never touches the obstacle"
    assert_replay_identical(build_fmu(version, robot=robot), scenario, data, tmp_path)


def assert_replay_identical(fmu: Path, scenario, data, workdir: Path) -> None:
    """The recorded torque of ``data`` replayed open loop through ``fmu`` under fmi-sim and fmpy: every
    output bit for bit the same in both and the same as the closed loop logged."""
    n, h = scenario.robot.n, scenario.sample_time
    ours = run_fmi_sim(fmu, data["t"], data["command.tau"], scenario.plant_parameters, h, workdir)
    theirs = run_fmpy(fmu, data["t"], data["command.tau"], scenario.plant_parameters, h, list(ours)[1:])
    assert np.array_equal(ours["time"], data["t"])
    columns = {k: v for k, v in verify_outputs(n).items() if k in ours or k not in GEOMETRY_ONLY} | {
        name: ("state.q_meas", i) for i, name in enumerate(required_outputs(n))}  # the native plant has no z
    assert set(columns) < set(ours)
    for name, (column, index) in columns.items():
        logged = data[column] if index is None else data[column][:, index]
        assert np.array_equal(ours[name], logged.astype(float)), f"{name}: fmi-sim differs from the closed loop"
    for name in ours:
        assert np.array_equal(ours[name], theirs[name]), f"{name}: fmi-sim differs from fmpy"


@pytest.mark.parametrize(("robot", "version"), CASES)
def test_constant_torque_is_identical_to_fmpy(robot, version, tmp_path):
    scenario = scenario_of(robot)
    n, h = scenario.robot.n, scenario.sample_time
    t = np.arange(round(2.0 / h) + 1) * h  # 2 s
    tau = np.tile(np.linspace(0.3, -0.1, n), (len(t), 1))  # N m
    fmu = build_fmu(version, robot=robot)
    ours = run_fmi_sim(fmu, t, tau, scenario.plant_parameters, h, tmp_path)
    theirs = run_fmpy(fmu, t, tau, scenario.plant_parameters, h, list(ours)[1:])
    assert np.ptp(ours["q[1]"]) > 0.1  # it moves
    for name in ours:
        assert np.array_equal(ours[name], theirs[name]), f"{name}: fmi-sim differs from fmpy"
