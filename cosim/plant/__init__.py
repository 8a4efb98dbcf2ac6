"""The plant FMU ``<robot>_plant``: a planar arm of any joint count with encoders and compliant obstacles.

One set of C sources (``c/``) over a robot's generated dynamics (``generated/<robot>_model.c``)
is built as an FMI 3.0 and an FMI 2.0 Co-Simulation FMU per planar robot by
:mod:`cosim.plant.build`; the
variable list lives once in :mod:`cosim.plant.variables`; :mod:`cosim.plant.fmu` drives an
instance of either version from Python with little per-step overhead.
"""
