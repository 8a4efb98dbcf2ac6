"""The symbolic model that fits a robot's parameters: planar Lagrangian or spatial URDF.

One dispatch, so that code generation can build any robot without testing its kind. The
spatial model is imported only when asked for: it brings in ADAM and a URDF parser, which
take about a second to import and which planar arms never need.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .arm import PlanarArm
from .parameters import ArmParameters
from .spatial_parameters import SpatialParameters

if TYPE_CHECKING:
    from .spatial import SpatialArm

__all__ = ["arm_model"]


def arm_model(params: ArmParameters | SpatialParameters) -> PlanarArm | SpatialArm:
    """A :class:`PlanarArm` for planar parameters, a :class:`SpatialArm` for a URDF arm."""
    if isinstance(params, SpatialParameters):
        from .spatial import SpatialArm

        return SpatialArm(params)
    if isinstance(params, ArmParameters):
        return PlanarArm(params.n)
    raise TypeError(f"robot parameters must be ArmParameters or SpatialParameters, got {type(params).__name__}")
