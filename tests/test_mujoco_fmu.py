"""The MuJoCo plant FMU as a standard FMU, both FMI versions: what any master may rely on.

fmpy's validation; reset; get/set/serialize of the FMU state (MuJoCo's integration state plus
the values and mode) giving the same trajectory, also restored into a fresh instance; two
instances with different parameters in one process; every bad parameter refused with a
message naming it; a non-finite input or a state that blows up is an error status, not a crash.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import extract
from fmpy.validation import validate_fmu

from cosim.plant import mujoco_build
from cosim.plant.fmu import PlantError, PlantFMU

pytestmark = [pytest.mark.compiler]
VERSIONS = ["3.0", "2.0"]
# the paper's circle in reach of link 2, a torque that drives the arm into it: contact from ~0.4 s
PAPER = {"obstacle[1].center_x": 0.4, "obstacle[1].center_y": 0.0, "obstacle[1].radius": 0.2,
         "obstacle[1].stiffness": 50.0, "obstacle[1].damping": 0.5}
PUSH = (0.25, 0.0)


class Unpacked:
    """An FMU unpacked once (8 MB with MuJoCo): ``PlantFMU``s opened on its folder."""

    def __init__(self, path, folder):
        self.path, self.folder = path, str(extract(str(path), str(folder)))

    def __call__(self) -> PlantFMU:
        return PlantFMU(self.path, unzip_dir=self.folder)


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    return {(robot, v): Unpacked(mujoco_build.build_fmu(v, robot=robot), tmp_path_factory.mktemp(f"{robot}{v}"))
            for robot in ("arm2r", "panda") for v in VERSIONS}


def run(plant: PlantFMU, n: int, t0: float, steps: int, tau, h: float = 1e-3) -> np.ndarray:
    """Outputs (q, dq, tau_contact, contact.force) after each of ``steps`` steps from ``t0``."""
    out = []
    for k in range(steps):
        plant.step(t0 + k * h, h, tau)
        out.append(plant.read())
    return np.array(out)


def opened(fmu: Unpacked, n: int, parameters: dict) -> PlantFMU:
    plant = fmu()
    plant.setup(parameters)
    plant.select([f"tau[{i}]" for i in range(1, n + 1)],
                 [*(f"{name}[{i}]" for name in ("q", "dq", "tau_contact") for i in range(1, n + 1)), "contact.force"])
    return plant


@pytest.mark.parametrize("version", VERSIONS)
def test_validate_fmu_finds_no_problem(fmus, version):
    assert validate_fmu(str(fmus["arm2r", version].path)) == []
    assert validate_fmu(str(fmus["panda", version].path)) == []


@pytest.mark.parametrize("version", VERSIONS)
def test_reset_gives_the_same_run_again(fmus, version):
    with opened(fmus["arm2r", version], 2, PAPER) as plant:
        first = run(plant, 2, 0.0, 600, PUSH)
        plant.reset()
        plant.setup(PAPER)
        again = run(plant, 2, 0.0, 600, PUSH)
    assert first[:, -1].max() > 0.05  # the contact happened
    np.testing.assert_array_equal(first, again)


@pytest.mark.parametrize(("robot", "version"), [("arm2r", v) for v in VERSIONS] + [("panda", "3.0")])
def test_state_get_set_and_serialize_repeat_the_trajectory(fmus, robot, version):
    n = 2 if robot == "arm2r" else 7
    params = PAPER if robot == "arm2r" else {"q_start[2]": 0.5, "q_start[4]": -1.5}
    tau = PUSH if robot == "arm2r" else np.zeros(7)
    with opened(fmus[robot, version], n, params) as plant:
        run(plant, n, 0.0, 300, tau)
        state = plant.get_state()
        blob = plant.serialize_state(state)
        ahead = run(plant, n, 0.3, 300, tau)
        plant.set_state(state)
        np.testing.assert_array_equal(run(plant, n, 0.3, 300, tau), ahead)
        restored = plant.deserialize_state(blob)
        plant.set_state(restored)
        np.testing.assert_array_equal(run(plant, n, 0.3, 300, tau), ahead)
        plant.free_state(state)
        plant.free_state(restored)
    with fmus[robot, version]() as fresh:  # instantiated only: the state brings its parameters
        fresh.select([f"tau[{i}]" for i in range(1, n + 1)],
                     [*(f"{m}[{i}]" for m in ("q", "dq", "tau_contact") for i in range(1, n + 1)), "contact.force"])
        state = fresh.deserialize_state(blob)
        fresh.set_state(state)
        fresh._initialized = True  # stepped directly from the restored Step Mode
        np.testing.assert_array_equal(run(fresh, n, 0.3, 300, tau), ahead)
        fresh.free_state(state)


@pytest.mark.parametrize("version", VERSIONS)
def test_two_instances_do_not_interfere(fmus, version):
    other = {"q_start[1]": 1.0, "g0": 3.7, "friction_viscous[2]": 0.01}
    with opened(fmus["arm2r", version], 2, PAPER) as a:
        alone_a = run(a, 2, 0.0, 400, PUSH)
    with opened(fmus["arm2r", version], 2, other) as b:
        alone_b = run(b, 2, 0.0, 400, (0.0, 0.0))
    with opened(fmus["arm2r", version], 2, PAPER) as a, opened(fmus["arm2r", version], 2, other) as b:
        both_a, both_b = [], []
        for k in range(400):
            a.step(k * 1e-3, 1e-3, PUSH)
            b.step(k * 1e-3, 1e-3, (0.0, 0.0))
            both_a.append(a.read())
            both_b.append(b.read())
    np.testing.assert_array_equal(np.array(both_a), alone_a)
    np.testing.assert_array_equal(np.array(both_b), alone_b)
    assert not np.allclose(alone_a[:, :2], alone_b[:, :2])


BAD = [
    ({"obstacle[1].radius": -0.1}, "obstacle[1].radius"),
    ({**PAPER, "obstacle[1].stiffness": 0.0}, "obstacle[1].stiffness"),
    ({**PAPER, "obstacle[1].center_x": 0.1}, "obstacle[1].center_x"),  # the circle holds the base
    ({"obstacle[2].shape": 1, "obstacle[2].radius": 0.05, "obstacle[2].stiffness": 10.0, "obstacle[2].center_x": 1.0},
     "obstacle[2].half_size_z"),
    ({"obstacle[3].shape": 7}, "obstacle[3].shape"),
    ({"integration_step": 0.0}, "integration_step"),
    ({"integration_step": -1e-3}, "integration_step"),
    ({"integrator": 4}, "integrator"),
    ({"contact_impedance": 1.0}, "contact_impedance"),
    ({"link_radius": 0.0}, "link_radius"),
    ({"payload": -1.0}, "payload"),
    ({"friction_viscous[1]": -0.1}, "friction_viscous[1]"),
    ({"friction_coulomb[2]": float("nan")}, "friction_coulomb[2]"),
    ({"m[2]": 0.0}, "m[2]"),
]


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize(("parameters", "name"), BAD, ids=[name for _, name in BAD])
def test_a_bad_parameter_is_refused_naming_it(fmus, version, parameters, name):
    with fmus["arm2r", version]() as plant, pytest.raises(PlantError, match=name.replace("[", r"\[")):
        plant.setup(parameters)


@pytest.mark.parametrize("version", VERSIONS)
def test_a_non_finite_input_is_an_error_and_the_instance_survives(fmus, version):
    with opened(fmus["arm2r", version], 2, PAPER) as plant:
        run(plant, 2, 0.0, 10, PUSH)
        with pytest.raises(PlantError, match=r"tau\[2\]"):
            plant.step(0.01, 1e-3, (0.0, float("nan")))
        run(plant, 2, 0.01, 10, PUSH)  # the bad value was not taken


@pytest.mark.parametrize("version", VERSIONS)
def test_a_state_that_blows_up_is_an_error_not_a_crash(fmus, version, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with opened(fmus["arm2r", version], 2, {}) as plant:
        with pytest.raises(PlantError, match="state"):
            for k in range(1000):
                plant.step(k * 1e-3, 1e-3, (1e300, -1e300))
        assert any("MuJoCo" in m or "not finite" in m for m in plant.messages)
        with pytest.raises(PlantError, match="not in Error"):
            plant.step((k + 1) * 1e-3, 1e-3, (0.0, 0.0))
    assert list(tmp_path.iterdir()) == []  # MuJoCo wrote no MUJOCO_LOG.TXT


@pytest.mark.parametrize("version", VERSIONS)
def test_the_model_is_read_from_the_resource_location_the_master_gives(fmus, version, tmp_path):
    """Unpacked under a folder with a space and a '%' (FMI 2 passes a file URI, %-escaped: decoded), the
    FMU loads; without its MJCF, instantiation fails with a message naming the file."""
    folder = tmp_path / "a b%c"
    extract(str(fmus["arm2r", version].path), str(folder))
    with PlantFMU(fmus["arm2r", version].path, unzip_dir=folder) as plant:
        plant.setup(PAPER)
    (folder / "resources" / "arm2r.xml").unlink()
    with pytest.raises(PlantError, match=r"resources/arm2r\.xml cannot be read"):
        PlantFMU(fmus["arm2r", version].path, unzip_dir=folder)
