"""The plant FMU ``Arm2RPlant``: the paper's two-link arm with encoders and compliant obstacles.

One set of C sources (``c/``) over the generated dynamics (``generated/arm2r_model.c``) is
built as an FMI 3.0 and an FMI 2.0 Co-Simulation FMU by :mod:`cosim.plant.build`; the
variable list lives once in :mod:`cosim.plant.variables`; :mod:`cosim.plant.fmu` drives an
instance of either version from Python with little per-step overhead.
"""
