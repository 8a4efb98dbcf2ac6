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

import math
from dataclasses import dataclass

import casadi as ca

__all__ = ["FRICTION_LAYOUT", "JointFriction", "friction_size", "friction_torque", "friction_vector"]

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
    """The flat friction vector of per-joint ``viscous`` (N m s/rad), ``coulomb`` (N m), ``velocity`` v_s (rad/s)."""
    return [*map(float, viscous), *map(float, coulomb), float(velocity)]


@dataclass(frozen=True)
class JointFriction:
    """The friction a robot file states (its ``[friction]`` table), e.g. from an identification.

    Attributes
    ----------
    viscous, coulomb : tuple of float
        Per joint, N m s/rad and N m, each >= 0.
    velocity : float
        The Coulomb smoothing velocity v_s, rad/s, > 0.
    """

    viscous: tuple[float, ...]
    coulomb: tuple[float, ...]
    velocity: float

    def vector(self) -> list[float]:
        """The flat friction vector of :data:`FRICTION_LAYOUT`."""
        return friction_vector(self.viscous, self.coulomb, self.velocity)

    @classmethod
    def none(cls, n: int, velocity: float) -> JointFriction:
        """No friction on ``n`` joints (``velocity`` only keeps the law defined)."""
        return cls((0.0,) * n, (0.0,) * n, velocity)

    @classmethod
    def from_mapping(cls, data, n: int) -> JointFriction:
        """Validate ``{"viscous": [..], "coulomb": [..], "velocity": v_s}``; ValueError(field, rule) on a bad entry."""
        if not isinstance(data, dict) or set(data) != {"viscous", "coulomb", "velocity"}:
            raise ValueError("friction", "must be a table with exactly viscous, coulomb and velocity")
        out = {}
        for key in ("viscous", "coulomb"):
            values = data[key]
            if not isinstance(values, list) or len(values) != n or not all(_number(v) and v >= 0 for v in values):
                raise ValueError(f"friction.{key}", f"must be {n} finite numbers >= 0, got {values!r}")
            out[key] = tuple(float(v) for v in values)
        if not (_number(data["velocity"]) and data["velocity"] > 0):
            raise ValueError("friction.velocity", f"must be a finite number > 0 (rad/s), got {data['velocity']!r}")
        return cls(out["viscous"], out["coulomb"], float(data["velocity"]))


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
