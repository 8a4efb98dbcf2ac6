"""The fused controller step (``<robot>_step``, one generated function for the laws of
``codegen.generate.FUSED_STEP``) gives the outputs of the laws evaluated one by one, and its
fast-math build (the generated file alone) stays within 1e-12 of the strict build.

The reference is the same controller layer built with ``-DSENSORLESS_SEPARATE_LAWS`` (every law its
own generated function, as before the fusion), replayed on the encoder readings of a real run in
every mode (free motion, collision, hybrid), for each velocity estimator and contact model."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from codegen.binding import Controller, ControllerConfig, Mode
from codegen.build import build_controller
from codegen.fused import fuse
from codegen.generate import FUSED_STEP, fused_step, fused_steps
from codegen.robot_file import load_robot
from cosim.master import simulate
from cosim.scenario import load_scenario
from symbolic.functions import build

pytestmark = [pytest.mark.compiler]

FIELDS = ("tau", "r", "dq_est", "s", "s_d", "f", "f_d", "estimate", "mode", "detected_link")
MODE = -2  # the column of the mode in a replay's rows (the last two fields are scalars)


@pytest.fixture(scope="module")
def variants():
    return {v: build_controller("arm2r", variant=v) for v in ("separate", "fast")}


@pytest.fixture(scope="module")
def readings():
    scenario = load_scenario("paper")
    data, _ = simulate(scenario, stop_time=6.0)  # free motion, collision at 0.8 s, hybrid from 3.1 s
    return scenario, np.ascontiguousarray(data["state.q_meas"])


def _replay(cfg, library, q) -> dict[str, np.ndarray]:
    ctl = Controller(cfg, library)
    rows = []
    for k, qk in enumerate(q):
        out = ctl.step(k * cfg.Ts, qk, strict=False)
        rows.append(np.concatenate([np.ravel(getattr(out, f)) for f in FIELDS]).astype(float))
    return np.array(rows)


@pytest.mark.parametrize(("estimator", "contact_model", "threshold_mode"),
                         [("observer", "internal", "fixed"), ("observer", "tip", "fixed"),
                          ("difference", "internal", "fixed"), ("filtered", "tip", "fixed"),
                          ("observer", "internal", "dynamic")])
def test_fused_step_equals_the_laws_one_by_one(variants, readings, estimator, contact_model, threshold_mode):
    """The observer inside the step, the other estimators' estimate given to it, the fixed threshold or the
    dynamic one (inside the step, at the new estimate): the outputs of the laws one by one, bit for bit."""
    scenario, q = readings
    cfg = dataclasses.replace(scenario.controller, estimator=estimator, contact_model=contact_model,
                              threshold_mode=threshold_mode, threshold_velocity=[0.05, 0.05],
                              threshold_torque=[0.02, 0.02])
    fused, separate = _replay(cfg, None, q), _replay(cfg, variants["separate"], q)
    if estimator == "observer":
        assert {Mode.FREE, Mode.COLLISION, Mode.HYBRID} <= set(fused[:, MODE].astype(int).tolist())
    np.testing.assert_array_equal(fused, separate)  # the same operations in the same order


def test_fast_math_build_of_the_step_stays_within_1e_12_of_the_strict_build(variants, readings):
    scenario, q = readings
    strict, fast = _replay(scenario.controller, None, q), _replay(scenario.controller, variants["fast"], q)
    assert np.abs(fast - strict).max() <= 1e-12
    assert (fast[:, MODE] == strict[:, MODE]).all()  # the same mode at every sample


def test_fused_composition_wires_the_residual_into_the_later_laws():
    laws = {f.name().removeprefix("arm2r_"): f for f in build(load_robot("arm2r"))["laws"]}
    step = fused_step(list(laws.values()), "arm2r")
    names = [step.name_in(i) for i in range(step.n_in())]
    assert "r" not in names and "r_prev" in names  # the later laws read the residual's new r
    members = [m if isinstance(m, str) else m[0] for m in FUSED_STEP]
    assert [m for m in members if f"{m}_" in " ".join(step.name_out(i) for i in range(step.n_out()))] == members
    rng = np.random.default_rng(1)
    args = {n: rng.normal(size=step.size_in(n)) for n in names}
    args["theta"] = load_robot("arm2r").vector()
    args["observe"] = args["dynamic"] = 0.0  # the later laws read v_given and threshold0
    out = step(**args)
    np.testing.assert_array_equal(out["velocity_estimate_v"], args["v_given"])
    np.testing.assert_array_equal(out["collision_threshold_threshold"], args["threshold0"])
    integ, r = laws["residual_step"](args["q"], args["v_given"], args["tau_prev"], args["r_prev"], args["integral"],
                                     args["K"], args["Ts"], args["theta"])
    np.testing.assert_allclose(out["residual_step_r"], r, rtol=1e-14)
    np.testing.assert_allclose(out["residual_step_integral_next"], integ, rtol=1e-14)
    est = laws["identify_internal"](args["q"], r, args["threshold0"], args["theta"])
    np.testing.assert_allclose(out["identify_estimate"], est, rtol=1e-12, atol=1e-14)
    # theta folded: the same values, theta no longer read
    folded = fuse("folded", [(m, laws[m]) for m in members if m in laws], {"theta": args["theta"]})
    given = {"v": args["v_given"], "threshold": args["threshold0"], "theta": np.zeros(9)}
    out2 = folded(**{k: v for k, v in {**args, **given}.items() if k in folded.name_in()})
    np.testing.assert_allclose(out2["hybrid_torque_tau"], out["hybrid_torque_tau"], rtol=1e-12)
    assert not ca.depends_on(folded.call(folded.sx_in())[folded.index_out("hybrid_torque_tau")],
                             folded.sx_in(folded.index_in("theta")))


def test_fused_step_observes_the_velocity_with_the_observer_law_and_feeds_it_to_the_laws():
    """observe = dynamic = 1: the step's v is the observer law's v_hat_next and its threshold the dynamic
    law's at that v, bit for bit, over random states, and the residual, the hybrid law and eq. (8) read
    them (each against the law on its own)."""
    params = load_robot("arm2r")
    laws = {f.name().removeprefix("arm2r_"): f for f in build(params)["laws"]}
    step = fused_step(list(laws.values()), "arm2r")
    rng = np.random.default_rng(7)
    for _ in range(20):
        args = {n: rng.normal(size=step.size_in(n)) for n in step.name_in()}
        args.update(theta=params.vector(), observe=1.0, dynamic=1.0, Ts=1e-3, omega=120.0,
                    q_hat=args["q"] + 1e-3 * args["q_hat"], threshold0=np.abs(args["threshold0"]),
                    coef_velocity=np.abs(args["coef_velocity"]), coef_torque=np.abs(args["coef_torque"]),
                    coef_stick=np.abs(args["coef_stick"]), stick_velocity=0.1 + np.abs(args["stick_velocity"]))
        out = step(**args)
        q_hat, v = laws["velocity_observer"](args["q"], args["q_hat"], args["v_hat"], args["tau_prev"], args["r_prev"],
                                             args["omega"], args["Ts"], args["theta"])
        np.testing.assert_array_equal(out["velocity_estimate_v"], v)
        np.testing.assert_array_equal(out["velocity_estimate_q_hat_next"], q_hat)
        thr = laws["threshold"](args["q"], v, args["tau"], args["theta"], args["threshold0"], args["coef_velocity"],
                                args["coef_torque"], args["coef_stick"], args["stick_velocity"])
        np.testing.assert_array_equal(out["collision_threshold_threshold"], thr)
        integ, r = laws["residual_step"](args["q"], v, args["tau_prev"], args["r_prev"], args["integral"], args["K"],
                                         args["Ts"], args["theta"])
        np.testing.assert_array_equal(out["residual_step_integral_next"], integ)
        np.testing.assert_array_equal(out["residual_step_r"], r)
        np.testing.assert_array_equal(out["isolated_link_link"], laws["isolated_link"](r, thr))
        tau = laws["hybrid_torque"](args["q"], v, r, args["s_d"], args["ds_d"], args["f_d"], args["xi"], args["gains"],
                                    args["Ts"], args["theta"])[0]
        np.testing.assert_allclose(out["hybrid_torque_tau"], tau, rtol=1e-12, atol=1e-12)


def test_fused_step_of_the_spatial_arm_equals_the_laws_one_by_one():
    params = load_robot("panda")
    n = params.n
    separate = build_controller("panda", variant="separate")
    q0 = np.array([0.5 * (lo + hi) for lo, hi in params.joint_limits])
    cfg = ControllerConfig(theta=params.vector(), Ts=1e-3, K=[50.0] * n, threshold=1e-4, q_d=list(q0 + 0.2),
                           Kp=[9.0] * n, Kd=[6.0] * n, v_threshold=0.015, dwell=0.05, f_d=0.2, s_amplitude=0.1,
                           s_frequency=0.1, gains=[2.0, 1.0, 0.1, 0.1], observer_omega=120.0, contact_model="tip",
                           robot="panda")
    q = np.tile(q0, (600, 1))  # held still: the holding torque reads as a contact, detects and switches
    fused, sep = _replay(cfg, None, q), _replay(cfg, separate, q)
    assert fused[-1, MODE] == Mode.HYBRID
    np.testing.assert_array_equal(fused, sep)


@pytest.mark.parametrize(("robot", "names"), [("arm2r", ["arm2r_step", "arm2r_step_tip"]), ("arm3r", None),
                                           ("panda", ["panda_step"])])
def test_each_fused_contact_model_has_its_own_step_whose_estimate_is_that_law(robot, names):
    """A planar arm fuses the tip model in a second step (a run with the tip model then evaluates no law on
    its own); its estimate is identify_tip's at the step's own residual and threshold, and its other
    outputs are those of the default step (the same laws)."""
    params = load_robot(robot)
    laws = {f.name(): f for f in build(params)["laws"]}
    steps = fused_steps(list(laws.values()), robot)
    assert [s.name() for s in steps] == (names or [f"{robot}_step", f"{robot}_step_tip"])
    rng = np.random.default_rng(3)
    args = {s: rng.uniform(0.1, 0.6, steps[0].size_in(s)) for s in steps[0].name_in()}
    args.update(theta=params.vector(), observe=1.0, dynamic=0.0, Ts=1e-3, omega=120.0,
                threshold0=np.full(params.n, 1e-6))  # a contact on the last link: the estimate is not 0
    outs = [{k: v.full() for k, v in s.call(args).items()} for s in steps]
    for out in outs[1:]:
        tip = laws[f"{robot}_identify_tip"](args["q"], out["residual_step_r"], out["collision_threshold_threshold"],
                                            args["theta"]).full()
        np.testing.assert_allclose(out["identify_estimate"], tip, rtol=1e-13, atol=1e-15)
        assert not np.allclose(out["identify_estimate"], outs[0]["identify_estimate"])  # not the internal model's
        for key in (k for k in out if k != "identify_estimate"):
            np.testing.assert_array_equal(out[key], outs[0][key])


def test_fold_constants_writes_a_step_that_reads_no_theta_and_refuses_generated(tmp_path, capsys):
    from codegen.generate import main

    assert main(["--robot", "arm2r", "--fold-constants", "--out", str(tmp_path)]) == 0
    folded = (tmp_path / "arm2r_step.c").read_text()
    index = f"arg[{fused_step(build(load_robot('arm2r'))['laws'], 'arm2r').index_in('theta')}]"
    assert index not in folded and "arm2r_step(" in folded
    assert main(["--robot", "arm2r", "--fold-constants"]) == 2
    assert "--fold-constants: give an --out other than generated/" in capsys.readouterr().err
