"""The paper's control and estimation laws as symbolic expressions over any arm model (planar or spatial).

One sample of each law, in discrete time with sample time ``Ts`` (s), as the controller
library runs it:

* :func:`velocity_observer` - the model-based joint-velocity estimator (our choice; the
  paper differentiates encoder data, which cannot meet the paper's threshold with quantised
  encoders: at its resolutions the free-motion residual is then 14 times the threshold). It
  is a Luenberger observer of the rigid model driven by the commanded torque plus the
  residual (the current estimate of the contact torque, so that the estimate is unbiased
  while in contact), with both error poles placed at ``z = exp(-omega Ts)``.
* :func:`residual_step` - eq. (5), Euler-integrated: ``r_k = (1 - K Ts) r_{k-1} + K Ts tau_c``.
* :func:`computed_torque` - the free-motion decoupling and linearising law.
* :func:`dynamic_threshold` - the per-joint detection threshold that grows with what the
  model is known not to explain (fitted by the identification, :mod:`cosim.identify`).
* :func:`tangent_basis` and :func:`hybrid_torque` - eqs. (11)-(17).
"""

from __future__ import annotations

import casadi as ca

from .joint_space import JointSpaceModel

__all__ = [
    "computed_torque",
    "dynamic_threshold",
    "hybrid_torque",
    "observer_gains",
    "residual_step",
    "tangent_basis",
    "threshold_basis",
    "velocity_observer",
]


def observer_gains(omega, Ts):
    """Correction gains (l1, l2) that put both observer error poles at ``exp(-omega Ts)``.

    For the predict-correct observer of :func:`velocity_observer` the error dynamics are
    ``z^2 - (2 - l1 - l2 Ts) z + (1 - l1)``; matching ``(z - z0)^2`` gives
    ``l1 = 1 - z0^2`` (dimensionless) and ``l2 = (1 - z0)^2 / Ts`` (1/s).
    """
    z0 = ca.exp(-omega * Ts)
    return 1 - z0**2, (1 - z0) ** 2 / Ts


def velocity_observer(arm: JointSpaceModel, q_meas, q_hat, v_hat, tau, r, omega, Ts):
    """One predict-correct step of the velocity observer.

    Parameters
    ----------
    q_meas : SX
        Encoder reading at this sample, rad.
    q_hat, v_hat : SX
        Previous position (rad) and velocity (rad/s) estimates.
    tau, r : SX
        Torque commanded over the last sample and the last residual, N m.
    omega : SX
        Observer bandwidth, rad/s (both poles at ``-omega`` in continuous time).
    Ts : SX
        Sample time, s.

    Returns
    -------
    (q_hat_new, v_hat_new) : tuple of SX
    """
    acc = arm.bind(arm.forward_dynamics(tau + r), q=q_hat, dq=v_hat)
    v_pred = v_hat + Ts * acc
    q_pred = q_hat + Ts * v_pred
    l1, l2 = observer_gains(omega, Ts)
    err = q_meas - q_pred
    return q_pred + l1 * err, v_pred + l2 * err


def residual_step(arm: JointSpaceModel, q, v, tau_prev, r_prev, integral, K, Ts):
    """One sample of the generalized-momentum residual, eq. (5).

    ``integral`` holds ``int (alpha - tau - r) dt`` started at ``-p(0)`` so that r(0) = 0.

    Returns
    -------
    (integral_new, r_new) : tuple of SX
        The updated integral (kg m^2/s) and residual (N m).
    """
    alpha = arm.bind(arm.alpha, q=q, dq=v)
    p = arm.bind(arm.p, q=q, dq=v)
    integral_new = integral + Ts * (alpha - tau_prev - r_prev)
    return integral_new, K * (integral_new + p)


def computed_torque(arm: JointSpaceModel, q, v, q_d, dq_d, ddq_d, Kp, Kd):
    """Computed-torque law ``tau = M (ddq_d + Kd (dq_d - v) + Kp (q_d - q)) + c + g`` (N m)."""
    M = arm.bind(arm.M, q=q)
    cg = arm.bind(arm.c + arm.g, q=q, dq=v)
    return ca.mtimes(M, ddq_d + Kd * (dq_d - v) + Kp * (q_d - q)) + cg


def dynamic_threshold(arm: JointSpaceModel, q, v, tau, threshold0, coef_velocity, coef_torque, coef_stick,
                      stick_velocity):
    """Per-joint threshold ``theta_i = theta_0,i + D_i max(0, 1 - |v_i|/v_w,i) + a_i |v_i| + b_i |tau_i - g_i|`` (N m).

    A model error shows in the residual in proportion to the motion: a friction or inertia
    error grows with speed (``a_i``, N m s/rad), a mass or gravity error with the torque
    that is not holding the arm against gravity (``b_i``, dimensionless). Near standstill the
    Coulomb term's sign is not known (its compensation fades out, the joint sticks and slips):
    ``D_i`` (N m) raises the bound there alone, falling linearly to nothing at
    ``|v_i| = v_w,i`` (``stick_velocity``, rad/s, > 0), so the floor need not stay high while
    the joint moves. With ``D, a, b >= 0`` the threshold never falls below ``theta_0``.
    """
    g = arm.bind(arm.g, q=q)
    basis = threshold_basis(v, stick_velocity)
    return threshold0 + coef_stick * basis[:, 1] + coef_velocity * basis[:, 2] + coef_torque * ca.fabs(tau - g)


def threshold_basis(v, stick_velocity) -> ca.SX:
    """Per joint (rows) the terms ``[1, max(0, 1 - |v_i|/v_w,i), |v_i|]`` that :func:`dynamic_threshold`
    weighs by ``theta_0,i``, ``D_i`` and ``a_i``.

    The threshold is linear in these coefficients, so the identification's linear program
    (:mod:`cosim.identify.thresholds`) fits them over exactly these columns.
    """
    v = ca.SX(v)
    absv = ca.fabs(v)
    return ca.horzcat(ca.SX.ones(v.numel()), ca.fmax(0, 1 - absv / stick_velocity), absv)


def tangent_basis(r_hat) -> ca.SX:
    """Orthonormal n x (n-1) basis T with ``r_hat^T T = 0`` (eq. 12).

    For n = 2 this is ``[-r2, r1]``. For n > 2 the first n-1 columns of the Householder
    reflection that maps ``r_hat`` to ``e_n`` (it reduces to the same expression for n = 2);
    it is smooth everywhere except at ``r_hat = e_n``, which a contact torque reaches only
    when it has no component on the proximal joints.
    """
    n = r_hat.shape[0]
    if n < 2:
        raise ValueError("the hybrid law needs n >= 2 joints")
    if n == 2:
        return ca.vertcat(-r_hat[1], r_hat[0])
    e_n = ca.DM.zeros(n)
    e_n[n - 1] = 1
    w = r_hat - e_n
    H = ca.SX.eye(n) - 2 * ca.mtimes(w, w.T) / ca.dot(w, w)
    return H[:, : n - 1]


def hybrid_torque(arm: JointSpaceModel, q, v, r, s_d, ds_d, f_d, xi, gains, Ts):
    """Hybrid force/motion law, eqs. (11)-(17), one sample.

    Parameters
    ----------
    r : SX
        Residual (N m); its direction is the estimated contact-torque direction (eq. 11).
    s_d, ds_d : SX
        Desired tangential joint speed (rad/s) and its derivative (rad/s^2), size n-1.
    f_d : SX
        Desired contact-torque norm, N m.
    xi : SX
        Integrals of the errors ``[s_d - s; f_d - f]`` up to the previous sample.
    gains : SX
        ``[K_Ps, K_Is, K_Pf, K_If]`` of eq. (17).

    Returns
    -------
    (tau, s, f, xi_new) : tuple of SX
        Torque (N m) from eq. (15), measured s = T^# v (rad/s), f = ||r|| (N m), integrals.
    """
    n = arm.n
    f = ca.norm_2(r)
    r_hat = r / f
    T = tangent_basis(r_hat)
    s = ca.mtimes(ca.solve(ca.mtimes(T.T, T), T.T), v)  # T^# q_dot, Sect. IV
    xi_new = xi + Ts * ca.vertcat(s_d - s, f_d - f)
    k_ps, k_is, k_pf, k_if = (gains[i] for i in range(4))
    u_s = ds_d + k_ps * (s_d - s) + k_is * xi_new[: n - 1]
    u_f = f_d + (k_pf - 1) * (f_d - f) + k_if * xi_new[n - 1]
    M = arm.bind(arm.M, q=q)
    cg = arm.bind(arm.c + arm.g, q=q, dq=v)
    tau = ca.mtimes(ca.horzcat(ca.mtimes(M, T), -r_hat), ca.vertcat(u_s, u_f)) + cg  # eq. (15)
    return tau, s, f, xi_new
