"""The spatial arm model (ADAM) against Pinocchio, an independent rigid-body library, and physics.

Pinocchio builds its model from the same URDF text; nothing of the code under test is used
to compute a reference. States are drawn inside the joint limits.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from pinocchio_oracle import assert_close, assert_terms_match, pinocchio_model, reference_terms
from scipy.integrate import solve_ivp

from codegen.robot_file import load_robot
from symbolic import laws
from symbolic.spatial import SpatialArm
from symbolic.spatial_identification import (
    IDENT_SPATIAL_OUTPUTS,
    SIGMA_FLOOR,
    identify_any_point,
    identify_point,
    smallest_eigenvalue,
)

TERMS = ("M", "c", "g", "alpha", "p", "ddq")


@pytest.fixture
def rng():
    """A fresh generator per test, so that no test's draws depend on which tests ran before."""
    return np.random.default_rng(12)


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def arm(panda):
    return SpatialArm(panda)


def numeric(arm, params, *exprs, inputs=None):
    """(q, dq[, tau]) -> numpy arrays of ``exprs`` at the parameters' theta."""
    inputs = inputs or [arm.q, arm.dq, arm.tau]
    f = ca.Function("f", [*inputs, arm.theta], list(exprs))
    theta = params.vector()

    def call(*args):
        out = f(*args, theta)
        out = out if isinstance(out, (list, tuple)) else [out]
        return [np.array(o).squeeze() for o in out]

    return call


def random_state(params, rng):
    lo, hi = np.array(params.joint_limits).T
    return rng.uniform(lo, hi), rng.uniform(-2, 2, params.n), rng.uniform(-20, 20, params.n)


close = assert_close


def test_terms_match_pinocchio(arm, panda, rng):
    model, data = pinocchio_model(panda)
    f = numeric(arm, panda, arm.M, arm.c, arm.g, arm.alpha, arm.p, arm.forward_dynamics())
    for _ in range(10):
        q, dq, tau = random_state(panda, rng)
        ref = reference_terms(model, data, q, dq, tau)
        assert_terms_match(dict(zip(TERMS, f(q, dq, tau), strict=True)), ref)
        close(f(q, dq, tau)[1], pin.computeCoriolisMatrix(model, data, q, dq) @ dq)


def test_theta_drives_the_model(arm, panda, rng):
    """A scaled theta gives the dynamics of the scaled robot: the parameters are live symbols."""
    scaled = panda.scaled(mass_factor=1.3, inertia_factor=0.7)
    model, data = pinocchio_model(panda, 1.3, 0.7)
    f = numeric(arm, scaled, arm.M, arm.forward_dynamics())
    q, dq, tau = random_state(panda, rng)
    M, ddq = f(q, dq, tau)
    assert_terms_match({"M": M, "ddq": ddq}, reference_terms(model, data, q, dq, tau))
    assert not np.allclose(M, numeric(arm, panda, arm.M)(q, dq, tau)[0])


def test_inertia_spd_and_christoffel_skew(arm, panda, rng):
    n = arm.n
    f = numeric(arm, panda, arm.M, ca.jacobian(ca.vec(arm.M), arm.q), arm.c)
    for _ in range(5):
        q, dq, tau = random_state(panda, rng)
        M, dM, c = f(q, dq, tau)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-14)
        assert np.linalg.eigvalsh(M)[0] > 0
        dM = dM.reshape(n, n, n, order="F")  # dM[i, j, k] = d M_ij / d q_k
        C = 0.5 * (np.einsum("ijk,k->ij", dM, dq) + np.einsum("ikj,k->ij", dM, dq) - np.einsum("kji,k->ij", dM, dq))
        Mdot = np.einsum("ijk,k->ij", dM, dq)
        close(C @ dq, c)  # the Newton-Euler c equals the Christoffel form
        np.testing.assert_allclose(Mdot - 2 * C, -(Mdot - 2 * C).T, atol=1e-12 * np.abs(Mdot).max())
        assert abs(dq @ (Mdot @ dq - 2 * c)) < 1e-10 * np.abs(Mdot).max() * dq @ dq


def _integrate(arm, params, torque, extra, t_end=1.0):
    f = numeric(arm, params, arm.forward_dynamics(), *extra)
    n = arm.n

    def rhs(t, x):
        q, dq = x[:n], x[n:2 * n]
        ddq, *rest = f(q, dq, torque(t))
        return np.concatenate([dq, ddq, *[np.atleast_1d(r) for r in rest]])

    q0 = np.array([0.0, -0.4, 0.2, -1.8, 0.1, 1.6, 0.5])
    x0 = np.concatenate([q0, np.zeros(n), np.zeros(sum(int(e.numel()) for e in extra))])
    return solve_ivp(rhs, (0, t_end), x0, rtol=1e-11, atol=1e-12, method="DOP853")


def test_momentum_rate_is_tau_minus_alpha(arm, panda):
    """Eq. (4)-(5): p(t) - p(0) = integral of (tau - alpha) along a forced trajectory."""
    n = arm.n

    def torque(t):
        return 3.0 * np.sin(2 * np.pi * (t + np.arange(n) / n))

    sol = _integrate(arm, panda, torque, [arm.tau - arm.alpha])
    p = numeric(arm, panda, arm.p)
    x = sol.y[:, -1]
    p0, pT = p(sol.y[:n, 0], sol.y[n:2 * n, 0], np.zeros(n))[0], p(x[:n], x[n:2 * n], np.zeros(n))[0]
    assert np.abs(pT - p0).max() > 0.1
    np.testing.assert_allclose(pT - p0, x[2 * n:], atol=1e-7)


def test_energy_conserved_without_torque(arm, panda):
    n = arm.n
    sol = _integrate(arm, panda, lambda t: np.zeros(n), [])
    energy = numeric(arm, panda, arm.energy, arm.kinetic)
    E = np.array([energy(x[:n], x[n:], np.zeros(n)) for x in sol.y.T])
    assert E[:, 1].max() > 1.0  # it falls: kinetic energy is exchanged with potential
    np.testing.assert_allclose(E[:, 0], E[0, 0], atol=1e-8 * E[:, 1].max())


def test_gravity_is_the_gradient_of_the_potential(arm, panda, rng):
    f = numeric(arm, panda, arm.g, ca.gradient(arm.potential, arm.q))
    q, dq, tau = random_state(panda, rng)
    g, grad = f(q, dq, tau)
    close(grad, g)


def test_point_and_jacobian_match_pinocchio(arm, panda, rng):
    model, data = pinocchio_model(panda)
    offset = ca.SX.sym("offset", 3)
    n = arm.n
    for k in range(1, n + 1):
        f = numeric(arm, panda, arm.point(k, offset), arm.point_jacobian(k, offset), inputs=[arm.q, offset])
        frame_id = model.getFrameId(panda.link_names[k - 1])
        q, _, _ = random_state(panda, rng)
        d = rng.uniform(-0.1, 0.1, 3)
        point, J = f(q, d)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        pose = data.oMf[frame_id]
        J6 = pin.getFrameJacobian(model, data, frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        arm_ = pose.rotation @ d
        J_ref = J6[:3] - pin.skew(arm_) @ J6[3:]  # v_point = v_origin + omega x (R d)
        close(point, pose.translation + arm_)
        close(J.reshape(3, n), J_ref)
        assert np.all(J.reshape(3, n)[:, k:] == 0)


def test_urdf_kinematics_is_the_dh_table(arm, panda, rng):
    """The link frames of panda.urdf are those of Franka's modified DH table (transcription check)."""
    d = [0.333, 0, 0.316, 0, 0.384, 0, 0]
    a = [0, 0, 0, 0.0825, -0.0825, 0, 0.088]
    alpha = np.pi / 2 * np.array([0, -1, 1, 1, -1, 1, 1])
    frames = ca.Function("H", [arm.q], [ca.vertcat(*[arm.frame(k) for k in range(1, 8)])])
    q, _, _ = random_state(panda, rng)
    H = np.array(frames(q)).reshape(7, 4, 4)
    T = np.eye(4)
    for i in range(7):
        ca_, sa, ct, st = np.cos(alpha[i]), np.sin(alpha[i]), np.cos(q[i]), np.sin(q[i])
        step = np.array([[ct, -st, 0, a[i]], [st * ca_, ct * ca_, -sa, -sa * d[i]],
                         [st * sa, ct * sa, ca_, ca_ * d[i]], [0, 0, 0, 1]])
        T = T @ step
        np.testing.assert_allclose(H[i], T, atol=1e-14)
    np.testing.assert_allclose(np.array(arm.tip_offset()).ravel(), [0, 0, 0.107], atol=1e-15)


# --- identification ------------------------------------------------------------------
def _ident(arm, k):
    r, offset = ca.SX.sym("r", arm.n), ca.SX.sym("offset", 3)
    est = identify_point(arm, r, k, offset)
    return ca.Function("ident", [arm.q, r, offset, arm.theta], [ca.vertcat(*est)])


@pytest.mark.parametrize("k", [3, 4, 5, 6, 7])
def test_force_at_a_known_point_is_recovered_where_identifiable(arm, panda, k, rng):
    """r = J_c^T F from Pinocchio's Jacobian; the estimate returns F exactly where J_k has rank 3.

    The rank check must agree with the smallest singular value numpy finds. On the Panda's
    link 3 it never passes: axes 1-3 meet at the shoulder centre, so a force through it
    makes no torque and J_3 has rank 2 everywhere.
    """
    model, data = pinocchio_model(panda)
    ident = _ident(arm, k)
    frame_id = model.getFrameId(panda.link_names[k - 1])
    identified = 0
    for _ in range(20):
        q, _, _ = random_state(panda, rng)
        offset, force = rng.uniform(-0.08, 0.08, 3), rng.uniform(-30, 30, 3)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J6 = pin.getFrameJacobian(model, data, frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        Jc = J6[:3] - pin.skew(data.oMf[frame_id].rotation @ offset) @ J6[3:]
        r = Jc.T @ force  # eq. (2): the contact torque the residual converges to
        assert np.all(r[k:] == 0)  # eq. (8): nothing on the joints beyond link k
        fx, fy, fz, x, y, z, sigma, fit, ok = np.array(ident(q, r, offset, panda.vector())).ravel()
        sigma_ref = np.linalg.svd(Jc[:, :k], compute_uv=False)[2]
        np.testing.assert_allclose(sigma, sigma_ref, rtol=1e-7, atol=1e-7)  # sqrt of an eigenvalue near 0
        close(np.array([x, y, z]), data.oMf[frame_id].translation + data.oMf[frame_id].rotation @ offset)
        assert ok == (sigma_ref > SIGMA_FLOOR)
        if ok:
            identified += 1
            close(np.array([fx, fy, fz]), force, rtol=1e-9 / sigma_ref)
            assert fit < 1e-9 * np.abs(r).max() / sigma_ref
        else:
            assert fx == fy == fz == 0
    assert (identified == 0) if k == 3 else (identified > 0)


@pytest.mark.parametrize("k", [1, 2])
def test_links_1_and_2_are_not_identifiable(arm, panda, k, rng):
    q, _, _ = random_state(panda, rng)
    est = np.array(_ident(arm, k)(q, rng.normal(size=arm.n) * (np.arange(arm.n) < k), [0.02, 0.03, 0.05],
                                  panda.vector())).ravel()
    assert est[-1] == 0 and np.all(est[:3] == 0)
    assert est[6] < 1e-6  # sigma_min (m): fewer than three joints move the link


def test_isolation_then_identification(arm, panda, rng):
    n = arm.n
    r, thr, offsets = ca.SX.sym("r", n), ca.SX.sym("thr"), ca.SX.sym("offsets", 3, n)
    est = ca.vertcat(*identify_any_point(arm, r, thr, offsets))
    assert est.shape[0] == len(IDENT_SPATIAL_OUTPUTS)
    f = ca.Function("any", [arm.q, r, thr, offsets, arm.theta], [est])
    points, force, k, thr = rng.uniform(-0.05, 0.05, (3, n)), np.array([10.0, -20.0, 15.0]), 5, 0.05
    points[:, k - 1] = [0.08, 0.08, -0.05]  # away from joint k's axis, so that the force loads it
    jacobian = numeric(arm, panda, arm.point_jacobian(k, points[:, k - 1]), inputs=[arm.q])
    for _ in range(100):  # a state where link k is isolable (|r_k| well above the threshold) and identifiable
        q, _, _ = random_state(panda, rng)
        J = jacobian(q)[0]
        if abs(J[:, k - 1] @ force) > 10 * thr and np.linalg.svd(J[:, :k], compute_uv=False)[2] > 2 * SIGMA_FLOOR:
            break
    else:
        pytest.fail("no isolable and identifiable state in 100 draws")
    noise = 1e-3 * (np.arange(n) >= k)  # below the threshold on the distal joints
    out = np.array(f(q, J.T @ force + noise, thr, points, panda.vector())).ravel()
    assert out[0] == k and out[-1] == 1
    np.testing.assert_allclose(out[1:4], force, atol=1e-3 * np.sqrt(3) / SIGMA_FLOOR)
    assert np.all(np.array(f(q, np.full(n, 0.01), thr, points, panda.vector())).ravel() == 0)


def test_smallest_eigenvalue_closed_form(rng):
    A = ca.SX.sym("A", 3, 3)
    f = ca.Function("eig", [A], [smallest_eigenvalue(A)])
    for _ in range(20):
        B = rng.normal(size=(3, 3))
        S = B @ B.T
        np.testing.assert_allclose(float(f(S)), np.linalg.eigvalsh(S)[0], atol=1e-12 * np.abs(S).max())
    assert float(f(2.0 * np.eye(3))) == 2.0


# --- laws and robot files -----------------------------------------------------------
def test_laws_build_and_evaluate_on_the_spatial_arm(arm, panda, rng):
    n, sym = arm.n, ca.SX.sym
    q, v, r, tau = sym("q", n), sym("v", n), sym("r", n), sym("tau", n)
    Ts, omega, K = 1e-3, 120.0, np.full(n, 50.0)
    obs = laws.velocity_observer(arm, q, q, v, tau, r, omega, Ts)
    res = laws.residual_step(arm, q, v, tau, r, r, K, Ts)
    ct = laws.computed_torque(arm, q, v, q, v, tau, np.full(n, 100.0), np.full(n, 20.0))
    s_d, xi = sym("s_d", n - 1), sym("xi", n)
    hyb = laws.hybrid_torque(arm, q, v, r, s_d, s_d, 2.0, xi, [1.0, 0.5, 1.0, 5.0], Ts)
    f = ca.Function("laws", [q, v, r, tau, s_d, xi, arm.theta], [*obs, *res, ct, *hyb])
    x, dx, _ = random_state(panda, rng)
    out = f(x, dx, rng.normal(size=n), rng.normal(size=n), rng.normal(size=n - 1), rng.normal(size=n), panda.vector())
    assert all(np.all(np.isfinite(np.array(o))) for o in out)
    assert np.array(out[4]).size == n  # computed torque


BAD_URDFS = {
    "not a URDF": (lambda t: "<html></html>", r"urdf is not a URDF"),
    "prismatic": (lambda t: t.replace('name="panda_joint4" type="revolute"', 'name="panda_joint4" type="prismatic"'),
                  r"joint panda_joint4\.type must be one of revolute, fixed, got prismatic"),
    "continuous": (lambda t: t.replace('name="panda_joint2" type="revolute"', 'name="panda_joint2" type="continuous"'),
                   r"joint panda_joint2\.type must be one of revolute, fixed, got continuous"),
    "mass": (lambda t: t.replace('<mass value="3.228604"/>', '<mass value="0"/>'),
             r"link panda_link3\.inertial\.mass must be > 0"),
    "inertia": (lambda t: t.replace('izz="0.010830"', 'izz="-0.5"').replace('izz="0.01083"', 'izz="-0.5"'),
                r"link panda_link3\.inertial\.inertia must be positive"),
}


@pytest.mark.parametrize("case", sorted(BAD_URDFS))
def test_bad_urdf_names_field_and_file(panda, tmp_path, case):
    from symbolic.parameters import ParameterError

    edit, message = BAD_URDFS[case]
    text = edit(panda.urdf)
    assert text != panda.urdf
    (tmp_path / "bad.urdf").write_text(text)
    (tmp_path / "bad.toml").write_text('urdf = "bad.urdf"\ntip = "panda_link8"\n')
    with pytest.raises(ParameterError, match=message) as err:
        load_robot(tmp_path / "bad.toml")
    assert "bad.urdf" in str(err.value)


def test_missing_tip_link_names_field_and_file(tmp_path):
    from symbolic.parameters import ParameterError

    (tmp_path / "arm.toml").write_text(f'urdf = "{load_robot("panda").source.replace(".toml", ".urdf")}"\n'
                                       'tip = "panda_hand"\n')
    with pytest.raises(ParameterError, match=r"arm\.toml: tip names no link of panda\.urdf"):
        load_robot(tmp_path / "arm.toml")


def test_root_off_the_chain_is_refused(panda, tmp_path):
    from symbolic.parameters import ParameterError

    (tmp_path / "p.urdf").write_text(panda.urdf)
    (tmp_path / "p.toml").write_text('urdf = "p.urdf"\nroot = "panda_link3"\ntip = "panda_link2"\n')
    with pytest.raises(ParameterError, match=r"p\.toml: root 'panda_link3' is not on the path"):
        load_robot(tmp_path / "p.toml")
    (tmp_path / "p.toml").write_text('urdf = "p.urdf"\nroot = "panda_link2"\ntip = "panda_link8"\n')
    with pytest.raises(ParameterError, match=r"p\.urdf: joint panda_joint1\.type must be fixed \(it is above"):
        load_robot(tmp_path / "p.toml")


def test_urdf_alone_uses_its_only_leaf_as_tip(panda, tmp_path):
    (tmp_path / "solo.urdf").write_text(panda.urdf)
    solo = load_robot(tmp_path / "solo.urdf")
    assert (solo.name, solo.tip, solo.n) == ("solo", "panda_link8", 7)
    assert solo.vector() == panda.vector()
    assert solo.joint_limits[3] == (-3.0718, -0.0698)  # Franka's limits, as written in the URDF
    assert solo.velocity_limits == (2.175,) * 4 + (2.61,) * 3 and solo.effort_limits == (87.0,) * 4 + (12.0,) * 3


def test_fixed_links_above_the_root_and_beyond_the_tip(panda, rng, tmp_path):
    """A tilted mounting (world -> link0, fixed) and a rigid tool on the flange with a branch:
    the tool keeps its URDF inertia as a constant, gravity stays along -z of the world link."""
    import dataclasses

    tool = """
  <joint name="mount" type="fixed"><parent link="world"/><child link="panda_link0"/>
    <origin xyz="0.1 -0.2 0.5" rpy="0.3 -0.2 0.1"/></joint>
  <link name="world"/>
  <joint name="tool_joint" type="fixed"><parent link="panda_link8"/><child link="tool"/>
    <origin xyz="0 0 0.02" rpy="0 0 -0.785"/></joint>
  <link name="tool"><inertial><origin xyz="0 0.01 0.05" rpy="0.2 0 0"/><mass value="0.8"/>
    <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.0025" iyz="0" izz="0.0017"/></inertial></link>
  <joint name="finger_joint" type="fixed"><parent link="tool"/><child link="finger"/>
    <origin xyz="0 0.04 0.06"/></joint>
  <link name="finger"><inertial><mass value="0.02"/>
    <inertia ixx="2e-6" ixy="0" ixz="0" iyy="2e-6" iyz="0" izz="1e-6"/></inertial></link>
</robot>"""
    urdf = panda.urdf.replace("</robot>", tool)
    params = dataclasses.replace(panda, urdf=urdf)
    (tmp_path / "mounted.urdf").write_text(urdf)
    (tmp_path / "mounted.toml").write_text('urdf = "mounted.urdf"\nroot = "panda_link0"\ntip = "finger"\n')
    loaded = load_robot(tmp_path / "mounted.toml")
    assert (loaded.n, loaded.tip, loaded.vector()) == (7, "finger", panda.vector())
    arm = SpatialArm(params)
    model, data = pinocchio_model(params)
    f = numeric(arm, params, arm.M, arm.c, arm.g, ca.gradient(arm.potential, arm.q))
    q, dq, tau = random_state(params, rng)
    M, c, g, grad = f(q, dq, tau)
    ref = reference_terms(model, data, q, dq, tau)
    assert_terms_match({"M": M, "c": c, "g": g}, ref)
    close(grad, ref.g)
    bare = SpatialArm(panda)
    assert not np.allclose(g, numeric(bare, panda, bare.g)(q, dq, tau)[0])  # the tool and the tilt act


def test_rotated_inertial_frame_is_brought_to_link_axes(panda, tmp_path):
    """A URDF may give the inertia in a rotated frame (inertial origin rpy); theta holds it in
    link axes. Pinocchio reads the rotated file independently; both must give the same M."""
    from scipy.spatial.transform import Rotation

    link = panda.links[2]
    rpy = np.array([0.3, 0.2, -0.1])
    R = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)
    ixx, ixy, ixz, iyy, iyz, izz = link.inertia
    local = R.T @ np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]) @ R
    old = f'<origin xyz="{link.com[0]} {link.com[1]} {link.com[2]}" rpy="0 0 0"/>'
    assert old in panda.urdf
    attrs = " ".join(f'{k}="{float(local[i, j])!r}"' for k, (i, j) in
                     zip(("ixx", "ixy", "ixz", "iyy", "iyz", "izz"), ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)),
                         strict=True))
    text = panda.urdf.replace(old, f'<origin xyz="{link.com[0]} {link.com[1]} {link.com[2]}" '
                                   f'rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/>')
    text = text.replace('ixx="0.037242" ixy="-0.004761" ixz="-0.011396" iyy="0.036155" iyz="-0.012805" izz="0.01083"',
                        attrs)
    assert attrs in text
    (tmp_path / "rot.urdf").write_text(text)
    rotated = load_robot(tmp_path / "rot.urdf")
    np.testing.assert_allclose(rotated.vector(), panda.vector(), rtol=1e-12, atol=1e-15)
    model, data = pinocchio_model(rotated)
    arm = SpatialArm(rotated)
    q = np.array([0.3, -0.5, 1.1, -1.9, 0.4, 1.5, -0.7])
    close(numeric(arm, rotated, arm.M, inputs=[arm.q])(q)[0], reference_terms(model, data, q, q, q).M)
