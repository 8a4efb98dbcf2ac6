"""The paper arm's plant FMU arm2r_plant (FMI 3.0 and 2.0) against independent references.

References: scipy ``solve_ivp`` (DOP853, rtol 1e-10) of CasADi functions built here from
:mod:`symbolic` (not from the generated C), the symbolic gravity torque and energy, and a
contact force and torque recomputed by hand in numpy (closest point, normal, Jacobian of the
material point). The FMUs are built once per session with :mod:`cosim.plant.build`.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from fmpy import extract, simulate_fmu
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from codegen.robot_file import load_robot
from cosim.plant.build import build_all, build_fmu, fmu_path
from cosim.plant.fmu import PlantError, PlantFMU
from cosim.scenario import load_scenario
from symbolic import PlanarArm

pytestmark = pytest.mark.compiler

VERSIONS = ("3.0", "2.0")
ROBOT = load_robot("arm2r")
THETA = np.array(ROBOT.vector())
L1, L2 = ROBOT.links[0].l, ROBOT.links[1].l
NO_OBSTACLE = {"obstacle[1].radius": 0.0}
PAPER_PLANT = load_scenario("paper").plant_parameters
STATE = ["q[1]", "q[2]", "dq[1]", "dq[2]"]
ALL_OUT = ["q_meas[1]", "q_meas[2]", *STATE, "tau_contact[1]", "tau_contact[2]", "contact.active", "contact.link",
           "contact.force", "contact.x", "contact.y", "contact.angle", "energy"]


@pytest.fixture(scope="session")
def fmus():
    build_all()
    return {v: fmu_path(v) for v in VERSIONS}


@pytest.fixture(scope="module")
def symbolic_model():
    arm = PlanarArm(2)
    return {
        "ddq": ca.Function("ddq", [arm.q, arm.dq, arm.tau, arm.theta], [arm.forward_dynamics()]),
        "g": ca.Function("g", [arm.q, arm.theta], [arm.g]),
        "E": ca.Function("E", [arm.q, arm.dq, arm.theta], [arm.energy]),
    }


def simulate(path, parameters, duration, h=1e-3, tau=(0.0, 0.0), outputs=ALL_OUT):
    """Outputs after setup and after each step: (times, rows)."""
    with PlantFMU(path) as plant:
        plant.setup(parameters)
        plant.select(["tau[1]", "tau[2]"], outputs)
        steps = round(duration / h)
        rows = [plant.read()]
        for k in range(steps):
            plant.step(k * h, h, tau)
            rows.append(plant.read())
    return np.arange(steps + 1) * h, np.array(rows)


def reference_swing(model, q0, dq0, duration, tau=(0.0, 0.0)):
    def rhs(_t, x):
        return np.concatenate([x[2:], np.array(model["ddq"](x[:2], x[2:], tau, THETA)).ravel()])

    return solve_ivp(rhs, (0.0, duration), [*q0, *dq0], method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True)


def start(q, dq=(0.0, 0.0)):
    """The paper's plant settings (encoders, obstacle, RK4 step) started at ``q``, ``dq``."""
    return PAPER_PLANT | {"q_start[1]": q[0], "q_start[2]": q[1], "dq_start[1]": dq[0], "dq_start[2]": dq[1]}


# ---- dynamics ------------------------------------------------------------------------------

@pytest.mark.cosim
@pytest.mark.parametrize("version", VERSIONS)
def test_free_swing_matches_solve_ivp(fmus, symbolic_model, version):
    q0, dq0 = (1.0, -0.5), (0.3, 0.0)
    t, y = simulate(fmus[version], start(q0, dq0) | NO_OBSTACLE, 2.0, outputs=STATE)
    ref = reference_swing(symbolic_model, q0, dq0, 2.0).sol(t).T
    assert np.max(np.abs(y[:, :2] - ref[:, :2])) < 1e-6
    assert np.max(np.abs(y[:, 2:] - ref[:, 2:])) < 1e-5
    assert np.ptp(y[:, 0]) > 1.0  # it really swings


@pytest.mark.cosim
@pytest.mark.parametrize("h", [1.37e-3, 2.5e-4])
def test_step_not_a_multiple_of_the_integration_step(fmus, symbolic_model, h):
    q0 = (0.8, 0.6)
    t, y = simulate(fmus["3.0"], start(q0) | NO_OBSTACLE, 0.5, h=h, outputs=STATE)
    ref = reference_swing(symbolic_model, q0, (0, 0), t[-1]).sol(t).T
    assert np.max(np.abs(y[:, :2] - ref[:, :2])) < 1e-6


@pytest.mark.cosim
@pytest.mark.parametrize("version", VERSIONS)
def test_holds_still_under_gravity_torque(fmus, symbolic_model, version):
    q0 = (0.7, -0.4)
    tau = np.array(symbolic_model["g"](q0, THETA)).ravel()
    assert np.linalg.norm(tau) > 0.05  # gravity matters here
    _, y = simulate(fmus[version], start(q0) | NO_OBSTACLE, 1.0, tau=tau, outputs=STATE)
    assert np.max(np.abs(y[:, :2] - q0)) < 1e-9
    assert np.max(np.abs(y[:, 2:])) < 1e-9


@pytest.mark.cosim
@pytest.mark.slow
def test_energy_drift_of_a_free_swing_over_10_s(fmus, symbolic_model):
    q0 = (2.0, 0.5)
    _, y = simulate(fmus["3.0"], start(q0) | NO_OBSTACLE, 10.0, outputs=[*STATE, "energy"])
    e0 = float(symbolic_model["E"](q0, (0, 0), THETA))
    e_rest = float(symbolic_model["E"]((0, 0), (0, 0), THETA))
    assert y[0, 4] == pytest.approx(e0, abs=1e-14)
    # Relative to the energy of the swing (above the hanging rest), since E itself can be ~0.
    drift = np.max(np.abs(y[:, 4] - e0)) / (e0 - e_rest)
    assert drift < 1e-6
    assert np.ptp(y[:, 2]) > 5.0


# ---- contact -------------------------------------------------------------------------------

def hand_contact(q, dq, obstacle):
    """Per link (force N, tau_c (2,) N m, point (2,) m) of a circle on both links, by hand."""
    cx, cy, rho, k_c, d_c = obstacle
    c = np.array([cx, cy])
    phi = (q[0], q[0] + q[1])
    u = [np.array([math.sin(p), -math.cos(p)]) for p in phi]
    w = [np.array([math.cos(p), math.sin(p)]) for p in phi]  # d u / d phi
    base = [np.zeros(2), L1 * u[0]]
    out = []
    for k, length in enumerate((L1, L2)):
        t = min(max(float(np.dot(c - base[k], u[k])), 0.0), length)
        point = base[k] + t * u[k]
        dist = np.linalg.norm(point - c)
        normal = (point - c) / dist
        # Jacobian of the material point at distance t along link k (eqs. 9-10)
        J = np.zeros((2, 2))
        if k == 0:
            J[:, 0] = t * w[0]
        else:
            J[:, 0] = L1 * w[0] + t * w[1]
            J[:, 1] = t * w[1]
        delta = rho - dist
        delta_dot = -float(normal @ (J @ dq))
        force = max(0.0, k_c * delta + d_c * delta_dot) if delta > 0 else 0.0
        out.append((force, J.T @ normal * force, point))
    return out


def obstacle_params(slot, obstacle):
    keys = ("center_x", "center_y", "radius", "stiffness", "damping")
    return {f"obstacle[{slot}].{key}": value for key, value in zip(keys, obstacle, strict=True)}


def near_link1(q, t=0.08, offset=0.05, radius=0.06):
    """An obstacle whose circle cuts link 1 at distance t from the base, depth radius - offset."""
    u, n = np.array([math.sin(q[0]), -math.cos(q[0])]), np.array([math.cos(q[0]), math.sin(q[0])])
    c = t * u - offset * n
    return (c[0], c[1], radius, 80.0, 0.0)


CONTACT_CASES = {
    "link2": ((math.pi / 2, 0.5), (0.0, 0.0), {1: (0.4, 0.0, 0.2, 50.0, 0.0)}),
    "link2-damped": ((math.pi / 2, 0.5), (0.3, -0.2), {1: (0.4, 0.0, 0.2, 50.0, 0.7)}),
    "link1": ((1.2, 1.3), (0.0, 0.0), {1: (0.4, 0.0, 0.0, 50.0, 0.0), 3: near_link1((1.2, 1.3))}),
    "both": ((math.pi / 2, 0.5), (0.0, 0.0),
             {1: (0.4, 0.0, 0.0, 50.0, 0.0), 2: (0.4, 0.0, 0.2, 50.0, 0.0), 4: near_link1((math.pi / 2, 0.5))}),
}


@pytest.mark.cosim
@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("case", sorted(CONTACT_CASES))
def test_pushed_in_arm_contact_outputs(fmus, version, case):
    q, dq, obstacles = CONTACT_CASES[case]
    params = start(q, dq)
    for slot, ob in obstacles.items():
        params |= obstacle_params(slot, ob)
    _, y = simulate(fmus[version], params, 0.0)
    out = dict(zip(ALL_OUT, y[0], strict=True))
    tau = np.zeros(2)
    best = (0.0, 0, None, None)
    for ob in obstacles.values():
        if ob[2] == 0:
            continue
        for link, (force, tau_c, point) in enumerate(hand_contact(np.array(q), np.array(dq), ob), start=1):
            tau += tau_c
            if force > best[0]:
                best = (force, link, point, ob)
    force, link, point, ob = best
    expected_link = {"link2": 2, "link2-damped": 2, "link1": 1, "both": 2}[case]
    assert link == expected_link and force > 0.1
    assert out["contact.active"] == 1.0
    assert out["contact.link"] == link
    assert out["contact.force"] == pytest.approx(force, rel=1e-12)
    if ob[4] == 0:  # undamped: F = K_c delta exactly
        assert out["contact.force"] == pytest.approx(ob[3] * (ob[2] - np.linalg.norm(point - ob[:2])), rel=1e-12)
    np.testing.assert_allclose([out["tau_contact[1]"], out["tau_contact[2]"]], tau, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose([out["contact.x"], out["contact.y"]], point, atol=1e-14)
    assert out["contact.angle"] == pytest.approx(math.atan2(point[1] - ob[1], point[0] - ob[0]), abs=1e-12)
    if case == "both":  # the torques of both contacts add up
        single = hand_contact(np.array(q), np.array(dq), obstacles[4])[0][1]
        assert np.linalg.norm(single) > 1e-3 and np.linalg.norm(tau - single) > 1e-3


@pytest.mark.cosim
def test_no_contact_reports_zeros(fmus):
    _, y = simulate(fmus["3.0"], start((0.0, 0.0)), 0.0)
    out = dict(zip(ALL_OUT, y[0], strict=True))
    assert out["contact.active"] == 0 and out["contact.link"] == 0 and out["contact.force"] == 0
    assert out["tau_contact[1]"] == 0 and out["tau_contact[2]"] == 0


# ---- encoder -------------------------------------------------------------------------------

@pytest.mark.cosim
@pytest.mark.parametrize("version", VERSIONS)
def test_encoder_quantisation(fmus, version):
    res = np.array([math.pi / 4096, math.pi / 2048])  # the paper's encoders (Sect. V)
    _, y = simulate(fmus[version], start((1.5, 0.3)) | NO_OBSTACLE, 2.0)
    q_meas, q = y[:, :2], y[:, 2:4]
    assert np.all(np.abs(q_meas - q) <= res / 2 + 1e-15)
    steps = q_meas / res
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert np.any(q_meas != q)
    _, ideal = simulate(fmus[version], start((1.5, 0.3)) | NO_OBSTACLE | {"encoder_resolution[1]": 0.0,
                                                                          "encoder_resolution[2]": 0.0}, 0.1)
    np.testing.assert_array_equal(ideal[:, :2], ideal[:, 2:4])


# ---- FMI behaviour -------------------------------------------------------------------------

@pytest.mark.parametrize("version", VERSIONS)
def test_validate_fmu_finds_no_problem(fmus, version):
    assert validate_fmu(str(fmus[version])) == []


@pytest.mark.cosim
@pytest.mark.parametrize("version", VERSIONS)
def test_fmpy_simulate_fmu_runs_it(fmus, version):
    params = start((1.0, -0.5), (0.3, 0.0)) | NO_OBSTACLE
    result = simulate_fmu(str(fmus[version]), stop_time=0.5, step_size=1e-3, output_interval=1e-3,
                          start_values=params, output=["q[1]", "q[2]"])
    t, y = simulate(fmus[version], params, 0.5, outputs=["q[1]", "q[2]"])
    np.testing.assert_allclose(result["time"], t, atol=1e-12)
    # fmpy computes the communication points its own way: the same steps up to rounding
    np.testing.assert_allclose(np.column_stack([result["q[1]"], result["q[2]"]]), y, rtol=0, atol=1e-12)


def test_build_is_idempotent(fmus):
    before = fmus["3.0"].stat().st_mtime_ns
    assert build_fmu("3.0") == fmus["3.0"]
    assert fmus["3.0"].stat().st_mtime_ns == before


def run_from(plant, t0, steps, h=1e-3, tau=(0.05, -0.02)):
    rows = []
    for k in range(steps):
        plant.step(t0 + k * h, h, tau)
        rows.append(plant.read())
    return np.array(rows)


@pytest.mark.cosim
@pytest.mark.parametrize("version", VERSIONS)
def test_reset_reproduces_the_run(fmus, version):
    params = start((math.pi / 2, 0.2), (0.5, 0.0))  # runs into the default obstacle
    with PlantFMU(fmus[version]) as plant:
        plant.setup(params)
        plant.select(["tau[1]", "tau[2]"], ALL_OUT)
        first = np.vstack([plant.read(), run_from(plant, 0.0, 300)])
        plant.reset()
        plant.setup(params)
        second = np.vstack([plant.read(), run_from(plant, 0.0, 300)])
    assert np.any(first[:, ALL_OUT.index("contact.active")] == 1)
    np.testing.assert_array_equal(first, second)


@pytest.mark.cosim
@pytest.mark.parametrize("version", VERSIONS)
def test_state_rollback_is_bit_exact(fmus, version):
    with PlantFMU(fmus[version]) as plant:
        plant.setup(start((math.pi / 2, 0.2), (0.5, 0.0)))
        plant.select(["tau[1]", "tau[2]"], ALL_OUT)
        run_from(plant, 0.0, 200)
        state = plant.get_state()
        blob = plant.serialize_state(state)
        ahead = run_from(plant, 0.2, 300)
        for _ in range(2):
            plant.set_state(state)
            np.testing.assert_array_equal(run_from(plant, 0.2, 300), ahead)
        restored = plant.deserialize_state(blob)
        plant.set_state(restored)
        np.testing.assert_array_equal(run_from(plant, 0.2, 300), ahead)
        plant.free_state(restored)
        plant.free_state(state)
        with pytest.raises(PlantError, match="not one of this FMU"):
            plant.deserialize_state(blob[:-1])


@pytest.mark.cosim
@pytest.mark.parametrize("version", VERSIONS)
def test_two_instances_in_one_process(fmus, version, tmp_path):
    unzip = extract(str(fmus[version]), str(tmp_path / "fmu"))  # one shared binary: no globals allowed
    a_params = start((1.0, 0.0))
    b_params = start((1.0, 0.0)) | {"m[2]": 0.2, "l[2]": 0.3, "obstacle[1].radius": 0.0}
    alone = {}
    for key, params in (("a", a_params), ("b", b_params)):
        with PlantFMU(fmus[version], unzip_dir=unzip) as p:
            p.setup(params)
            p.select(["tau[1]", "tau[2]"], ALL_OUT)
            alone[key] = run_from(p, 0.0, 200)
    a, b = PlantFMU(fmus[version], "a", unzip_dir=unzip), PlantFMU(fmus[version], "b", unzip_dir=unzip)
    try:
        for p, params in ((a, a_params), (b, b_params)):
            p.setup(params)
            p.select(["tau[1]", "tau[2]"], ALL_OUT)
        rows = {"a": [], "b": []}
        for k in range(200):
            for key, p in (("a", a), ("b", b)):
                p.step(k * 1e-3, 1e-3, (0.05, -0.02))
                rows[key].append(p.read())
    finally:
        a.close()
        b.close()
    np.testing.assert_array_equal(np.array(rows["a"]), alone["a"])
    np.testing.assert_array_equal(np.array(rows["b"]), alone["b"])
    assert np.max(np.abs(alone["a"][:, 2] - alone["b"][:, 2])) > 1e-3


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize(("name", "value", "message"), [
    ("m[1]", -1.0, r"Variable m\[1\] must be > 0, got -1"),
    ("l[2]", 0.0, r"Variable l\[2\] must be > 0, got 0"),
    ("I[1]", float("nan"), r"Variable I\[1\] must be finite, got nan"),
    ("integration_step", 0.0, r"Variable integration_step must be > 0, got 0"),
    ("obstacle[3].stiffness", -5.0, r"Variable obstacle\[3\].stiffness must be >= 0, got -5"),
    ("q_start[2]", float("inf"), r"Variable q_start\[2\] must be finite, got inf"),
])
def test_bad_parameter_is_an_error_naming_it(fmus, version, name, value, message):
    with PlantFMU(fmus[version]) as plant, pytest.raises(PlantError, match=message):
        plant.setup({name: value})


@pytest.mark.parametrize("version", VERSIONS)
def test_calls_in_the_wrong_state_are_errors(fmus, version):
    with PlantFMU(fmus[version]) as plant:
        plant.select(["tau[1]", "tau[2]"], ["q[1]"])
        with pytest.raises(PlantError, match="doStep is not allowed in Instantiated"):
            plant.step(0.0, 1e-3, (0.0, 0.0))
        with pytest.raises(PlantError, match="Getting variables is not allowed in Instantiated"):
            plant.read()
        with pytest.raises(PlantError, match=r"Variable q\[1\] is an output and cannot be set"):
            plant.set({"q[1]": 1.0})
        plant.setup({})
        with pytest.raises(PlantError, match=r"Variable m\[1\] is a fixed parameter"):
            plant.set({"m[1]": 1.0})
        with pytest.raises(PlantError, match=r"Variable tau\[1\] must be finite, got nan"):
            plant.step(0.0, 1e-3, (float("nan"), 0.0))
        with pytest.raises(PlantError, match=r"communication point 0\.5 s is not the FMU time 0 s"):
            plant.step(0.5, 1e-3, (0.0, 0.0))


@pytest.mark.cosim
@pytest.mark.parametrize("version", VERSIONS)
def test_diverging_state_is_an_error_naming_the_time(fmus, version):
    with PlantFMU(fmus[version]) as plant:
        plant.setup(NO_OBSTACLE)
        plant.select(["tau[1]", "tau[2]"], STATE)
        run_from(plant, 0.0, 10, tau=(0.0, 0.0))
        with pytest.raises(PlantError, match=r"not finite at t = 0\.01\d* s \(substep 1 of \d+ from t = 0\.01 s\)"):
            plant.step(0.01, 1e-3, (1e308, -1e308))
        with pytest.raises(PlantError, match=r"tau\[1\] can only be set .*, not in Error"):
            plant.step(0.011, 1e-3, (0.0, 0.0))
        assert np.isfinite(plant.read()).all()  # the state before the failed step, never NaN
