"""The plant's modelDescription.xml is read once for checking and opening it (cosim.plant.fmu.model_description),
and read again when the file changes."""

from __future__ import annotations

import os
import shutil

import fmpy
import pytest

from cosim.master import default_plant
from cosim.plant import fmu
from cosim.run import PlantFileError, check_plant


@pytest.fixture
def counted(monkeypatch):
    reads = []
    real = fmu.read_model_description

    def read(path):
        reads.append(path)
        return real(path)

    monkeypatch.setattr(fmu, "read_model_description", read)
    monkeypatch.setattr(fmpy, "read_model_description", read)  # whoever reads it, through fmpy, is counted
    fmu._model_description.cache_clear()
    yield reads
    fmu._model_description.cache_clear()


def test_checking_and_opening_the_plant_read_its_description_once(counted, tmp_path):
    path = tmp_path / "plant.fmu"
    shutil.copy(default_plant(), path)
    check_plant(path)
    with fmu.PlantFMU(path) as plant:
        assert plant.model_description.coSimulation is not None
    assert len(counted) == 1
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))  # a rebuilt FMU: read again
    check_plant(path)
    assert len(counted) == 2


def test_a_broken_description_is_not_remembered(counted, tmp_path):
    """A file that failed is read again once fixed (errors are not cached), and fails with the file named."""
    import zipfile

    path = tmp_path / "plant.fmu"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", "<fmiModelDescription")
    for _ in range(2):
        with pytest.raises(PlantFileError, match=r"plant\.fmu: modelDescription\.xml is not valid"):
            check_plant(path)
    assert len(counted) == 2
