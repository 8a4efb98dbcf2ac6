"""The plant's arm carrying an unknown payload: a point mass at the tip of the last link.

A real arm rarely carries exactly what its datasheet model says; the identification must
find the difference. :class:`LoadedPlanarArm` adds a point mass ``payload`` (kg) at the
tip (joint n + 1) of a :class:`symbolic.arm.PlanarArm` to its Lagrangian, so M, c, g and
the energy of the loaded arm come out of the same differentiation; nothing of the
payload's effect is typed. The parameter vector ``theta`` keeps its layout: the payload is
a separate symbol, used by the plant only (the controller knows a robot file, which an
identification may have fitted to the loaded arm).
"""

from __future__ import annotations

import casadi as ca

from .arm import PlanarArm

__all__ = ["LoadedPlanarArm"]


class LoadedPlanarArm(PlanarArm):
    """A planar arm of ``n`` joints with a point mass ``payload`` (kg, SX symbol) at its tip."""

    def __init__(self, n: int):
        self.payload = ca.SX.sym("payload")
        super().__init__(n)

    def _extra_energy(self) -> tuple:
        tip = self.joint(self.n + 1)  # the point at l_n along link n
        return 0.5 * self.payload * self.speed_squared(self.n, self.l[self.n - 1]), self.payload * self.g0 * tip[1]
