"""Contact identification on a spatial arm from the residual alone (Sect. III in 3-D).

Isolation is eq. (8) as for planar arms (:func:`symbolic.identification.isolated_link`):
a contact on link k leaves the residuals of the joints distal to it near zero. With the
contact point known in link k's frame (the tip, or a point a scenario gives), a pure force
F (N, root frame) there gives ``r = tau_c = J_c^T F`` (eq. 2 at DC, eq. 7), with J_c the
3 x n linear Jacobian of the point, whose columns beyond k are zero. The estimate is
``F = (J_k^T)^# r_{1..k} = (J_k J_k^T)^{-1} J_k r_{1..k}`` with ``J_k = J_c[:, 1..k]``.

It exists only where ``J_k`` has rank 3: never on links 1 and 2 (fewer than three joints
move them), and not where the first k joint axes leave some direction of the point's motion
unreachable (e.g. the Panda's link 3 when joint 2 is at 0 and axes 1 and 3 coincide).
The rank check compares the smallest singular value of ``J_k`` with
:data:`SIGMA_FLOOR`: a residual error of 1 N m then moves F by at most ``1/SIGMA_FLOOR``
N. Where the check fails the force entries are zero and ``identifiable`` is 0.
"""

from __future__ import annotations

import math

import casadi as ca

from .identification import isolated_link
from .spatial import SpatialArm

__all__ = ["IDENT_SPATIAL_OUTPUTS", "SIGMA_FLOOR", "identify_any_point", "identify_point", "smallest_eigenvalue"]

#: Layout of the estimate vector of :func:`identify_any_point` (its length is fixed).
IDENT_SPATIAL_OUTPUTS = ("link", "force_x", "force_y", "force_z", "point_x", "point_y", "point_z",
                         "sigma_min", "fit_error", "identifiable")
#: Smallest singular value (m, i.e. m/rad) of J_k accepted as rank 3: 2 cm, so that 1 N m of
#: residual error is at most 50 N of force error.
SIGMA_FLOOR = 0.02


def smallest_eigenvalue(A) -> ca.SX:
    """Smallest eigenvalue of a symmetric 3 x 3 SX matrix, in closed form (trigonometric).

    With ``q = tr(A)/3``, ``p = sqrt(tr((A - qI)^2)/6)`` and ``B = (A - qI)/p`` the
    eigenvalues are ``q + 2 p cos(phi + 2 pi j/3)`` with ``phi = acos(det(B)/2)/3``;
    the smallest is ``j = 1``. For ``A = qI`` (``p = 0``) it is q.
    """
    q = ca.trace(A) / 3
    shifted = A - q * ca.SX.eye(3)
    p = ca.sqrt(ca.sum1(ca.sum2(shifted * shifted)) / 6)
    tiny = 1e-300
    half_det = ca.det(shifted / ca.fmax(p, tiny)) / 2
    phi = ca.acos(ca.fmin(ca.fmax(half_det, -1), 1)) / 3
    return ca.if_else(p > tiny, q + 2 * p * ca.cos(phi + 2 * math.pi / 3), q)


def identify_point(arm: SpatialArm, r, k: int, offset, floor=SIGMA_FLOOR) -> list:
    """Force at a known point of link ``k`` from residual ``r`` (taken as tau_c).

    Parameters
    ----------
    r : SX
        Residual, N m (n).
    k : int
        Link index, 1-based.
    offset : SX or sequence
        Contact point in link k's frame, m (3).
    floor : float or SX
        Smallest singular value of J_k accepted, m.

    Returns
    -------
    list of SX
        ``[F_x, F_y, F_z (N, root frame), x, y, z (m, contact point in the root frame),
        sigma_min (m), fit_error (N m, ||r - J_c^T F||), identifiable (0/1)]``.
    """
    J = arm.point_jacobian(k, offset)[:, :k]
    JJt = ca.mtimes(J, J.T)
    sigma_min = ca.sqrt(ca.fmax(smallest_eigenvalue(JJt), 0))
    ok = (k >= 3) * (sigma_min > floor)
    force = ok * ca.solve(JJt + (1 - ok) * ca.SX.eye(3), ca.mtimes(J, r[:k]))
    fit_error = ca.norm_2(r - ca.mtimes(arm.point_jacobian(k, offset).T, force))
    point = arm.point(k, offset)
    return [force[0], force[1], force[2], point[0], point[1], point[2], sigma_min, fit_error, ok]


def identify_any_point(arm: SpatialArm, r, threshold, offsets, floor=SIGMA_FLOOR) -> list:
    """:func:`isolated_link` (eq. 8) then :func:`identify_point` on that link; zeros when none.

    Parameters
    ----------
    offsets : SX
        3 x n: column k-1 is the assumed contact point on link k, m, in link k's frame.

    Returns
    -------
    list of SX
        The :data:`IDENT_SPATIAL_OUTPUTS`: ``[link, F_x, F_y, F_z, x, y, z, sigma_min,
        fit_error, identifiable]``.
    """
    link = isolated_link(r, threshold)
    out = [ca.SX(0)] * (len(IDENT_SPATIAL_OUTPUTS) - 1)
    for k in range(1, arm.n + 1):
        est = identify_point(arm, r, k, offsets[:, k - 1], floor)
        out = [ca.if_else(link == k, e, o) for e, o in zip(est, out, strict=True)]
    return [link, *out]
