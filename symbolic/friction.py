"""Joint friction: viscous plus smooth Coulomb, the torque a real joint loses to its gearbox.

The plant and the controller share one friction law and one parameter vector,
``friction = [b_1..b_n, c_1..c_n, v_s]``: per joint the viscous coefficient ``b_i``
(N m s/rad) and the Coulomb level ``c_i`` (N m), and one smoothing velocity ``v_s``
(rad/s). The torque lost at velocity ``dq`` is

.. math:: \\tau_{f,i} = b_i \\dot q_i + c_i \\tanh(\\dot q_i / v_s),

so eq. (1) becomes ``M ddq + c + g + tau_f = tau + tau_c``. The ``tanh`` replaces the
sign function of the Coulomb model: it is smooth (the plant's fixed-step RK4 stays
accurate through velocity reversals) and reaches 96 % of ``c_i`` at ``|dq| = 2 v_s``.
``tau_f`` is linear in ``b`` and ``c`` for a fixed ``v_s``, which is what lets the
identification estimate them by least squares (:mod:`symbolic.regressor`).
"""

from __future__ import annotations

import casadi as ca

__all__ = ["FRICTION_LAYOUT", "friction_size", "friction_torque", "friction_vector"]

FRICTION_LAYOUT = "[b_i (N m s/rad), c_i (N m), v_s (rad/s)]"


def friction_size(n: int) -> int:
    """Length of the friction vector of an ``n``-joint arm."""
    return 2 * n + 1


def friction_torque(dq, friction) -> ca.SX:
    """Friction torque (N m) at joint velocities ``dq`` (rad/s) for ``friction`` laid out as :data:`FRICTION_LAYOUT`."""
    n = dq.shape[0]
    b, c, v_s = friction[:n], friction[n:2 * n], friction[2 * n]
    return b * dq + c * ca.tanh(dq / v_s)


def friction_vector(viscous, coulomb, velocity: float) -> list[float]:
    """The flat friction vector from per-joint ``viscous`` (N m s/rad), ``coulomb`` (N m) and ``velocity`` v_s (rad/s)."""
    return [*map(float, viscous), *map(float, coulomb), float(velocity)]
