"""Several plant FMU instances in one process through :class:`cosim.plant.fmu.PlantFMU`.

Each instance's log messages reach that instance and no other, also once another instance
has been freed (in either order), so an instance's error names its own cause and never
calls into a freed one. ``make sanitize``-style runs of this file (ASan/UBSan FMU, see the
Makefile's SANITIZE_ENV) check the memory side of the same calls.
"""

from __future__ import annotations

import pytest
from fmpy import extract

from cosim.plant.build import build_all, fmu_path
from cosim.plant.fmu import PlantError, PlantFMU

pytestmark = pytest.mark.compiler
VERSIONS = ("2.0", "3.0")
NAN = float("nan")


@pytest.fixture(scope="module")
def fmus():
    build_all()
    return {v: fmu_path(v) for v in VERSIONS}


def _error(plant: PlantFMU, joint: int) -> str:
    """The message of one FMU error caused in ``plant`` (a NaN torque on ``joint``)."""
    with pytest.raises(PlantError) as info:
        plant.set({f"tau[{joint}]": NAN})
    return str(info.value)


def _open(fmus, version, shared, tmp_path):
    unzip = extract(str(fmus[version]), str(tmp_path / "fmu")) if shared else None
    plants = [PlantFMU(fmus[version], name, unzip_dir=unzip) for name in ("a", "b")]
    for p in plants:
        p.setup({})
    return plants


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("shared", [True, False], ids=["one-binary", "two-copies"])
@pytest.mark.parametrize("first_freed", [0, 1], ids=["free-a-first", "free-b-first"])
def test_each_instance_gets_its_own_messages(fmus, version, shared, first_freed, tmp_path):
    a, b = plants = _open(fmus, version, shared, tmp_path)
    try:
        assert "tau[1] must be finite, got nan" in _error(a, 1)
        assert "tau[2] must be finite, got nan" in _error(b, 2)
        assert "tau[1] must be finite" in _error(a, 1)  # a again, after b logged
        assert all("tau[1]" in m for m in a.messages) and len(a.messages) == 2
        assert all("tau[2]" in m for m in b.messages) and len(b.messages) == 1
        freed, alive = plants[first_freed], plants[1 - first_freed]
        freed.close()
        joint = 2 - first_freed  # a is joint 1, b joint 2
        count = len(alive.messages)
        for _ in range(3):  # the survivor's errors after the other was freed: its own, no crash
            assert f"tau[{joint}] must be finite, got nan" in _error(alive, joint)
        assert len(alive.messages) == count + 3
        again = PlantFMU(fmus[version], "c")  # a new instance after a freed one
        try:
            again.setup({})
            assert "tau[1] must be finite" in _error(again, 1)
            assert len(alive.messages) == count + 3 and list(again.messages) == [again.messages[0]]
            assert f"tau[{joint}] must be finite" in _error(alive, joint)
        finally:
            again.close()
        assert f"tau[{joint}] must be finite" in _error(alive, joint)
    finally:
        for p in plants:
            p.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_bad_parameter_message_with_another_instance_open(fmus, version):
    """Errors at instantiation and initialisation also reach the right instance."""
    with PlantFMU(fmus[version], "good") as good:
        good.setup({})
        bad = PlantFMU(fmus[version], "bad")
        try:
            with pytest.raises(PlantError, match=r"Variable m\[1\] must be > 0, got -1"):
                bad.setup({"m[1]": -1.0})
        finally:
            bad.close()
        assert list(good.messages) == []
        assert "tau[2] must be finite" in _error(good, 2)
