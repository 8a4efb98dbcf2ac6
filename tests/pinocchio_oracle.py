"""Pinocchio as the independent reference for joint-space dynamics (test helper, not a test).

Pinocchio (``pin``) is a rigid-body library of its own; the code under test never imports it.
:func:`reference_terms` gives the terms the symbolic models and the generated C must match;
:func:`assert_close` is the relative comparison the tests use (1e-9 of the reference's size).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

RTOL = 1e-9


@dataclass(frozen=True)
class RigidBodyTerms:
    """Joint-space terms at one state: M (kg m^2), c, g, alpha of eq. (4) (N m), p (kg m^2/s), ddq (rad/s^2)."""

    M: np.ndarray
    c: np.ndarray
    g: np.ndarray
    alpha: np.ndarray
    p: np.ndarray
    ddq: np.ndarray


def reference_terms(model: pin.Model, data: pin.Data, q, dq, tau) -> RigidBodyTerms:
    """The terms from Pinocchio's CRBA, RNEA, Coriolis matrix and ABA.

    ``alpha = g + C dq - M_dot dq = g - C^T dq`` since Pinocchio's C satisfies ``M_dot = C + C^T``.
    """
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T  # Pinocchio fills the upper triangle
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    C = pin.computeCoriolisMatrix(model, data, q, dq).copy()
    c = pin.nonLinearEffects(model, data, q, dq) - g
    return RigidBodyTerms(M=M, c=c, g=g, alpha=g - C.T @ dq, p=M @ dq, ddq=pin.aba(model, data, q, dq, tau).copy())


def assert_close(actual, reference, rtol: float = RTOL) -> None:
    """Relative agreement, with the absolute floor scaled by the reference's size."""
    reference = np.asarray(reference)
    np.testing.assert_allclose(actual, reference, rtol=rtol, atol=rtol * max(np.max(np.abs(reference)), 1e-300))


def assert_terms_match(actual: dict, reference: RigidBodyTerms, rtol: float = RTOL) -> None:
    """Every term named in ``actual`` (``{"M": ..., "c": ...}``) against the reference."""
    for name, value in actual.items():
        try:
            assert_close(value, getattr(reference, name), rtol)
        except AssertionError as exc:
            raise AssertionError(f"{name}: {exc}") from None
