"""The residual filter of eq. (7) in continuous time and as the controller library implements it.

The paper's residual obeys ``dr/dt = -K r + K tau_c`` (eq. 6), i.e. ``K/(s + K)`` per
joint (eq. 7). The library runs eq. (5) Euler-integrated once per sample ``Ts``; with the
exact joint velocity this is ``r_k = (1 - K Ts) r_{k-1} + K Ts tau_c`` - the forward-Euler
image ``K Ts/(z - 1 + K Ts)`` of eq. (7), stable iff ``0 < K Ts < 2``. The velocity in the
momentum ``p = M v`` is an estimate, and the default estimator (a model observer driven
by ``tau + r``) closes a third-order loop from ``tau_c`` to ``r``. :func:`implemented_residual`
writes that loop from the library's update equations (``symbolic/laws.py`` and
``estimate_velocity`` in ``codegen/c/sensorless_controller.c``) for one joint in
*M-scaled* coordinates (torques divided by the joint inertia, so the loop does not depend
on M: with equal K on all joints and a constant M, ``r = H(z) tau_c`` holds for the whole
arm). Its inputs are the contact torque, the encoder error and the net model torque
``tau - g`` (which the observer's semi-implicit prediction leaks into r). :func:`filter_figures`
turns any of these systems into the numbers of the report: -3 dB bandwidth, DC gain, gain
error and phase lag at given frequencies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.optimize

from symbolic import laws

from ..defaults import DEFAULTS

__all__ = [
    "ESTIMATORS",
    "HALF_POWER_DB",
    "AnalysisParameterError",
    "FilterFigures",
    "bandwidth",
    "check_filter_parameters",
    "filter_figures",
    "implemented_residual",
    "observer_gains",
    "residual_continuous",
    "residual_discrete",
    "response_at",
]

#: -10 log10(2) dB: the half-power point, where abs(K/(jw + K)) = 1/sqrt(2) exactly at w = K.
HALF_POWER_DB = -10 * math.log10(2)
#: Velocity estimators of the controller library (``Estimator.BY_NAME`` of the binding).
ESTIMATORS = ("observer", "difference", "filtered")


class AnalysisParameterError(ValueError):
    """A parameter of the analysis breaks its rule; ``parameter`` names it."""

    def __init__(self, parameter: str, rule: str):
        self.parameter, self.rule = parameter, rule
        super().__init__(f"{parameter} {rule}")


def check_filter_parameters(K: float, Ts: float | None = None, omega: float | None = None) -> None:
    """Raise :class:`AnalysisParameterError` unless ``K > 0``, ``Ts > 0`` and ``K Ts < 2``.

    Parameters
    ----------
    K : float
        Residual gain of eq. (5), 1/s.
    Ts : float, optional
        Sample time, s. ``K Ts >= 2`` puts the Euler pole ``1 - K Ts`` outside the unit circle.
    omega : float, optional
        Observer bandwidth, rad/s (must be > 0 when given).
    """
    if not (isinstance(K, (int, float, np.floating)) and math.isfinite(K) and K > 0):
        raise AnalysisParameterError("K", f"must be > 0 and finite (rad/s), got {K!r}")
    if Ts is not None:
        if not (isinstance(Ts, (int, float, np.floating)) and math.isfinite(Ts) and Ts > 0):
            raise AnalysisParameterError("sample_time", f"must be > 0 and finite (s), got {Ts!r}")
        if K * Ts >= 2:
            raise AnalysisParameterError(
                "sample_time", f"too large for a stable discrete residual: K*Ts = {K}*{Ts} = {K * Ts:g} "
                f"must be < 2 (pole 1 - K*Ts = {1 - K * Ts:g} outside the unit circle)")
    if omega is not None and not (math.isfinite(omega) and omega > 0):
        raise AnalysisParameterError("observer_omega", f"must be > 0 and finite (rad/s), got {omega!r}")


def residual_continuous(K: float) -> ct.TransferFunction:
    """Eq. (7): ``K/(s + K)`` from contact torque to residual (N m / N m), K in rad/s."""
    check_filter_parameters(K)
    return ct.tf([K], [1.0, K], inputs="tau_c", outputs="r", name="residual_eq7")


def residual_discrete(K: float, Ts: float) -> ct.TransferFunction:
    """The Euler-integrated eq. (5) with the exact velocity: ``K Ts/(z - (1 - K Ts))``.

    Written from the update equations of ``residual_step`` (``r_k = (1 - K Ts) r_{k-1} +
    K Ts tau_c``, contact torque held over the sample); it equals
    ``control.sample_system(residual_continuous(K), Ts, 'euler')``, which the tests check.
    """
    check_filter_parameters(K, Ts)
    return ct.tf([K * Ts], [1.0, -(1.0 - K * Ts)], Ts, inputs="tau_c", outputs="r", name="residual_euler")


def observer_gains(omega: float, Ts: float) -> tuple[float, float]:
    """Correction gains (l1 dimensionless, l2 in 1/s) of the velocity observer, as floats.

    Evaluates :func:`symbolic.laws.observer_gains`, the formula the generated C uses, so the
    analysis cannot drift from the library.
    """
    l1, l2 = laws.observer_gains(float(omega), float(Ts))
    return float(l1), float(l2)


def implemented_residual(K: float, Ts: float, estimator: str = "observer",
                         omega: float = DEFAULTS["controller.observer_omega"]) -> ct.StateSpace:
    """The residual loop the library runs, one joint, M-scaled, as a discrete state space.

    States ``[e_q, e_v, Pi]``: position and velocity estimation errors (rad, rad/s) and
    ``Pi = (integral + p)/m`` (rad/s), so that ``r/m = K (Pi - e_v)``. One sample of the
    library (velocity estimate, then eq. 5 with that estimate and the previous torque)
    against an exact ZOH double integrator ``m ddq = (tau - g) + tau_c``.

    Parameters
    ----------
    K : float
        Residual gain, rad/s.
    Ts : float
        Sample time, s.
    estimator : {'observer', 'difference', 'filtered'}
        Velocity estimator of the library.
    omega : float
        Observer bandwidth (``observer``) or low-pass corner (``filtered``), rad/s.

    Returns
    -------
    StateSpace
        Inputs ``tau_c`` (contact torque / m, rad/s^2), ``n`` (encoder error, rad) and
        ``u`` (net model torque ``(tau - g)/m``, rad/s^2); outputs ``r`` (residual / m,
        rad/s^2) and ``e_v`` (velocity error, rad/s). Input at sample k reaches ``r`` at
        k + 1 (the library's one-sample delay).

    Raises
    ------
    AnalysisParameterError
        For bad K, Ts, omega or estimator, or when the loop is unstable.
    """
    if estimator not in ESTIMATORS:
        raise AnalysisParameterError("estimator", f"must be one of {', '.join(ESTIMATORS)}, got {estimator!r}")
    check_filter_parameters(K, Ts, None if estimator == "difference" else omega)
    T2 = Ts * Ts
    if estimator == "observer":
        l1, l2 = observer_gains(omega, Ts)
        # err = q_{k+1} + n - q_pred, with q_pred from the semi-implicit Euler prediction
        e_err = np.array([1.0, Ts + T2 * K, -T2 * K])
        b_err = np.array([T2 / 2, 1.0, -T2 / 2])            # [tau_c, n, u]
        a_pi = np.array([0.0, Ts * K, 1.0 - Ts * K])
        b_pi = np.array([Ts, 0.0, 0.0])
        A = np.vstack([(1 - l1) * e_err,
                       np.array([0.0, 1.0 + Ts * K, -Ts * K]) - l2 * e_err,
                       a_pi])
        B = np.vstack([(1 - l1) * b_err - np.array([0.0, 1.0, 0.0]),
                       np.array([Ts, 0.0, 0.0]) - l2 * b_err,
                       b_pi])
    else:
        beta = 1.0 if estimator == "difference" else 1.0 - math.exp(-omega * Ts)
        # q_hat <- q_meas, v_hat <- v_hat + beta ((q_meas - q_hat_prev)/Ts - v_hat)
        A = np.array([[0.0, 0.0, 0.0],
                      [-beta / Ts, 1 - beta, 0.0],
                      [0.0, Ts * K, 1.0 - Ts * K]])
        acc = Ts * (1 - beta / 2)
        B = np.array([[0.0, -1.0, 0.0],
                      [acc, -beta / Ts, acc],
                      [Ts, 0.0, 0.0]])
    C = np.array([[0.0, -K, K], [0.0, 1.0, 0.0]])
    D = np.zeros((2, 3))
    sys = ct.ss(A, B, C, D, Ts, inputs=["tau_c", "n", "u"], outputs=["r", "e_v"],
                name=f"residual_{estimator}")
    rho = float(np.max(np.abs(sys.poles())))
    if rho >= 1:
        raise AnalysisParameterError(
            "K", f"with {estimator} (omega {omega} rad/s) and Ts {Ts} s gives an unstable residual loop "
            f"(pole radius {rho:.4f} >= 1)")
    return sys


def response_at(sys, w) -> np.ndarray:
    """Complex frequency response of a SISO system at ``w`` (rad/s), continuous or discrete."""
    w = np.atleast_1d(np.asarray(w, dtype=float))
    resp = ct.frequency_response(sys, w)
    return np.asarray(resp.complex).reshape(-1)


def bandwidth(sys, dbdrop: float = HALF_POWER_DB) -> float:
    """First frequency (rad/s) where the gain is ``dbdrop`` dB below the DC gain.

    The default is the half-power point (-3.01 dB), which is exactly K for eq. (7).
    ``control.bandwidth`` for continuous systems. For discrete ones python-control 0.10.2
    evaluates the transfer function at ``z = j w`` instead of ``exp(j w Ts)``, so the same
    bracketing and bisection is done here on the frequency response up to Nyquist.
    """
    if sys.isctime():
        return float(ct.bandwidth(sys, dbdrop))
    dc = abs(complex(np.asarray(sys.dcgain()).reshape(-1)[0]))
    target = dc * 10 ** (dbdrop / 20)
    w = np.logspace(-3, math.log10(math.pi / sys.dt), 2000)
    mag = np.abs(response_at(sys, w))
    below = np.nonzero(mag < target)[0]
    if below.size == 0:
        return math.inf
    i = below[0]
    if i == 0:
        return float(w[0])
    f = lambda x: abs(response_at(sys, x)[0]) - target  # noqa: E731
    return float(scipy.optimize.brentq(f, w[i - 1], w[i], xtol=1e-12, rtol=1e-14))


@dataclass
class FilterFigures:
    """Numbers of one residual filter.

    Attributes
    ----------
    bandwidth_rad_s, bandwidth_hz : float
        -3 dB bandwidth.
    dc_gain : float
        Gain at zero frequency (N m / N m).
    at : list of dict
        Per reference frequency: ``w_rad_s``, ``f_hz``, ``gain``, ``gain_error`` (gain - 1),
        ``phase_deg`` (negative = lag), ``delay_s`` (phase lag / w), ``error`` (abs(1 - H),
        the relative error of r as a torque measure).
    """

    name: str
    bandwidth_rad_s: float
    bandwidth_hz: float
    dc_gain: float
    at: list

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def filter_figures(sys, frequencies_rad_s, name: str | None = None) -> FilterFigures:
    """Bandwidth, DC gain and the response at each frequency (rad/s) of a SISO filter."""
    bw = bandwidth(sys)
    h = response_at(sys, frequencies_rad_s) if len(frequencies_rad_s) else np.array([])
    at = []
    for w, hw in zip(frequencies_rad_s, h, strict=False):
        ph = float(np.angle(hw))
        at.append({"w_rad_s": float(w), "f_hz": float(w / (2 * math.pi)), "gain": float(abs(hw)),
                   "gain_error": float(abs(hw) - 1), "phase_deg": math.degrees(ph),
                   "delay_s": float(-ph / w) if w > 0 else 0.0, "error": float(abs(1 - hw))})
    dc = float(np.real(np.asarray(sys.dcgain()).reshape(-1)[0]))
    return FilterFigures(name or sys.name, bw, bw / (2 * math.pi), dc, at)
