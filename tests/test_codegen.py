"""Code generation: generated/ is in sync with the symbolic model, deterministic, and self-contained."""

from __future__ import annotations

import subprocess

import pytest

from codegen.build import GENERATED, WARNINGS
from codegen.generate import generate, render_all


def test_generated_folder_is_in_sync(robot):
    """CI's staleness check: what codegen would write is exactly what is committed."""
    for name, text in render_all(robot).items():
        assert (GENERATED / name).read_text() == text, f"generated/{name} is stale: run `make codegen`"


def test_generation_is_deterministic_and_idempotent(robot, tmp_path):
    first = generate(robot, tmp_path)
    assert {p.name for p in first} == set(render_all(robot))
    assert generate(robot, tmp_path) == []  # second run rewrites nothing


def test_contract_functions_exist(robot):
    header = render_all(robot)["arm2r_dynamics.h"]
    for fn in ("arm2r_mass_matrix", "arm2r_coriolis", "arm2r_gravity", "arm2r_alpha", "arm2r_momentum",
               "arm2r_forward_dynamics"):
        for suffix in ("(", "_work(", "_sparsity_in(", "_n_in("):
            assert f"int {fn}{suffix}" in header or f" {fn}{suffix}" in header, fn + suffix


@pytest.mark.compiler
def test_dynamics_file_compiles_alone(tmp_path):
    out = tmp_path / "libdyn.so"
    cmd = ["cc", *WARNINGS, "-Wno-unused-parameter", "-shared", "-fPIC", str(GENERATED / "arm2r_dynamics.c"),
           "-o", str(out), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    nm = subprocess.run(["nm", "-D", "--defined-only", str(out)], capture_output=True, text=True).stdout
    assert " T arm2r_mass_matrix" in nm and " T arm2r_forward_dynamics" in nm
