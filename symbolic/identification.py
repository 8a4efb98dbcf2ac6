"""Contact identification from the residual alone, Sect. III.

* :func:`isolated_link` - eq. (8): the collided link is the most distal joint whose
  residual exceeds the threshold.
* :func:`identify` - the contact estimate on link k for one of the two assumptions the
  paper names: ``"internal"`` (smooth obstacle, contact inside the link, no tangential
  force: unknowns d and the normal force) or ``"tip"`` (contact at the link's end,
  d = l_k known: unknowns the tangential and normal force). Both are linear in the
  unknowns once written as ``tau_c = A x``; A comes from the symbolic contact Jacobian
  (eqs. 9-10), never typed. On link 1 only the moment ``d_1 F_y`` is identifiable (eq. 9),
  and the result says so with ``identifiable = 0``.
"""

from __future__ import annotations

import casadi as ca

from .arm import PlanarArm

__all__ = ["IDENT_OUTPUTS", "MODELS", "identify", "identify_any", "isolated_link"]

MODELS = ("internal", "tip")
IDENT_OUTPUTS = ("link", "distance", "force_normal", "force_tangential", "moment", "identifiable")
#: A contact estimate is identifiable when the smallest singular value of A (eq. 10, with
#: both columns in metres: the moment column scaled by the link length L) exceeds this
#: fraction of L; below it d or F would be noise amplified by more than 1/(0.02 L).
CONDITION_FLOOR = 0.02


def isolated_link(r, threshold) -> ca.SX:
    """Most distal link k with ``|r_k| > threshold_k`` (eq. 8); one threshold per joint, or one for all."""
    link = ca.SX(0)
    shared = isinstance(threshold, (int, float)) or threshold.shape[0] == 1
    for k in range(r.shape[0]):
        link = ca.if_else(ca.fabs(r[k]) > (threshold if shared else threshold[k]), k + 1, link)
    return link


def _columns(arm: PlanarArm, k: int, model: str) -> ca.SX:
    """The n x 2 matrix A with ``tau_c = A x``, x = (F_n, d F_n) or (F_t, F_n)."""
    d = ca.SX.sym("d")
    J = arm.point_jacobian(k, d)
    if model == "internal":
        w = ca.mtimes(J.T, arm.normal(k))  # joint torques per unit normal force at d
        a = ca.substitute(w, d, 0)
        b = ca.substitute(w, d, 1) - a  # w is affine in d
        return ca.horzcat(a, b)
    if model == "tip":
        J_tip = ca.substitute(J, d, arm.l[k - 1])
        return ca.mtimes(J_tip.T, ca.horzcat(arm.direction(k), arm.normal(k)))
    raise ValueError(f"contact model must be one of {MODELS}, got {model!r}")


def identify(arm: PlanarArm, r, k: int, model: str = "internal") -> list:
    """Contact estimate on link ``k`` from residual ``r`` (taken as tau_c, eq. 7 at DC).

    Returns
    -------
    list of SX
        ``[distance (m), force_normal (N), force_tangential (N), moment (N m), identifiable]``
        on link ``k``. ``moment`` is ``d F_n``, identifiable on every link; the other three
        are meaningful only where ``identifiable`` is 1.
    """
    A = arm.bind(_columns(arm, k, model), q=arm.q)[:k, :]
    rk = r[:k]
    ata = ca.mtimes(A.T, A)
    L = arm.l[k - 1]
    scaled = ata * (ca.DM([[1, 1], [1, 1]]) if model == "tip" else ca.vertcat(ca.horzcat(1, L), ca.horzcat(L, L**2)))
    tr, det = scaled[0, 0] + scaled[1, 1], ca.det(scaled)
    sigma_min2 = 0.5 * (tr - ca.sqrt(ca.fmax(tr**2 - 4 * det, 0)))
    ok = (k >= 2) * (sigma_min2 > (CONDITION_FLOOR * L) ** 2)
    safe = ata + (1 - ok) * ca.SX.eye(2)
    x = ca.solve(safe, ca.mtimes(A.T, rk))
    if model == "internal":
        fn = x[0]
        d = x[1] / ca.if_else(ca.fabs(fn) > 0, fn, 1)
        ft = ca.SX(0)
        moment = rk[k - 1]
    else:
        ft, fn = x[0], x[1]
        d = arm.l[k - 1]
        moment = rk[k - 1]
    return [d, fn, ft, moment, ok]


def identify_any(arm: PlanarArm, r, threshold, model: str = "internal") -> list:
    """:func:`isolated_link` followed by :func:`identify` on that link; zeros when none.

    Returns ``[link, distance, force_normal, force_tangential, moment, identifiable]``.
    """
    link = isolated_link(r, threshold)
    out = [ca.SX(0)] * 5
    for k in range(1, arm.n + 1):
        est = identify(arm, r, k, model)
        out = [ca.if_else(link == k, e, o) for e, o in zip(est, out, strict=True)]
    return [link, *out]
