"""Shared fixtures: the real FMUs, built once per test session into a temporary folder."""
from __future__ import annotations

import math
import subprocess
from pathlib import Path

import pytest

from hosmc.builder.package import build_all

ROOT = Path(__file__).resolve().parent.parent


# fixtures that build real FMUs: a test using one (directly or through another fixture) is an integration test
FMU_FIXTURES = {"fmu_dir", "fmu3_dir", "controller_fmu", "plant_fmu"}


def pytest_configure(config):
    """Commands run without --fmu-dir build into a folder of this test session, not the user's cache."""
    import os
    import tempfile

    os.environ.setdefault("HOSMC_FMU_DIR", tempfile.mkdtemp(prefix="hosmc_test_fmus_"))


def pytest_collection_modifyitems(config, items):
    """A test that needs a built FMU is marked integration without having to say so."""
    for item in items:
        if FMU_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.integration)


@pytest.fixture(autouse=True)
def _unit_tests_build_no_fmu(request, monkeypatch):
    """The pyramid enforced: a test not marked integration that builds an FMU or runs a subprocess fails,
    saying so (so that `pytest -m "not integration"` stays the fast inner loop)."""
    if request.node.get_closest_marker("integration") is None:
        from pythonfmu import FmuBuilder

        def refuse(*args, **kwargs):
            raise AssertionError(f"{request.node.nodeid} builds an FMU: mark it integration "
                                 "(pytestmark = pytest.mark.integration)")

        monkeypatch.setattr(FmuBuilder, "build_FMU", staticmethod(refuse))

        class NoSubprocess(subprocess.Popen):
            def __init__(self, *args, **kwargs):
                raise AssertionError(f"{request.node.nodeid} runs a subprocess: mark it integration")

        monkeypatch.setattr(subprocess, "Popen", NoSubprocess)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fmus")
    build_all(out, n=2)
    return out


@pytest.fixture(scope="session")
def fmu3_dir(tmp_path_factory) -> Path:
    """The same FMUs as FMI 3.0 co-simulation FMUs."""
    out = tmp_path_factory.mktemp("fmus3")
    build_all(out, n=2, fmi=3)
    return out


@pytest.fixture(scope="session")
def controller_fmu(fmu_dir) -> Path:
    return fmu_dir / "ArbfnnHosmc.fmu"


@pytest.fixture(scope="session")
def plant_fmu(fmu_dir) -> Path:
    return fmu_dir / "CartPole.fmu"


def kill_after_journal_lines(proc: subprocess.Popen, journal: Path, lines: int, timeout_s: float = 300) -> set[int]:
    """SIGKILL a study (its process group) once its journal holds `lines` rows; the run numbers it recorded."""
    import json
    import os
    import signal
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and len(journal.read_text().splitlines()) >= lines:
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    return {json.loads(line)["run"] for line in journal.read_text().splitlines() if line.endswith("}")}


def sine_reference(t: float, count: int, amplitude: float = 0.5) -> list[float]:
    """y_d = amplitude sin(t) and its derivatives up to count - 1."""
    return [amplitude * math.sin(t + i * math.pi / 2) for i in range(count)]


class opened:
    """`with opened(fmu, params) as slave:` an initialised harness Slave, always closed afterwards."""

    def __init__(self, fmu: Path, parameters: dict | None = None, name: str = "dut", stop_time_s: float = 10.0,
                 calls_kind=None):
        from hosmc.master.slave import open_slave

        self.slave = open_slave(name, fmu, calls_kind=calls_kind)  # FMI 2.0 or 3.0, as the FMU says
        self.parameters, self.stop = parameters or {}, stop_time_s

    def __enter__(self):
        try:
            self.slave.instantiate(0.0, self.stop, self.parameters)
        except BaseException:
            self.slave.close()
            raise
        return self.slave

    def __exit__(self, *exc):
        self.slave.close()
        self.slave.remove_files()
        return False
