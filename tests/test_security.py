"""Nothing the harness loads is evaluated or unpickled, and FMU archives stay inside their folder."""
from __future__ import annotations

import stat
import zipfile

import pytest

from hosmc.builder.unpack import UnsafeArchiveError, safe_extract
from hosmc.config.scenario import parse_scenario
from hosmc.errors import ScenarioError
from hosmc.master.slave import Slave


def crafted(path, name, data=b"x", symlink=False):
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", "<fmiModelDescription/>")
        info = zipfile.ZipInfo(name)
        if symlink:
            info.external_attr = (stat.S_IFLNK | 0o777) << 16
        zf.writestr(info, data)
    return path


@pytest.mark.parametrize("name,symlink", [("../escaped.txt", False), ("resources/../../escaped.txt", False),
                                          ("/tmp/escaped_abs.txt", False), ("resources/link", True),
                                          ("C:\\\\windows\\\\evil.dll", False)])
def test_crafted_archives_are_refused_before_anything_is_written(tmp_path, name, symlink):
    archive = crafted(tmp_path / "evil.fmu", name, b"/etc/passwd" if symlink else b"x", symlink)
    target = tmp_path / "unpacked"
    target.mkdir()
    with pytest.raises(UnsafeArchiveError):
        safe_extract(archive, target)
    assert list(target.iterdir()) == []  # refused before extraction, not cleaned up after
    assert not (tmp_path / "escaped.txt").exists()


def test_slave_extracts_through_the_safe_path(tmp_path, plant_fmu):
    archive = tmp_path / "evil.fmu"
    with zipfile.ZipFile(plant_fmu) as src, zipfile.ZipFile(archive, "w") as dst:
        for item in src.infolist():
            dst.writestr(item, src.read(item))
        dst.writestr("../escaped.txt", "x")
    with pytest.raises(UnsafeArchiveError):
        Slave("plant", archive)
    assert not (tmp_path / "escaped.txt").exists()


def test_a_crafted_scenario_is_data_never_code(tmp_path):
    marker = tmp_path / "pwned"
    code = f"__import__('os').system('touch {marker}')"
    data = {"name": code, "description": "{0.__class__}",
            "system": {"fmus": {"plant": {"fmu": "CartPole", "parameters": {"theta_0_rad": 0.1}}}}}
    scenario = parse_scenario(data, "crafted.toml", tmp_path)
    assert scenario.name == code and not marker.exists()
    data["system"]["fmus"]["plant"]["parameters"]["theta_0_rad"] = code
    with pytest.raises(ScenarioError, match="must be a number"):
        parse_scenario(data, "crafted.toml", tmp_path)
    data["system"]["fmus"]["plant"]["parameters"] = {"__class__": {"__init__": 1}}
    with pytest.raises(ScenarioError):
        parse_scenario(data, "crafted.toml", tmp_path)
    assert not marker.exists()
