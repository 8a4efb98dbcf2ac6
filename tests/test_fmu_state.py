"""An FMU state holds everything needed to continue, the mode included (FMI 3.0 and 2.0).

A master may restore a saved state into an instance right after instantiation (fmusim's
``--initial-fmu-state-file`` does): the instance must then read its variables and step on
exactly as the one the state was taken from. Driven through fmpy's own FMI classes, not
through :class:`cosim.plant.fmu.PlantFMU`.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from cosim.plant.build import build_all, fmu_path

pytestmark = [pytest.mark.compiler, pytest.mark.cosim]
H = 1e-3  # s, communication step


@pytest.fixture(scope="module")
def fmus():
    build_all()
    return {v: fmu_path(v) for v in ("3.0", "2.0")}


class Instance:
    """One fmpy instance of the plant with its float inputs and outputs by name."""

    def __init__(self, path, unzip, name: str):
        md = read_model_description(str(path))
        self.fmi3 = md.fmiVersion.startswith("3")
        vr = {v.name: v.valueReference for v in md.modelVariables}
        self.inputs = [vr["tau[1]"], vr["tau[2]"]]
        self.outputs = [vr[n] for n in ("q[1]", "q[2]", "dq[1]", "dq[2]", "q_meas[1]", "q_meas[2]",
                                        "contact.force", "energy")]
        cls, token = (FMU3Slave, md.instantiationToken) if self.fmi3 else (FMU2Slave, md.guid)
        self.fmu = cls(guid=token, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                       instanceName=name)
        self.fmu.instantiate()

    def initialize(self) -> None:
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def read(self) -> np.ndarray:
        get = self.fmu.getFloat64 if self.fmi3 else self.fmu.getReal
        return np.array(get(self.outputs))

    def run(self, t0: float, steps: int) -> np.ndarray:
        """Outputs after each of ``steps`` steps from ``t0`` under a torque that varies with time."""
        put = self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal
        rows = []
        for k in range(steps):
            t = t0 + k * H
            put(self.inputs, [3.0 * np.sin(2.0 * t), 1.5 * np.cos(3.0 * t)])
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=H)
            rows.append(self.read())
        return np.array(rows)

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.mark.parametrize("version", ["3.0", "2.0"])
def test_state_restored_right_after_instantiation_continues_identically(fmus, version, tmp_path):
    unzip = extract(str(fmus[version]), str(tmp_path / "fmu"))
    a = Instance(fmus[version], unzip, "a")
    a.initialize()
    a.run(0.0, 400)
    state = a.fmu.getFMUState()
    blob = a.fmu.serializeFMUState(state) if a.fmi3 else a.fmu.serializeFMUstate(state)
    at_save = a.read()
    ahead = a.run(0.4, 600)
    assert np.ptp(ahead[:, 0]) > 0.05  # the arm moves over the continued span

    b = Instance(fmus[version], unzip, "b")  # fresh: no initialization, the state is all it gets
    restored = b.fmu.deserializeFMUState(bytes(blob)) if b.fmi3 else b.fmu.deSerializeFMUstate(bytes(blob))
    if b.fmi3:
        b.fmu.setFMUState(restored)
    else:
        b.fmu.setFMUstate(restored)
    np.testing.assert_array_equal(b.read(), at_save)  # getting variables is allowed, and they are the state's
    np.testing.assert_array_equal(b.run(0.4, 600), ahead)
    for inst, st in ((a, state), (b, restored)):
        if inst.fmi3:
            inst.fmu.freeFMUState(st)
        else:
            inst.fmu.freeFMUstate(st)
        inst.free()
