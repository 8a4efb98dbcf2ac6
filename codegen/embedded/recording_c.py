"""A recorded closed-loop run written as the C data the replay program compiles in.

The replay program (``main.c``) needs the controller's parameters, the encoder quanta and
one row of encoder counts per sample as constants (``recording.h``). Counts stay integers,
so the target rebuilds exactly the host's ``q_meas = count * quantum`` (bit-exact in double).
Where the run comes from (a co-simulation, see :mod:`cosim.recording`) is not this module's
business: it takes the parameters, quanta and counts as they are.
"""

from __future__ import annotations

import ctypes as C
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..binding import ControllerConfig

__all__ = ["write_c"]


def _c_value(value) -> str:
    """A C initializer of a ctypes value: a nested struct by designators, an array by its items."""
    if isinstance(value, C.Structure):
        return "{" + ", ".join(f".{name} = {_c_value(getattr(value, name))}" for name, _ in value._fields_) + "}"
    if isinstance(value, float):
        return f"R({value!r})"
    if isinstance(value, (list, tuple, C.Array)):
        return "{" + ", ".join(_c_value(v) for v in value) + "}"
    return str(value)


def write_c(config: ControllerConfig, quantum: Sequence[float], counts: np.ndarray, path: Path) -> Path:
    """Write ``recording.c`` for the replay program; return its path.

    Parameters
    ----------
    config : ControllerConfig
        Controller parameters of the run.
    quantum : sequence of float
        Encoder resolution per joint, rad per count.
    counts : ndarray of int, (steps, n)
        Encoder counts per sample.
    path : Path
        File to write (its folder is created).
    """
    params = config.to_struct()
    fields = []
    for name, _ in params._fields_:
        value = getattr(params, name)
        fields.append(f"    .{name} = {_c_value(value)},")
    rows = ",\n".join("    {" + ", ".join(str(int(c)) for c in row) + "}" for row in counts)
    text = "\n".join([
        "/* Written by codegen.embedded.recording_c from a recorded closed-loop run; do not edit. */",
        '#include "recording.h"',
        "#define R(x) ((casadi_real)(x))",
        "const sensorless_params rec_params = {",
        *fields,
        "};",
        f"const casadi_real rec_quantum[SENSORLESS_N] = {_c_value([float(v) for v in quantum])};",
        f"const casadi_real rec_Ts = R({config.Ts!r});",
        f"const int rec_steps = {len(counts)};",
        f"const int32_t rec_counts[{len(counts)}][SENSORLESS_N] = {{",
        rows,
        "};",
        "",
    ])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path
