"""Frequency analysis: filters, the compiled library's residual, noise prediction, bad input."""

from __future__ import annotations

import dataclasses
import json
import math

import control as ct
import numpy as np
import pytest

from codegen.build import library_path
from cosim.analysis import AnalysisParameterError, run_analysis
from cosim.analysis.compute import NOISE_FACTOR, analyze
from cosim.analysis.filters import (
    bandwidth,
    check_filter_parameters,
    implemented_residual,
    residual_continuous,
    residual_discrete,
    response_at,
)
from cosim.analysis.linearize import linearize_free_motion
from cosim.analysis.loops import f_loop
from cosim.analysis.noise import measured_noise, predict_noise
from cosim.scenario import load_scenario

needs_library = pytest.mark.skipif(not library_path().exists(), reason="controller library not built (make codegen)")


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


@pytest.mark.parametrize("K", [1.0, 50.0, 1000.0])
def test_bandwidth_of_eq7_is_K(K):
    assert bandwidth(residual_continuous(K)) == pytest.approx(K, abs=1e-6)


@pytest.mark.parametrize("K, Ts", [(50.0, 1e-3), (500.0, 1e-3), (10.0, 1e-2)])
def test_euler_residual_is_sample_system_euler(K, Ts):
    He = residual_discrete(K, Ts)
    Hs = ct.sample_system(residual_continuous(K), Ts, method="euler")
    w = np.logspace(-1, math.log10(math.pi / Ts) - 0.01, 50)
    np.testing.assert_allclose(response_at(He, w), response_at(Hs, w), rtol=1e-12)
    assert He.poles()[0] == pytest.approx(1 - K * Ts)


def test_implemented_residual_reduces_to_unit_dc_gain_and_is_stable():
    for est in ("observer", "difference", "filtered"):
        S = implemented_residual(50.0, 1e-3, est, 150.0)
        assert abs(S[0, 0].dcgain()) == pytest.approx(1.0, abs=1e-9)
        assert abs(S[0, 1].dcgain()) == pytest.approx(0.0, abs=1e-6)  # a constant encoder offset leaves r alone
        assert np.all(np.abs(S.poles()) < 1)


def test_m_scaled_model_matches_linearised_loop(paper):
    lin = linearize_free_motion(paper)
    H = implemented_residual(paper.controller.K[0], paper.controller.Ts, "observer", paper.controller.observer_omega)
    w = np.logspace(0, 2.3, 40)
    for j in range(2):
        np.testing.assert_allclose(response_at(lin[j, j], w), response_at(H[0, 0], w), rtol=1e-2)
    assert np.max(np.abs(response_at(lin[0, 1], w))) < 1e-9


@needs_library
@pytest.mark.slow
@pytest.mark.parametrize("w", [20.0, 50.0])
def test_library_residual_matches_discrete_filter(paper, w):
    from cosim.analysis.experiments import library_sinusoid_response

    g = library_sinusoid_response(paper, w, periods=10)
    lin = linearize_free_motion(paper)
    c = paper.controller
    for sys in (lin[0, 0], implemented_residual(c.K[0], c.Ts, c.estimator, c.observer_omega)[0, 0]):
        G = response_at(sys, w)[0]
        assert abs(g) == pytest.approx(abs(G), rel=0.01)
        assert np.angle(g) == pytest.approx(np.angle(G), rel=0.01)
    assert abs(g / response_at(lin[0, 0], w)[0] - 1) < 1e-3


@needs_library
@pytest.mark.slow
@pytest.mark.cosim
def test_predicted_noise_rms_within_factor_of_free_motion(paper):
    from cosim.analysis.experiments import free_motion_run

    lin = linearize_free_motion(paper)
    res = [paper.plant_parameters[f"encoder_resolution[{i}]"] for i in (1, 2)]
    pred = predict_noise([[lin[i, 2 + j] for j in range(2)] for i in range(2)], res, paper.controller.threshold, 2000)
    q = free_motion_run(paper, 2.0, quantised=True)
    e = free_motion_run(paper, 2.0, quantised=False)
    moving = np.abs(e["dq"][:, 0]) >= res[0] / paper.controller.Ts
    meas = measured_noise(q["r"], e["r"], moving)
    for p, m in zip(pred.rms, meas["rms"], strict=False):
        assert 1 / NOISE_FACTOR <= p / m <= NOISE_FACTOR
    assert max(meas["peak"]) <= max(pred.bound)


def test_f_loop_through_eq7_has_the_stated_characteristic():
    K, K_Pf, K_If = 50.0, 0.01, 0.1
    T = f_loop(K_Pf, K_If, residual_continuous(K))["T"]
    np.testing.assert_allclose(np.sort_complex(T.poles()), np.sort_complex(np.roots([1, K * K_Pf, K * K_If])),
                               rtol=1e-8)
    assert T.dcgain() == pytest.approx(1.0)


@pytest.mark.parametrize("K, Ts, parameter", [
    (0.0, 1e-3, "K"), (-5.0, 1e-3, "K"), (50.0, 0.0, "sample_time"), (50.0, -1e-3, "sample_time"),
    (50.0, 0.04, "sample_time"), (2000.0, 1e-3, "sample_time"),
])
def test_bad_filter_parameters_are_named(K, Ts, parameter):
    with pytest.raises(AnalysisParameterError, match=parameter) as exc:
        check_filter_parameters(K, Ts)
    assert isinstance(exc.value, ValueError) and exc.value.parameter == parameter
    with pytest.raises(ValueError, match=parameter):
        residual_discrete(K, Ts)


def test_unstable_observer_loop_is_an_error():
    with pytest.raises(AnalysisParameterError, match="unstable residual loop"):
        implemented_residual(1000.0, 1e-3, "observer", 150.0)
    with pytest.raises(AnalysisParameterError, match="estimator"):
        implemented_residual(50.0, 1e-3, "kalman", 150.0)


def test_analyze_rejects_bad_scenario_parameters(paper):
    bad = dataclasses.replace(paper, controller=dataclasses.replace(paper.controller, K=[2500.0, 2500.0]))
    with pytest.raises(AnalysisParameterError, match=r"K\*Ts"):
        analyze(bad)
    bad = dataclasses.replace(paper, controller=dataclasses.replace(paper.controller, Ts=0.0))
    with pytest.raises(AnalysisParameterError, match="sample_time"):
        analyze(bad)


def test_run_analysis_writes_report_without_simulation(paper, tmp_path):
    result = run_analysis(paper, tmp_path, identify=False, simulate=False)
    data = json.loads((tmp_path / "analysis.json").read_text())
    assert data["filters"]["continuous"]["bandwidth_rad_s"] == pytest.approx(50.0, abs=1e-6)
    assert data["references"]["pass_implemented"] is True
    assert result["sweep"]["admissible_K"] is not None
    for name in ("analysis.md", "residual_bode.png", "sweep_K.png", "noise.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert "## 5. K sweep" in (tmp_path / "analysis.md").read_text()
