"""Every plant FMU is a source FMU: its ``sources/`` rebuild a binary that runs bit-identically.

A user on another platform has only what the FMU carries. So each test takes the built FMU,
deletes its ``binaries/``, compiles ``sources/`` the way an importer would — fmpy's
``build_platform_binary`` (CMake, fmpy's own FMI headers) for both versions, and for FMI 3.0
also a plain ``cc`` command assembled here from ``sources/buildDescription.xml`` alone — zips
it again and runs a few seconds of the bundled closed loop (the compiled controller driving
the plant into its obstacle) with the rebuilt FMU and with the original: every logged column
must be equal bit for bit. fmpy's ``validate_fmu`` (which also checks the build description
against the FMI 3.0 schema) must find nothing.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.build import build_platform_binary
from fmpy.util import create_zip_archive
from fmpy.validation import validate_fmu

from codegen.build import ROOT
from cosim.master import simulate
from cosim.plant.build import build_fmu, planar_robots
from cosim.plant.generate import model_identifier, source_set
from cosim.scenario import SCENARIOS_DIR, load_scenario

pytestmark = pytest.mark.compiler

VERSIONS = ("3.0", "2.0")
ROBOTS = planar_robots()
FMI_HEADERS = Path(fmpy.__file__).resolve().parent / "c-code"  # the importer supplies the FMI headers
STOP_TIME = 5.0  # s: free motion, the collision and the switch to the hybrid law (paper: ~3-4 s)


def scenario_of(robot: str):
    """The first bundled scenario of ``robot`` that has an obstacle (the closed loop touches it)."""
    for path in sorted(SCENARIOS_DIR.glob("*.toml")):
        scenario = load_scenario(path)
        if scenario.robot.name == robot and scenario.plant_parameters.get("obstacle[1].radius", 0.0) > 0.0:
            return scenario
    pytest.fail(f"no bundled scenario of {robot} with an obstacle")


@pytest.fixture(scope="module", params=[(r, v) for r in ROBOTS for v in VERSIONS], ids=lambda p: f"{p[0]}-fmi{p[1]}")
def built(request):
    robot, version = request.param
    return robot, version, build_fmu(version, robot=robot)


def unpack_without_binary(fmu: Path, into: Path) -> Path:
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(into)
    shutil.rmtree(into / "binaries")
    return into


def closed_loop(robot: str, plant: Path):
    data, info = simulate(scenario_of(robot), plant_path=plant, stop_time=STOP_TIME, loop="python")
    assert info.rows == round(STOP_TIME / 1e-3) + 1
    return data


def assert_same_run(robot: str, original: Path, rebuilt: Path) -> None:
    a, b = closed_loop(robot, original), closed_loop(robot, rebuilt)
    assert a.keys() == b.keys()
    for name in a:
        assert np.array_equal(a[name], b[name], equal_nan=True), f"{name} differs"
    assert np.any(a["contact.active"]), "the run never touches the obstacle"


def test_sources_are_exactly_the_compiled_files(built):
    robot, version, fmu = built
    with zipfile.ZipFile(fmu) as zf:
        names = {n for n in zf.namelist() if n.startswith("sources/")}
        texts = {n: zf.read(n).decode() for n in names}
    expected = {f"sources/{f.name}" for f in source_set(version, robot)}
    assert names - {"sources/buildDescription.xml"} == expected
    assert ("sources/buildDescription.xml" in names) == (version == "3.0")
    # every quoted include of a shipped file is shipped too; nothing names a path of this machine
    for name, text in texts.items():
        for inc in re.findall(r'#include\s+"([^"]+)"', text):
            assert inc.startswith("fmi") or f"sources/{inc}" in names, f"{name} includes {inc}, not shipped"
        assert str(ROOT) not in text and "/home/" not in text, f"{name} holds an absolute path"
    compiled = [f.name for f in source_set(version, robot) if f.compiled]
    config = read_model_description(str(fmu)).buildConfigurations
    assert [config[0].modelIdentifier] == [model_identifier(robot)]
    assert config[0].sourceFileSets[0].sourceFiles == compiled


def test_validate_fmu_finds_no_problem(built):
    _, _, fmu = built
    assert validate_fmu(str(fmu)) == []


def test_zip_is_reproducible(built):
    robot, version, fmu = built
    before = fmu.read_bytes()
    build_fmu(version, robot=robot, force=True)
    assert fmu.read_bytes() == before
    with zipfile.ZipFile(fmu) as zf:
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}


@pytest.mark.cosim
@pytest.mark.slow
def test_fmpy_rebuilds_it_and_it_runs_identically(built, tmp_path):
    if shutil.which("cmake") is None:
        pytest.skip("cmake is absent (fmpy's build_platform_binary needs it; .ci/run installs it)")
    robot, _, fmu = built
    unzipdir = unpack_without_binary(fmu, tmp_path / "fmu")
    (tmp_path / "cmake").mkdir()
    build_platform_binary(unzipdir, build_dir=tmp_path / "cmake")
    rebuilt = tmp_path / fmu.name
    create_zip_archive(rebuilt, unzipdir)
    assert validate_fmu(str(rebuilt)) == []
    assert_same_run(robot, fmu, rebuilt)


def cc_command(unzipdir: Path, output: Path, cc: str = "cc") -> list[str]:
    """A plain compiler call from ``sources/buildDescription.xml`` alone (its one C configuration)."""
    sources = unzipdir / "sources"
    config = ET.parse(sources / "buildDescription.xml").getroot().find("BuildConfiguration")
    cmd = [cc, "-shared", "-fPIC", "-O2", "-isystem", str(FMI_HEADERS)]
    for files in config.findall("SourceFileSet"):
        cmd.append(f"-std={files.get('language').lower()}")
        cmd += [f"-I{sources / d.get('name')}" for d in files.findall("IncludeDirectory")]
        cmd += [f"-D{d.get('name')}={d.get('value')}" for d in files.findall("PreprocessorDefinition")]
        cmd += [str(sources / f.get("name")) for f in files.findall("SourceFile")]
    return [*cmd, "-o", str(output), *(f"-l{lib.get('name')}" for lib in config.findall("Library"))]


@pytest.mark.cosim
@pytest.mark.slow
@pytest.mark.parametrize("robot", ROBOTS)
def test_plain_cc_from_build_description_runs_identically(robot, tmp_path):
    fmu = build_fmu("3.0", robot=robot)
    unzipdir = unpack_without_binary(fmu, tmp_path / "fmu")
    binary = unzipdir / "binaries" / fmpy.platform_tuple / f"{model_identifier(robot)}.so"
    binary.parent.mkdir(parents=True)
    proc = subprocess.run(cc_command(unzipdir, binary), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rebuilt = tmp_path / fmu.name
    create_zip_archive(rebuilt, unzipdir)
    assert_same_run(robot, fmu, rebuilt)
