"""Every bundled robot, whatever its kind: generated C that loads, compiled laws equal to the symbolic ones.

For each robot of ``codegen/robots`` (planar TOML or spatial URDF) this checks the contracts a
user bringing their own arm relies on: ``generated/<name>_dynamics.c`` compiled alone loads with
``casadi.external`` and equals the symbolic model; every law of ``lib<name>_controller.so``
equals its CasADi function to 1e-12; the controller runs a step.
"""

from __future__ import annotations

import subprocess
from functools import cache

import casadi as ca
import numpy as np
import pytest
from conftest import generic_config

from codegen.binding import Controller, GeneratedFunction, RobotSizes
from codegen.build import GENERATED, library_path
from codegen.robot_file import bundled_robots, load_robot
from symbolic.functions import build

pytestmark = pytest.mark.compiler
ROBOTS = bundled_robots()


@cache
def _groups(robot: str) -> dict:
    return build(load_robot(robot))


def _laws():
    return [(r, f.name()) for r in ROBOTS for f in _groups(r)["laws"]]


def _random_args(f: ca.Function, theta, rng) -> list[np.ndarray]:
    args = []
    for i in range(f.n_in()):
        name, rows, cols = f.name_in(i), f.size1_in(i), f.size2_in(i)
        value = rng.uniform(-1, 1, rows if cols == 1 else (rows, cols))  # a matrix input: the point law's points
        if name == "theta":
            value = np.asarray(theta)
        elif name == "Ts":
            value = np.array([1e-3])
        elif name in ("omega", "K", "Kp", "Kd", "gains"):
            value = np.abs(value) * 50 + 1
        args.append(value)
    return args


@pytest.mark.parametrize(("robot", "name"), _laws(), ids=[n for _, n in _laws()])
def test_compiled_law_equals_symbolic(robot, name):
    symbolic = next(f for f in _groups(robot)["laws"] if f.name() == name)
    compiled = GeneratedFunction(name, library_path(robot), robot)
    rng = np.random.default_rng(3)
    theta = load_robot(robot).vector()
    for _ in range(10):
        args = _random_args(symbolic, theta, rng)
        for a, b in zip(compiled(*args), symbolic.call(args), strict=True):
            b = np.array(b).ravel(order="F")
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(b).max()))


@pytest.mark.parametrize("robot", ROBOTS)
def test_dynamics_file_loads_with_casadi_external(robot, tmp_path):
    """The host contract: ``cc -shared -fPIC <name>_dynamics.c`` and ``casadi.external("<name>_...", lib)``."""
    lib = tmp_path / f"lib{robot}_dynamics.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O1", str(GENERATED / f"{robot}_dynamics.c"), "-o", str(lib)],
                   check=True)
    rng = np.random.default_rng(5)
    for f in _groups(robot)["dynamics"]:
        ext = ca.external(f.name(), str(lib))
        for _ in range(3):
            args = [rng.uniform(-1, 1, f.size1_in(i)) for i in range(f.n_in())]
            for a, b in zip(ext.call(args), f.call(args), strict=True):
                np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("robot", ROBOTS)
def test_controller_steps_at_rest(robot):
    """At rest at q_d with no contact the residual stays zero and the torque holds gravity."""
    n = RobotSizes.read(robot).n
    q = np.linspace(0.1, 0.4, n)
    g = np.array(next(f for f in _groups(robot)["dynamics"] if f.name().endswith("_gravity"))(q)).ravel()
    ctl = Controller(generic_config(robot, q))
    for k in range(5):
        out = ctl.step(k * 1e-3, q)
    np.testing.assert_allclose(out.tau[:], g, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out.r[:], 0.0, atol=1e-9)
