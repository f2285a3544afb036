"""SSP export and libcosim as a second, independent master: the same system, step and algorithm agree."""
from __future__ import annotations

import subprocess
import sys
import zipfile
from dataclasses import replace

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd

from hosmc.config.scenario import load_scenario
from hosmc.errors import ScenarioError
from hosmc.interop.libcosim import run_libcosim
from hosmc.interop.ssp import write_ssp
from hosmc.runner import fmu_paths, run_scenario
from tests.conftest import ROOT


def jacobi(name: str):
    scenario = load_scenario(name)
    return replace(scenario, run=replace(scenario.run, algorithm="jacobi"))


def test_export_is_a_valid_ssp_with_parameters_and_fmus(fmu_dir, tmp_path):
    scenario = load_scenario("T1_arbfnn")
    ssp = write_ssp(scenario, fmu_paths(scenario, fmu_dir, enumerations=False), tmp_path / "t1.ssp")
    names = zipfile.ZipFile(ssp).namelist()
    assert {"SystemStructure.ssd", "resources/controller.fmu", "resources/plant.fmu"} <= set(names)
    ssd = read_ssd(str(ssp), validate=True)  # checked against the SSP 1.0 schema
    components = {c.name: c for c in ssd.system.elements}
    assert components["controller"].source == "resources/controller.fmu"
    params = {p.name: p.value for b in components["controller"].parameterBindings
              for pset in b.parameterValues for p in pset.parameters}
    assert float(params["k_2"]) == 150.0 and int(params["law"]) == 1
    pairs = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert ("plant", "theta", "controller", "x[1]") in pairs and ("controller", "u", "plant", "F") in pairs


@pytest.mark.parametrize("name", ["T1_arbfnn", "T2_arbfnn"])
def test_libcosim_agrees_with_our_master_within_1e_6_rad(fmu_dir, name):
    scenario = jacobi(name)
    ours = run_scenario(scenario, fmu_dir)
    theirs = run_libcosim(scenario, fmu_dir)
    assert ours.completed and len(theirs) == len(ours.frame) == 10001
    delta = np.abs(ours.frame["plant.theta"].to_numpy()[1:] - theirs["plant.theta"].to_numpy()[1:])
    assert delta.max() <= 1e-6
    assert np.abs(ours.frame["plant.theta"]).max() > 0.05  # the trajectories are not trivial


def test_libcosim_engine_refuses_what_it_cannot_do(fmu_dir):
    with pytest.raises(ScenarioError, match="run.algorithm"):
        run_libcosim(load_scenario("T1_arbfnn"), fmu_dir)


def test_cli_export_and_run_with_libcosim(fmu_dir, tmp_path):
    scenario = tmp_path / "t1j.toml"
    text = load_scenario("T1_arbfnn").path
    scenario.write_text(open(text).read().replace('algorithm = "gauss-seidel"', 'algorithm = "jacobi"')
                        .replace('order = ["controller", "plant"]\n', ""))
    done = subprocess.run([sys.executable, "-m", "hosmc", "export-ssp", str(scenario), "--out",
                           str(tmp_path / "x.ssp"), "--fmu-dir", str(fmu_dir)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr and (tmp_path / "x.ssp").exists()
    done = subprocess.run([sys.executable, "-m", "hosmc", "run", str(scenario), "--engine", "libcosim", "--out",
                           str(tmp_path / "o"), "--fmu-dir", str(fmu_dir)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert "IAE" in done.stdout and (tmp_path / "o" / "result.csv").exists()


def test_the_libcosim_engine_reports_the_metrics_of_our_master(fmu_dir, tmp_path):
    import json
    import subprocess
    import sys

    text = (ROOT / "harness" / "config" / "scenarios" / "T1_pid.toml").read_text()
    scenario = tmp_path / "jacobi.toml"
    scenario.write_text(text.replace('algorithm = "gauss-seidel"', 'algorithm = "jacobi"').replace(
        "horizon_s = 10.0", "horizon_s = 2.0"))
    summaries = {}
    for engine in ("fmpy", "libcosim"):
        done = subprocess.run([sys.executable, "-m", "hosmc", "run", str(scenario), "--engine", engine, "--out",
                               str(tmp_path / engine), "--fmu-dir", str(fmu_dir)], capture_output=True, text=True,
                              timeout=1800)
        assert done.returncode == 0, done.stderr
        summaries[engine] = json.loads((tmp_path / engine / "metrics.json").read_text())
    assert summaries["libcosim"]["steps"] == summaries["fmpy"]["steps"] == 2000
    for name in ("IAE", "ITAE", "ISE", "tv_u_per_s", "max_abs_u"):
        assert summaries["libcosim"]["metrics"][name] == pytest.approx(summaries["fmpy"]["metrics"][name], rel=1e-6)


def test_the_exported_ssp_alone_reproduces_hosmc_run_in_libcosim(fmu_dir, tmp_path):
    """Self-contained: libcosim's from_ssp_file(folder) with no further argument (the step size is in the
    package, the reference and the disturbance are components of it) gives our master's Jacobi run."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    from hosmc.runner import run_scenario

    base = load_scenario("T2_arbfnn")  # a sine reference and a step disturbance
    scenario = replace(base, run=replace(base.run, algorithm="jacobi", horizon_s=6.0))
    folder = write_ssp(scenario, fmu_paths(scenario, fmu_dir, enumerations=False), tmp_path / "t2", fmu_dir)
    ssd = (folder / "SystemStructure.ssd").read_text()
    assert 'baseStepSize="0.001"' in ssd and 'unit="rad"' in ssd and 'startElement="reference"' in ssd
    assert {p.name for p in (folder / "resources").iterdir()} == {"controller.fmu", "plant.fmu", "reference.fmu",
                                                                   "disturbance1.fmu"}
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_ssp_file(str(folder))
    plant = execution.slave_index_from_instance_name("plant")
    theta = {v.name.decode(): v.reference for v in execution.slave_variables(plant)}["theta"]
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    theirs = []
    for _ in range(6000):
        execution.step()
        theirs.append(observer.last_real_values(plant, [theta])[0])
    del execution
    ours = run_scenario(scenario, fmu_dir).frame["plant.theta"].to_numpy()[1:]
    assert np.max(np.abs(np.array(theirs) - ours)) < 1e-6


def test_libcosim_runs_the_native_fmus_as_our_master_does(fmu_dir):
    """The second master with the native builds (the controller's integer-law one, as for the Python FMUs):
    libcosim and our master agree on them as on the Python FMUs, and the native run is the Python one."""
    from hosmc.runner import use_native

    scenario = jacobi("T1_arbfnn")
    python = run_scenario(scenario, fmu_dir)
    use_native(True)
    try:
        ours, theirs = run_scenario(scenario, fmu_dir), run_libcosim(scenario, fmu_dir)
        paths = fmu_paths(scenario, fmu_dir, enumerations=False)
    finally:
        use_native(False)
    assert {p.parent.name for p in paths.values()} == {"integer_law", "native"}
    assert ours.completed and len(theirs) == len(ours.frame) == 10001
    theta = ours.frame["plant.theta"].to_numpy()
    assert np.abs(theta[1:] - theirs["plant.theta"].to_numpy()[1:]).max() <= 1e-6
    assert np.abs(theta - python.frame["plant.theta"].to_numpy()).max() <= 1e-9
