"""The symbolic model against closed forms (2R) and physical properties (n = 2, 3, 4)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from symbolic import PlanarArm
from symbolic.identification import identify, isolated_link
from symbolic.laws import hybrid_torque, tangent_basis
from symbolic.parameters import ArmParameters, Link, ParameterError

RNG = np.random.default_rng(7)


def numeric(arm: PlanarArm, expr, params: ArmParameters):
    """A numeric function (q, dq) -> expr with the parameters substituted."""
    f = ca.Function("f", [arm.q, arm.dq], [arm.bind(expr, theta=ca.DM(params.vector()))])
    return lambda q, dq=None: np.array(f(q, np.zeros(arm.n) if dq is None else dq)).squeeze()


def random_arm(n: int) -> ArmParameters:
    links = tuple(Link(m=RNG.uniform(0.1, 1), l=(l := RNG.uniform(0.1, 0.5)), I=RNG.uniform(1e-4, 1e-2),
                       h=RNG.uniform(0, l)) for _ in range(n))
    return ArmParameters(links, 9.81)


def test_2r_terms_match_closed_form(robot):
    arm = PlanarArm(2)
    (m1, m2), (l1, _), (I1, I2), (h1, h2) = ([getattr(k, f) for k in robot.links] for f in "mlIh")
    g0 = robot.g0
    M, g, c, alpha = (numeric(arm, e, robot) for e in (arm.M, arm.g, arm.c, arm.alpha))
    for _ in range(5):
        q, dq = RNG.uniform(-np.pi, np.pi, 2), RNG.uniform(-3, 3, 2)
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        m12 = I2 + m2 * (h2**2 + l1 * h2 * c2)
        M_ref = np.array([[I1 + m1 * h1**2 + I2 + m2 * (l1**2 + h2**2 + 2 * l1 * h2 * c2), m12],
                          [m12, I2 + m2 * h2**2]])
        s12 = np.sin(q.sum())
        g_ref = g0 * np.array([(m1 * h1 + m2 * l1) * np.sin(q[0]) + m2 * h2 * s12, m2 * h2 * s12])
        k = m2 * l1 * h2 * s2
        c_ref = np.array([-k * (2 * dq[0] * dq[1] + dq[1] ** 2), k * dq[0] ** 2])
        alpha_ref = g_ref + np.array([0.0, k * (dq[0] ** 2 + dq[0] * dq[1])])  # eq. (4)
        np.testing.assert_allclose(M(q), M_ref, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(g(q), g_ref, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(c(q, dq), c_ref, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(alpha(q, dq), alpha_ref, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_inertia_spd_and_skew_symmetry(n):
    params, arm = random_arm(n), PlanarArm(n)
    M = arm.M
    # Christoffel matrix computed here, independently of the model's c vector.
    dM = [ca.jacobian(M[:, j], arm.q) for j in range(n)]  # dM[j][i, k] = dM_ij/dq_k
    C = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(n):
            for k in range(n):
                C[i, j] += 0.5 * (dM[j][i, k] + dM[k][i, j] - dM[j][k, i]) * arm.dq[k]
    Mdot = ca.jtimes(ca.vec(M), arm.q, arm.dq).reshape((n, n))
    exprs = (M, Mdot - 2 * C, C @ arm.dq - arm.c)
    f = ca.Function("f", [arm.q, arm.dq], [arm.bind(e, theta=ca.DM(params.vector())) for e in exprs])
    for _ in range(5):
        Mv, S, dc = (np.array(x) for x in f(RNG.uniform(-3, 3, n), RNG.uniform(-2, 2, n)))
        assert np.allclose(Mv, Mv.T, atol=1e-14) and np.linalg.eigvalsh(Mv).min() > 0
        np.testing.assert_allclose(S, -S.T, atol=1e-12)
        np.testing.assert_allclose(dc, 0, atol=1e-12)


def _trajectory_functions(n, params):
    arm = PlanarArm(n)
    th = ca.DM(params.vector())
    fd = ca.Function("fd", [arm.q, arm.dq, arm.tau], [arm.bind(arm.forward_dynamics(), theta=th)])
    other = ca.Function("o", [arm.q, arm.dq], [arm.bind(e, theta=th) for e in (arm.p, arm.alpha, arm.energy)])
    return fd, other


@pytest.mark.parametrize("n", [2, 3, 4])
def test_momentum_equation_along_trajectory(n):
    """p(T) - p(0) = int (tau - alpha) dt (eq. 3), integrated independently."""
    params = random_arm(n)
    fd, other = _trajectory_functions(n, params)

    def tau(t):
        return 0.3 * np.sin(np.arange(1, n + 1) * t)

    def rhs(t, x):
        q, dq = x[:n], x[n:2 * n]
        _, alpha, _ = other(q, dq)
        return np.concatenate([dq, np.array(fd(q, dq, tau(t))).ravel(), tau(t) - np.array(alpha).ravel()])

    x0 = np.concatenate([RNG.uniform(-1, 1, n), RNG.uniform(-1, 1, n), np.zeros(n)])
    sol = solve_ivp(rhs, (0, 2), x0, rtol=1e-11, atol=1e-12)
    xT = sol.y[:, -1]
    p0 = np.array(other(x0[:n], x0[n:2 * n])[0]).ravel()
    pT = np.array(other(xT[:n], xT[n:2 * n])[0]).ravel()
    np.testing.assert_allclose(pT - p0, xT[2 * n:], atol=1e-8)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_energy_conserved_without_torque(n):
    params = random_arm(n)
    fd, other = _trajectory_functions(n, params)
    x0 = np.concatenate([RNG.uniform(-1, 1, n), RNG.uniform(-1, 1, n)])

    def rhs(t, x):
        return np.concatenate([x[n:], np.array(fd(x[:n], x[n:], np.zeros(n))).ravel()])

    sol = solve_ivp(rhs, (0, 3), x0, rtol=1e-12, atol=1e-12)
    E = [float(other(x[:n], x[n:])[2]) for x in sol.y.T]
    kinetic_scale = max(abs(E[0]), 1e-3)
    assert np.max(np.abs(np.array(E) - E[0])) < 1e-8 * kinetic_scale + 1e-10


def test_contact_jacobians_match_eqs_9_and_10(robot):
    arm = PlanarArm(2)
    d, F = ca.SX.sym("d"), ca.SX.sym("F", 2)  # F in the link frame
    th = ca.DM(robot.vector())
    for k in (1, 2):
        R = ca.horzcat(arm.direction(k), arm.normal(k))  # 0R_k: link axis, link normal
        tau = ca.mtimes(arm.point_jacobian(k, d).T, ca.mtimes(R, F))
        f = ca.Function("f", [arm.q, d, F], [arm.bind(tau, theta=th)])
        q, dv, Fv = RNG.uniform(-2, 2, 2), 0.07, np.array([0.3, -0.8])
        got = np.array(f(q, dv, Fv)).ravel()
        l1 = robot.links[0].l
        ref = (np.array([dv * Fv[1], 0.0]) if k == 1 else
               np.array([l1 * np.sin(q[1]) * Fv[0] + (l1 * np.cos(q[1]) + dv) * Fv[1], dv * Fv[1]]))
        np.testing.assert_allclose(got, ref, atol=1e-14)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_tangent_basis_is_orthonormal_complement(n):
    r = ca.SX.sym("r", n)
    T = ca.Function("T", [r], [tangent_basis(r / ca.norm_2(r))])
    for _ in range(5):
        rv = RNG.normal(size=n)
        Tv = np.array(T(rv))
        np.testing.assert_allclose(rv @ Tv, 0, atol=1e-12)
        np.testing.assert_allclose(Tv.T @ Tv, np.eye(n - 1), atol=1e-12)
        if n == 2:
            rh = rv / np.linalg.norm(rv)
            np.testing.assert_allclose(Tv.ravel(), [-rh[1], rh[0]], atol=1e-15)


def _contact_torque(arm, robot, q, k, d, Ft, Fn):
    f = ca.Function("f", [arm.q], [arm.bind(ca.mtimes(arm.point_jacobian(k, d).T,
                                   Ft * arm.direction(k) + Fn * arm.normal(k)), theta=ca.DM(robot.vector()))])
    return np.array(f(q)).ravel()


def _identify(arm, robot, q, r, k, model):
    rs = ca.SX.sym("r", 2)
    f = ca.Function("f", [arm.q, rs], [arm.bind(ca.vertcat(*identify(arm, rs, k, model)), theta=ca.DM(robot.vector()))])
    return np.array(f(q, r)).ravel()


def test_identification_of_sect_iii(robot):
    arm, q = PlanarArm(2), np.array([1.2, -0.9])
    # internal contact on link 2, no tangential force: d_2 and F_n identified
    tau = _contact_torque(arm, robot, q, 2, 0.23, 0.0, -0.35)
    d, fn, ft, moment, ok = _identify(arm, robot, q, tau, 2, "internal")
    assert ok == 1 and abs(d - 0.23) < 1e-12 and abs(fn + 0.35) < 1e-12 and ft == 0
    # contact at the tip of link 2: both components identified
    tau = _contact_torque(arm, robot, q, 2, robot.links[1].l, 0.12, -0.4)
    d, fn, ft, _, ok = _identify(arm, robot, q, tau, 2, "tip")
    assert ok == 1 and abs(fn + 0.4) < 1e-12 and abs(ft - 0.12) < 1e-12 and d == pytest.approx(robot.links[1].l)
    # link 1: only the moment d_1 F_y is identifiable (eq. 9), and the result says so
    tau = _contact_torque(arm, robot, q, 1, 0.1, 0.5, 0.3)
    assert abs(tau[1]) < 1e-15  # eq. (8): the distal residual is unaffected
    for model in ("internal", "tip"):
        *_, moment, ok = _identify(arm, robot, q, tau, 1, model)
        assert ok == 0 and moment == pytest.approx(0.1 * 0.3, abs=1e-14)
    # at q_2 = pi/2 the internal model loses d_2 (l_1 cos q_2 = 0): unidentifiable, not guessed
    tau = _contact_torque(arm, robot, np.array([0.3, np.pi / 2]), 2, 0.2, 0.0, 0.3)
    assert _identify(arm, robot, np.array([0.3, np.pi / 2]), tau, 2, "internal")[-1] == 0


def test_isolated_link_eq_8():
    r = ca.SX.sym("r", 3)
    f = ca.Function("f", [r], [isolated_link(r, 0.02)])
    assert float(f([0.05, 0.001, 0.0])) == 1
    assert float(f([0.05, -0.03, 0.001])) == 2
    assert float(f([0.0, 0.0, 0.021])) == 3
    assert float(f([0.01, -0.01, 0.0])) == 0


def test_hybrid_law_decouples_eq_16(robot):
    """On the model, eq. (14) solved for [ds, f] with the law's torque gives back u of eq. (17)."""
    arm = PlanarArm(2)
    sym = ca.SX.sym
    q, v, r, xi = sym("q", 2), sym("v", 2), sym("r", 2), sym("xi", 2)
    gains, Ts = [2.0, 1.0, 0.01, 0.1], 1e-3
    tau, s, f, xi_new = hybrid_torque(arm, q, v, r, 0.15, 0.05, 0.1, xi, ca.DM(gains), Ts)
    th = ca.DM(robot.vector())
    r_hat = r / ca.norm_2(r)
    MM = ca.horzcat(ca.mtimes(arm.bind(arm.M, q=q), tangent_basis(r_hat)), -r_hat)  # eq. (14)
    rhs = tau - arm.bind(arm.c + arm.g, q=q, dq=v)
    F = ca.Function("F", [q, v, r, xi], [arm.bind(e, theta=th) for e in (ca.solve(MM, rhs), s, f, xi_new)])
    qv, vv, rv, xv = [1.5, -1.1], [0.02, -0.05], [-0.07, -0.05], [0.01, -0.2]
    sol, sv, fv, xn = (np.array(x).ravel() for x in F(qv, vv, rv, xv))
    u_s = 0.05 + gains[0] * (0.15 - sv[0]) + gains[1] * xn[0]
    u_f = 0.1 + (gains[2] - 1) * (0.1 - fv[0]) + gains[3] * xn[1]
    np.testing.assert_allclose(sol, [u_s, u_f], rtol=1e-12)
    assert fv[0] == pytest.approx(np.hypot(*rv))
    np.testing.assert_allclose(xn, np.array(xv) + Ts * np.array([0.15 - sv[0], 0.1 - fv[0]]))


@pytest.mark.parametrize("field,value", [("m", -1.0), ("l", 0.0), ("I", float("nan"))])
def test_bad_link_parameters_name_the_field(field, value):
    data = {"links": [{"m": 1.0, "l": 0.3, "I": 0.01, "h": 0.1}, {"m": 1.0, "l": 0.3, "I": 0.01, "h": 0.1}]}
    data["links"][1][field] = value
    with pytest.raises(ParameterError, match=rf"robot\.toml: links\[2\]\.{field} must be > 0 and finite"):
        ArmParameters.from_mapping(data, source="robot.toml")


def test_missing_link_parameter_and_file(tmp_path):
    with pytest.raises(ParameterError, match=r"links\[1\]\.h is missing"):
        ArmParameters.from_mapping({"links": [{"m": 1.0, "l": 0.3, "I": 0.01}]})
    from codegen.robot_file import load_robot

    with pytest.raises(ParameterError, match=r"nope\.toml: file does not exist"):
        load_robot(tmp_path / "nope.toml")
