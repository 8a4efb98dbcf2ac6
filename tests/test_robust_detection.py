"""Robust detection on a plant with Coulomb friction: why contacts were missed and mis-isolated, and the fixes.

The robust campaign (cosim/campaigns/robust.toml) missed link-1 hits whose true contact
torque was 3.5-9 times theta_0, because the fitted threshold term ``b |tau - g|`` rose with
the controller's push against the obstacle, and isolated link-1 hits as link 2, because the
Coulomb compensation at the noisy velocity estimate of a creeping joint flipped sign. The
references here: closed forms of the fit (a linear program whose optimum is known), a known
noise level, and co-simulations of two of the campaign's draws against the plant's true
contact torque.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from codegen.robot_file import load_robot, read_toml
from cosim.identify import cache
from cosim.identify.experiment import Record
from cosim.identify.thresholds import NOISE_VELOCITIES, basis, bound, stick_shape, velocity_noise
from cosim.master import simulate
from cosim.scenario import from_mapping, scenario_path
from cosim.summary import summarize
from symbolic.functions import build


def test_the_fitted_bound_is_the_least_floor_and_slope_over_the_margin_times_the_residual():
    # residuals on the line 0.012 + 0.004 |v| over |v| in [0, 2]: the least-mean bound over 1.5 times them is the
    # line itself scaled (any other vertex of the program costs more), and no floor falls below theta_0
    v = np.column_stack([np.linspace(-2.0, 2.0, 801), np.linspace(0.0, 1.0, 801)])
    r = np.column_stack([0.012 + 0.004 * np.abs(v[:, 0]), np.full(801, 0.005)])
    floor, stick, _, a = bound(r, v, np.array([0.01, 0.02]), 1.5)
    assert floor == pytest.approx([0.018, 0.02], abs=1e-12)
    assert a == pytest.approx([0.006, 0.0], abs=1e-12)
    assert stick == pytest.approx([0.0, 0.0], abs=1e-12)
    assert np.all(floor[None, :] + a[None, :] * np.abs(v) >= 1.5 * np.abs(r) - 1e-12)


def test_a_residual_high_only_at_standstill_raises_the_bound_there_alone():
    # 0.02 N m within 0.05 rad/s of rest, 0.008 N m elsewhere: with the standstill term of width 0.05 rad/s the
    # least-mean bound is 1.5 x 0.008 = 0.012 N m plus D = 0.018 N m at rest (covering 0.03 N m at v = 0, and
    # at the edge of the band the residual's shape, of the same width, is the term's); a wider term costs more
    v = np.linspace(-2.0, 2.0, 4001)[:, None]
    r = np.where(np.abs(v) < 0.05, 0.008 + 0.012 * (1 - np.abs(v) / 0.05), 0.008)
    floor, stick, v_w, a = bound(r, v, np.array([0.01]), 1.5, widths=(0.05, 0.1, 0.2))
    assert (floor[0], stick[0], v_w[0], a[0]) == pytest.approx((0.012, 0.018, 0.05, 0.0), abs=1e-9)
    theta = floor + stick * stick_shape(v, v_w) + a * np.abs(v)
    assert np.all(theta >= 1.5 * r - 1e-12)
    # without the term (width 0: a floor alone) the bound covers the standstill peak at every speed
    assert bound(r, v, np.array([0.01]), 1.5)[0][0] > 0.012


def test_the_standstill_term_is_at_least_the_coulomb_coefficient_even_with_nothing_to_cover():
    # a residual under theta_0 / margin everywhere: nothing to cover, yet at rest the faded compensation may leave
    # up to c_i, so D_i = c_i (0.015 N m) at the narrowest width (the least mean), the floor theta_0 and a = 0
    v = np.linspace(-2.0, 2.0, 4001)[:, None]
    floor, stick, v_w, a = bound(np.full_like(v, 0.005), v, np.array([0.02]), 1.5, (0.05, 0.1), stick_min=[0.015])
    assert (floor[0], stick[0], v_w[0], a[0]) == pytest.approx((0.02, 0.015, 0.05, 0.0), abs=1e-12)
    # with something to cover at rest beyond c_i, D grows past it (the first test's residual: D = 0.018 N m)
    r = np.where(np.abs(v) < 0.05, 0.008 + 0.012 * (1 - np.abs(v) / 0.05), 0.008)
    assert bound(r, v, np.array([0.01]), 1.5, (0.05,), stick_min=[0.01])[1][0] == pytest.approx(0.018, abs=1e-9)


@pytest.mark.parametrize("robot_name", ["arm2r", "arm3r"])
def test_the_fitted_columns_are_the_generated_threshold_laws_terms(robot_name):
    # the linear program fits theta_0, D and a over basis(); the generated law (b = 0) weighs exactly these columns
    robot = load_robot(robot_name)
    law = next(f for f in build(robot)["laws"] if f.name() == f"{robot.name}_threshold")
    rng = np.random.default_rng(3)
    n = robot.n
    q, tau = rng.normal(size=n), rng.normal(size=n)
    coefs, v_w = rng.uniform(0.001, 0.1, (3, n)), rng.uniform(0.01, 0.1, n)
    v = v_w * np.resize([0.4, -1.5, -0.7], n)  # inside and outside the standstill band
    theta = np.array(law(q, v, tau, robot.vector(), coefs[0], coefs[2], np.zeros(n), coefs[1], v_w)).ravel()
    assert theta == pytest.approx(np.einsum("ij,ji->i", basis(v, v_w), coefs), rel=1e-15, abs=0)
    assert basis(v, v_w)[:2, 1] == pytest.approx([0.6, 0.0], abs=1e-15)


def test_the_velocity_noise_is_the_estimates_rms_about_the_filtered_encoders():
    t = np.arange(10000) * 1e-3
    q = np.column_stack([0.5 * np.sin(2 * np.pi * 0.2 * t), 0.3 * np.cos(2 * np.pi * 0.3 * t)])
    dq = np.column_stack([0.2 * np.pi * np.cos(2 * np.pi * 0.2 * t), -0.18 * np.pi * np.sin(2 * np.pi * 0.3 * t)])
    step = np.array([np.pi / 4096, np.pi / 2048])
    record = Record(t, np.round(q / step) * step, np.zeros_like(q), q, dq)
    sigma = np.array([0.008, 0.014])  # rad/s: what the campaign's observer shows at these resolutions
    v_hat = dq + np.random.default_rng(1).normal(0.0, 1.0, q.shape) * sigma
    assert velocity_noise(record, v_hat, 5.0) == pytest.approx(sigma, rel=0.03)


def test_an_identification_of_an_older_method_is_not_read_from_the_cache(monkeypatch):
    raw = read_toml(scenario_path("rough"))
    key = cache.plant_key(raw)
    monkeypatch.setattr(cache, "METHOD", cache.METHOD - 1)
    assert cache.plant_key(raw) != key


#: Two draws of the robust campaign (runs 79438cc9ff237081 and 40d249af8c061b45 before the fix): the controller's
#: model 10 % light, Coulomb friction 0.02 N m on both joints; payload (kg), free motion, a link-1 obstacle
#: (centre m, radius m, stiffness N/m) and the run's seed
_PLANT = {"friction_coulomb": [0.02, 0.02], "friction_viscous": [0.01, 0.005]}
_DRAWS = {
    # missed: theta_1 rose to 0.05-0.13 N m with b_1 |tau_1 - g_1| while the true contact torque peaked at 0.11
    "missed": (0.0146, {"q_d": [1.509025861901188, 0.08202064586870628], "omega": 3.3805507992527506},
               {"center": [0.08224763487911298, -0.05605540669161083], "radius": 0.03479795663927817,
                "stiffness": 122.10729647236809}, 1619946324),
    # isolated as link 2: |r_2| reached 0.0199 N m with no torque on joint 2, v_hat_2 changing sign 99 times
    "link 2": (0.0, {"q_d": [1.3771379854026211, 0.052393637025651446], "omega": 3.091615412784565},
               {"center": [0.08554262253854636, -0.04704103778868714], "radius": 0.0339737546930707,
                "stiffness": 209.1761010077775}, 1146406094),
}


def _draw(name: str) -> dict:
    payload, free_motion, obstacle, seed = _DRAWS[name]
    raw = copy.deepcopy(read_toml(scenario_path("paper")))
    raw["stop_time"], raw["seed"] = 2.0, seed
    raw["plant"].update(_PLANT, payload=payload, obstacles=[obstacle])
    raw["controller"].update(mass_scale=0.9, inertia_scale=0.9, model="identified", threshold_mode="dynamic")
    raw["controller"]["free_motion"].update(free_motion)
    return raw


@pytest.mark.slow
@pytest.mark.cosim
@pytest.mark.parametrize("name", list(_DRAWS))
def test_a_link1_hit_on_a_plant_with_coulomb_friction_is_detected_and_isolated(name, tmp_path, monkeypatch):
    monkeypatch.setattr(cache, "CACHE", tmp_path / "cache")
    mapping = cache.identified_mapping(_draw(name), f"{name}.toml")
    assert mapping["controller"]["threshold_torque"] == [0.0, 0.0]  # the bound does not grow with the push
    scenario = from_mapping(mapping, f"{name}.toml")
    assert scenario.controller.friction[-1] >= NOISE_VELOCITIES * 0.005  # smoothing over the estimate's noise
    data, info = simulate(scenario)
    s = summarize(data, scenario.robot, scenario.controller.v_threshold, info.wall_time_s)
    hit = np.flatnonzero(data["contact.active"])[0]
    window = slice(hit, hit + 100)
    # the contact is well above theta_0 on joint 1 and absent on joint 2 (the reference: the plant's own torque)
    assert np.max(np.abs(data["contact.tau_contact"][window, 0])) > 3 * 0.02
    assert np.max(np.abs(data["contact.tau_contact"][window, 1])) == 0.0
    assert s["t_detect"] is not None and s["t_detect"] >= s["t_first_contact"]  # no alarm before the contact
    assert s["detection_delay"] < 0.1
    assert s["isolated_link"] == 1
