"""The MuJoCo plant FMUs under an independent FMI master: fmi-sim against fmpy (as :mod:`test_fmi_sim`).

The paper's scenario (its circle, encoders and K_c) on the MuJoCo FMU of arm2r, both FMI
versions: a torque recorded from the closed loop through the MuJoCo plant (the arm strikes the
circle) replayed open loop under fmi-sim and under fmpy's ``simulate_fmu`` gives every output
bit for bit the same in both, and the same as the closed loop logged. fmi-sim reads the FMU's
``resources/`` folder from its own unpacking, so this also checks the resource location of
another master. Sampled at 2^-10 s with a MuJoCo timestep of 2^-13 s (see :mod:`test_fmi_sim`).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_fmi_sim import FMI_SIM, REPLAY_TIME, assert_replay_identical, scenario_of

from cosim.master import simulate
from cosim.plant import mujoco_build

pytestmark = [
    pytest.mark.compiler, pytest.mark.cosim,
    pytest.mark.skipif(FMI_SIM is None, reason="fmi-sim is not installed: `cargo install fmi-sim --locked` "
                                               "(.ci/run installs it)"),
]


@pytest.mark.parametrize("version", ["3.0", "2.0"])
def test_mujoco_replay_is_identical_under_fmi_sim_and_fmpy(version, tmp_path):
    scenario = scenario_of("arm2r")
    fmu = mujoco_build.build_fmu(version, robot="arm2r")
    data, _ = simulate(scenario, plant_path=fmu, stop_time=REPLAY_TIME, loop="python")
    assert np.any(data["contact.active"]), "the recorded run never touches the obstacle"
    assert_replay_identical(fmu, scenario, data, tmp_path)
