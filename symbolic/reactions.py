"""The laws of the reactions to a detected collision, as symbolic expressions over any arm model.

The paper answers a detection with one strategy (wait until quasi-static, then the hybrid
law of eqs. 11-17). The collision-handling work that grew from the same residual offers
others; their torque laws are derived here once and generated into ``<name>_laws.c``, so the
controller layer (``codegen/c/sensorless_reaction.c``) only sequences them:

* :func:`reflex_torque` - the torque reflex ``tau = g(q) + K_R r``: gravity compensated, the
  arm yields along the estimated contact torque, amplified by ``K_R`` (De Luca,
  Albu-Schaeffer, Haddadin & Hirzinger, IROS 2006, "reflex torque" reaction);
* :func:`admittance_reference` - the admittance reflex ``dq_ref = K_R r`` integrated into the
  position reference that computed torque (:func:`symbolic.laws.computed_torque`) then tracks:
  the arm moves as if pushed by the contact (same source, "admittance mode" reaction).

The ``stop`` (computed torque to the estimate at detection, velocity zero) and ``retract``
(computed torque along the recorded path, reversed) reactions reuse
:func:`symbolic.laws.computed_torque` with the reference the controller layer sequences.
"""

from __future__ import annotations

import casadi as ca

from .joint_space import JointSpaceModel

__all__ = ["admittance_reference", "reaction_functions", "reflex_torque"]


def reflex_torque(arm: JointSpaceModel, q, r, K_R):
    """Torque reflex ``tau = g(q) + K_R r`` (N m).

    Parameters
    ----------
    q : SX
        Joint position, rad.
    r : SX
        Residual of eq. (5), the estimate of the contact torque ``tau_c``, N m.
    K_R : SX
        Reflex gain per joint, dimensionless (``K_R = 0`` leaves the arm floating under
        gravity compensation; the contact then acts on it alone).
    """
    return arm.bind(arm.g, q=q) + K_R * r


def admittance_reference(q_ref, r, K_R, Ts):
    """One sample of the admittance reflex: ``dq_ref = K_R r``, ``q_ref += Ts dq_ref``.

    Parameters
    ----------
    q_ref : SX
        Position reference at the previous sample, rad.
    r : SX
        Residual, N m.
    K_R : SX
        Admittance gain per joint, rad/(N m s).
    Ts : SX
        Time since the previous sample, s.

    Returns
    -------
    (q_ref_next, dq_ref) : tuple of SX
        The new reference (rad) and its velocity (rad/s), for computed torque.
    """
    dq_ref = K_R * r
    return q_ref + Ts * dq_ref, dq_ref


def reaction_functions(arm: JointSpaceModel, prefix: str, fn) -> list[ca.Function]:
    """The generated functions of this module for ``arm``, named ``<prefix>_<law>`` through ``fn``.

    ``fn(name, inputs, outputs)`` builds one named :class:`casadi.Function` (the project's
    options), so these join the ``laws`` group like every other law.
    """
    n = arm.n
    q, r, K_R, q_ref = (ca.SX.sym(k, n) for k in ("q", "r", "K_R", "q_ref"))
    Ts = ca.SX.sym("Ts")
    nxt, dq_ref = admittance_reference(q_ref, r, K_R, Ts)
    return [
        fn(f"{prefix}_reflex_torque", {"q": q, "r": r, "K_R": K_R, "theta": arm.theta},
           {"tau": reflex_torque(arm, q, r, K_R)}),
        fn(f"{prefix}_admittance_reference", {"q_ref": q_ref, "r": r, "K_R": K_R, "Ts": Ts},
           {"q_ref_next": nxt, "dq_ref": dq_ref}),
    ]
