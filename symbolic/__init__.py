"""Symbolic model of a planar n-joint arm and the laws of De Luca & Mattone, in CasADi.

No I/O: parameters arrive as :class:`ArmParameters` objects or symbolic vectors; the
named CasADi functions that code generation and the tests use come from
:mod:`symbolic.functions`.
"""

from .arm import PlanarArm
from .parameters import ArmParameters, Link, ParameterError

__all__ = ["ArmParameters", "Link", "ParameterError", "PlanarArm"]
