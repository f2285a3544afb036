"""Batch studies on Dask: expansion, identical results whatever the workers, an external scheduler and
worker on loopback, instance reuse equal to fresh instances, failing runs recorded, bad sweep files."""
from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from hosmc.errors import ScenarioError
from hosmc.runner import run_scenario
from hosmc.studies.sweep import apply, expand, load_sweep, run_one, run_sweep

SMALL = Path(__file__).parent / "sweeps" / "small.toml"


def comparable(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=["wall_time_s"]).reset_index(drop=True)


def test_expansion_is_deterministic_with_common_random_numbers():
    sweep = load_sweep(SMALL)
    runs = expand(sweep)
    assert len(runs) == 2 * 2 * 2 and runs == expand(load_sweep(SMALL))
    by_sample = {}
    for r in runs:
        by_sample.setdefault(r["sample"], set()).add(r["plant.pole_mass_kg"])
    assert all(len(values) == 1 for values in by_sample.values())  # the same plants for every law and gain
    assert len({r["plant.pole_mass_kg"] for r in runs}) == 2


@pytest.fixture(scope="module")
def one_worker(fmu_dir):
    return run_sweep(load_sweep(SMALL), fmu_dir, workers=1, progress=False)


def test_results_do_not_depend_on_the_number_of_workers(fmu_dir, one_worker):
    two = run_sweep(load_sweep(SMALL), fmu_dir, workers=2, progress=False)
    assert (one_worker["status"] == "ok").all()
    pd.testing.assert_frame_equal(comparable(one_worker), comparable(two))


def test_reused_instances_give_what_fresh_ones_give(fmu_dir, one_worker):
    for _, row in one_worker.iloc[[0, 5]].iterrows():
        settings = {k: row[k] for k in ("run", "sample", "seed", "scenario", "controller.k_2",
                                        "noise.controller.x[1]", "plant.pole_mass_kg")}
        fresh = run_scenario(apply(settings, SMALL.parent), fmu_dir)
        from hosmc.studies.metrics import compute_metrics

        assert compute_metrics(fresh.frame, "plant.theta", "controller.u")["IAE"] == row["IAE"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def external_cluster(*worker_options: str):
    """A `dask scheduler` and one `dask worker` on loopback, as processes of their own; yields the address once
    the worker has joined, and stops both afterwards."""
    from dask.distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                  "--port", str(port), "--no-dashboard"], stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                               "--no-dashboard", *worker_options], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        while True:
            try:
                with Client(address, timeout=5) as client:
                    client.wait_for_workers(1, timeout=60)
                break
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.5)
        yield address
    finally:
        for proc in (worker, scheduler):
            proc.kill()
            proc.wait(timeout=30)


def test_an_external_scheduler_and_worker_on_loopback(fmu_dir, one_worker):
    with external_cluster("--nworkers", "1") as address:
        remote = run_sweep(load_sweep(SMALL), fmu_dir, scheduler=address, progress=False)
    pd.testing.assert_frame_equal(comparable(one_worker), comparable(remote))


def test_a_failing_run_is_recorded_and_the_study_goes_on(fmu_dir, tmp_path):
    (tmp_path / "short_arbfnn.toml").write_text((SMALL.parent / "short_arbfnn.toml").read_text())
    sweep_file = tmp_path / "failing.toml"
    sweep_file.write_text('base = "short_arbfnn.toml"\n[grid]\n"controller.k_2" = [-1.0, 150.0]\n'
                          '"run.step_size_s" = [0.001, 0.3]\n')
    frame = run_sweep(load_sweep(sweep_file), fmu_dir, workers=1, progress=False)
    assert len(frame) == 4
    good = frame[(frame["controller.k_2"] == 150.0) & (frame["run.step_size_s"] == 0.001)]
    assert list(good["status"]) == ["ok"]
    bad = frame[frame["status"] == "failed"]
    assert len(bad) == 3 and bad["error"].str.len().min() > 10
    assert bad["error"].str.contains("k_2").any() and bad["error"].str.contains("whole number of steps").any()


def test_run_one_never_raises(fmu_dir):
    row = run_one({"run": 0, "sample": 0, "seed": 0, "scenario": "no_such_scenario"}, ".", str(fmu_dir))
    assert row["status"] == "failed" and "no_such_scenario" in row["error"]


@pytest.mark.parametrize("text,key", [
    ('base = "T1_arbfnn"\ncolour = 1\n', "colour"),
    ('base = "T1_arbfnn"\n[grid]\n"run.step_size_s" = 0.001\n', "grid.run.step_size_s"),
    ('base = "T1_arbfnn"\n[grid]\n"run.algorithm" = ["jacobi"]\n', "grid.run.algorithm"),
    ('base = "T1_arbfnn"\n[random]\n"plant.pole_mass_kg" = { beta = [1, 2] }\n', "random.plant.pole_mass_kg"),
    ('base = "T1_arbfnn"\nsamples = 0\n', "samples"),
    ('[grid]\n"controller.k_2" = [1.0]\n', "base"),
])
def test_malformed_sweeps_are_refused_naming_the_key(tmp_path, text, key):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_sweep(path)
    assert err.value.key == key


def test_builtin_sweeps_load():
    mc, grid = load_sweep("montecarlo_uncertainty"), load_sweep("stability_map")
    assert len(expand(mc)) >= 200 and len({r["scenario"] for r in expand(mc)}) == 3
    assert len(expand(grid)) == 48


def test_the_stability_map_marks_the_base_scenarios_own_point():
    from hosmc.studies.sweep import _base_point, load_sweep

    sweep = load_sweep("stability_map")
    assert _base_point(sweep, "run.step_size_s", "controller.k_2") == (0.001, 150.0)  # the paper's T1 gains


def test_a_cluster_that_loses_its_last_worker_records_the_runs_left_and_finishes(fmu_dir, tmp_path):
    """Issue 29, H2: with its workers dead, a study waited for ever. Here the only worker of an external
    cluster (no nanny: nothing restarts it) is SIGKILLed during a run that hangs: after the bounded wait the
    runs left are recorded as failed, and the study returns."""
    import threading

    from dask.distributed import Client

    from hosmc.builder.package import build_package
    from hosmc.studies.sweep import expand, run_settings

    build_package("tests.fixtures.failing", "failing_slave", "Failing", tmp_path / "Failing.fmu")
    (tmp_path / "hang.toml").write_text('[system.fmus.dut]\nfmu = "Failing.fmu"\n[system.fmus.dut.parameters]\n'
                                        'fail_at_s = 0.02\nmode = 4\n[run]\nhorizon_s = 0.05\nstep_size_s = 0.001\n'
                                        '[metrics]\noutput = "dut.out"\ncontrol = "dut.out"\n')
    (tmp_path / "study.toml").write_text('base = "hang.toml"\n[grid]\n"dut.gain" = [1.0, 2.0, 3.0]\n')
    with external_cluster("--no-nanny") as address:  # nothing restarts this worker
        client = Client(address, timeout=5)
        (pid,) = client.run(os.getpid).values()
        killer = threading.Timer(8.0, os.kill, (pid, signal.SIGKILL))  # while the first run hangs
        killer.start()
        start = time.monotonic()
        frame = run_settings(expand(load_sweep(tmp_path / "study.toml")), tmp_path, fmu_dir, client=client,
                             progress=False, no_worker_wait_s=5.0)
        assert time.monotonic() - start < 120
        killer.join()
        client.close()
    assert len(frame) == 3 and (frame["status"] == "failed").all()
    assert frame["error"].str.contains("no worker left").sum() == 3


def test_a_study_too_large_to_expand_is_refused_at_once(tmp_path):
    """Issue 29 lows: a sweep of 10^8 samples sat in its expansion, silent."""
    from hosmc.errors import ScenarioError

    path = tmp_path / "huge.toml"
    path.write_text('base = "T1_arbfnn"\nsamples = 100000000\n[random]\n'
                    '"plant.pole_mass_kg" = { uniform = [0.1, 0.4] }\n')
    start = time.monotonic()
    with pytest.raises(ScenarioError) as err:
        load_sweep(path)
    assert err.value.key == "samples" and "1e+08 runs" in err.value.message and time.monotonic() - start < 5


def test_a_study_in_which_every_run_failed_writes_its_runs_and_names_the_most_common_error(fmu_dir, tmp_path,
                                                                                          capsys):
    """Issue 27: it ended with a traceback (KeyError: 'IAE') instead of its summary and the runs' errors."""
    from hosmc.cli import main

    (tmp_path / "short_arbfnn.toml").write_text((SMALL.parent / "short_arbfnn.toml").read_text())
    (tmp_path / "bad.toml").write_text('base = "short_arbfnn.toml"\n[grid]\n"controller.k_2" = [-1.0, -2.0, -1.0]\n')
    code = main(["sweep", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "out"), "--fmu-dir", str(fmu_dir),
                 "--workers", "2", "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 1
    runs = pd.read_csv(tmp_path / "out" / "runs.csv")
    assert len(runs) == 3 and (runs["status"] == "failed").all()
    assert "3 runs, 3 failed, 0 fell: no run finished" in out
    assert "error: every run failed; the most common error, in 2 of 3 runs:" in err
    assert "parameter k_2 = -1.0 is invalid: must be >= 0" in err and "Traceback" not in err
