"""A CasADi SX function evaluated on many points at once with numpy: its own instruction list run
over arrays, one numpy call per instruction instead of one virtual-machine pass per point.

``Function.map`` evaluates a function row by row (~3 us per row for the 2R kinematics); a figure
or a summary of a 200 s run needs 200,000 rows. :func:`evaluate` runs the function's algorithm
(CasADi's instructions: inputs, constants, operations, outputs) once with every variable a numpy
array over the rows, so the numbers are CasADi's expressions, derived, not retyped. Operations
without a numpy counterpart here raise ``NotImplementedError``; callers fall back to ``map``.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

__all__ = ["evaluate"]

_UNARY = {ca.OP_NEG: np.negative, ca.OP_SIN: np.sin, ca.OP_COS: np.cos, ca.OP_TAN: np.tan, ca.OP_EXP: np.exp,
          ca.OP_LOG: np.log, ca.OP_SQRT: np.sqrt, ca.OP_SQ: np.square, ca.OP_FABS: np.abs,
          ca.OP_TWICE: lambda x: 2 * x, ca.OP_INV: lambda x: 1 / x}
_BINARY = {ca.OP_ADD: np.add, ca.OP_SUB: np.subtract, ca.OP_MUL: np.multiply, ca.OP_DIV: np.divide,
           ca.OP_ATAN2: np.arctan2, ca.OP_POW: np.power, ca.OP_CONSTPOW: np.power}


@functools.lru_cache(maxsize=64)
def _program(f: ca.Function) -> tuple:
    """``f``'s instructions as ``(operation, inputs, outputs, constant)``, read from CasADi once per function
    (a function evaluated block after block, e.g. the 3D topics' kinematics, reads them once)."""
    program = []
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op not in _UNARY and op not in _BINARY and op not in (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST):
            raise NotImplementedError(f"operation {op} of {f.name()} has no numpy counterpart here")
        program.append((op, f.instruction_input(k), f.instruction_output(k),
                        f.instruction_constant(k) if op == ca.OP_CONST else None))
    return tuple(program)


def evaluate(f: ca.Function, *args) -> list[np.ndarray]:
    """Outputs of SX function ``f`` for ``rows`` points: each argument is (numel_in, rows) or a
    vector (numel_in,) shared by all points; each output comes back (numel_out, rows), column-major
    as CasADi stores it. Dense inputs and outputs only."""
    rows = max(np.shape(a)[1] for a in args if np.ndim(a) == 2)
    inputs = [np.asarray(a, dtype=float).reshape(f.numel_in(i), -1) for i, a in enumerate(args)]
    outputs = [np.zeros((f.numel_out(i), rows)) for i in range(f.n_out())]
    work: dict[int, np.ndarray | float] = {}
    for op, src, dst, const in _program(f):
        if op == ca.OP_INPUT:
            work[dst[0]] = inputs[src[0]][src[1]]
        elif op == ca.OP_OUTPUT:
            outputs[dst[0]][dst[1]] = work[src[0]]
        elif op == ca.OP_CONST:
            work[dst[0]] = const
        elif op in _UNARY:
            work[dst[0]] = _UNARY[op](work[src[0]])
        else:
            work[dst[0]] = _BINARY[op](work[src[0]], work[src[1]])
    return outputs
