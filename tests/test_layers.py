"""The packages are layered: ``symbolic`` derives, ``codegen`` generates and builds, ``cosim`` simulates.

Each layer may use the ones before it, never one after it: a ``codegen`` module that imports
``cosim`` would make the C toolchain depend on the co-simulation (its FMU, fmpy, dask) and
would let the two drift into a cycle. The imports are read from the source (``ast``), so a
lazy import inside a function counts as much as one at the top.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: Packages in layer order; each may import only those to its left (and itself).
LAYERS = ("symbolic", "codegen", "cosim")


def _imported_packages(path: Path) -> set[str]:
    """Top-level packages a module imports (absolute imports only; relative ones stay inside)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found


@pytest.mark.parametrize("layer", LAYERS[:-1])
def test_no_layer_imports_a_later_one(layer):
    later = set(LAYERS[LAYERS.index(layer) + 1:])
    offenders = {str(p.relative_to(ROOT)): sorted(_imported_packages(p) & later)
                 for p in sorted((ROOT / layer).rglob("*.py"))}
    assert {p: bad for p, bad in offenders.items() if bad} == {}
