"""Studies on a cluster that shares no filesystem with the client (issue 27): a scheduler and two workers on
loopback, the workers in a mount namespace of their own in which the client's folders (the pytest temporary
root: the study's files, the user's own FMU, its csv signal, the FMU cache) are hidden under an empty tmpfs.
The scheduler runs with Dask's default configuration: what the study needs of it, it enforces itself."""
from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from hosmc.builder.package import build_package
from hosmc.studies.sweep import load_sweep, run_sweep
from tests.conftest import ROOT, kill_after_journal_lines
from tests.test_sweep import free_port

pytestmark = pytest.mark.integration

VARYING = ["wall_time_s"]  # the only column a run on another machine may change


def _unshare_prefix() -> list[str] | None:
    """How this machine starts a process in a new mount namespace: as root, or in a user namespace."""
    if shutil.which("unshare") is None:
        return None
    for prefix in (["unshare", "--mount", "--propagation", "private"],
                   ["unshare", "--map-root-user", "--mount", "--propagation", "private"]):
        probe = subprocess.run([*prefix, "sh", "-c", "mount -t tmpfs none /mnt 2>/dev/null || "
                                "mount -t tmpfs none /tmp"], capture_output=True)
        if probe.returncode == 0:
            return prefix
    return None


UNSHARE = _unshare_prefix()
needs_namespaces = pytest.mark.skipif(UNSHARE is None, reason="this machine cannot start a process in a mount "
                                      "namespace of its own (neither root nor unprivileged user namespaces)")


def _clean_env() -> dict:
    """The environment of the cluster's processes: no Dask configuration of the client's, no FMU folder."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("DASK_", "HOSMC_"))}
    env["HOSMC_FMU_DIR"] = "/nonexistent/hosmc-fmus"  # a worker that tried to build or read FMUs would fail
    return env


@contextlib.contextmanager
def isolated_cluster(hidden: list[Path], workers: int = 2):
    """A `dask scheduler` and `workers` nanny-supervised `dask worker`s, each worker in its own mount namespace
    with every folder of `hidden` covered by an empty tmpfs; yields (address, the worker processes)."""
    from dask.distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = _clean_env()
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--no-dashboard"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, env=env, cwd="/")]
    mounts = " && ".join(f"mount -t tmpfs none '{folder}'" for folder in hidden)
    for _ in range(workers):
        procs.append(subprocess.Popen(
            [*UNSHARE, "sh", "-c", f"{mounts} && exec '{sys.executable}' -m distributed.cli.dask_worker {address} "
             "--nthreads 1 --nworkers 1 --no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env=env, cwd="/", start_new_session=True))
    try:
        with Client(address, timeout=30) as client:
            client.wait_for_workers(workers, timeout=120)
        yield address, procs[1:]
    finally:
        for proc in reversed(procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL) if proc in procs[1:] else proc.kill()
            proc.wait(timeout=30)


@pytest.fixture(scope="module")
def study(tmp_path_factory, fmu_dir) -> Path:
    """A user's study: their own plant FMU (a copy of the built-in one under another name), a csv signal for
    the disturbance, a scenario next to them, and a sweep of it."""
    folder = tmp_path_factory.mktemp("own_study")
    shutil.copy(fmu_dir / "CartPole.fmu", folder / "my_pendulum.fmu")
    (folder / "gust.csv").write_text("time,tau\n0,0\n0.3,0\n0.31,3.5\n0.6,3.5\n0.61,-1.0\n2,-1.0\n")
    text = (ROOT / "harness" / "config" / "scenarios" / "T1_arbfnn.toml").read_text()
    text = text.replace('fmu = "CartPole"', 'fmu = "my_pendulum.fmu"').replace("horizon_s = 10.0", "horizon_s = 1.0")
    text = text.replace('kind = "step"\ntime_s = 2.5\namplitude = 5.274193548  # N m: D = 50 rad/s^2',
                        'kind = "csv"\nfile = "gust.csv"\ncolumn = "tau"')
    assert 'file = "gust.csv"' in text and "my_pendulum.fmu" in text
    (folder / "mine.toml").write_text(text)
    (folder / "study.toml").write_text('base = "mine.toml"\nseed = 3\nsamples = 2\n[grid]\n"controller.k_2" = '
                                       '[120.0, 180.0]\n[random]\n"plant.pole_mass_kg" = { uniform = [0.15, 0.3] }\n')
    return folder


@pytest.fixture(scope="module")
def cluster(study, fmu_dir):
    """The isolated cluster, with the proof that its workers see none of the client's folders."""
    from dask.distributed import Client

    hidden = [Path(str(study)).parents[1]]  # the pytest temporary root: the study and the FMU cache in it
    assert fmu_dir.is_relative_to(hidden[0])
    with isolated_cluster(hidden) as (address, workers):
        with Client(address, timeout=30) as client:
            seen = client.run(os.path.exists, str(study / "my_pendulum.fmu"))
            assert len(seen) == 2 and not any(seen.values()), seen  # the workers cannot read the user's files
            assert all(client.run(os.path.exists, "/").values())
        yield address, workers


@needs_namespaces
def test_a_sweep_of_a_users_own_fmu_and_csv_signal_matches_a_local_run(study, cluster, fmu_dir):
    address, _ = cluster
    local = run_sweep(load_sweep(study / "study.toml"), fmu_dir, workers=2, progress=False)
    remote = run_sweep(load_sweep(study / "study.toml"), fmu_dir, scheduler=address, progress=False)
    assert (local["status"] == "ok").all(), local["error"].tolist()
    assert len(local) == 4 and local["IAE"].nunique() == 4  # four different runs, each of them scored
    pd.testing.assert_frame_equal(local.drop(columns=VARYING), remote.drop(columns=VARYING))


@needs_namespaces
def test_a_tuning_of_16_trials_on_the_cluster_gives_the_local_trials(study, cluster, fmu_dir, tmp_path):
    from hosmc.studies.tune import tune

    address, _ = cluster
    common = dict(trials=16, budget_tv=5000.0, seed=4, batch=4, plots=False)
    local = tune(study / "mine.toml", tmp_path / "local", fmu_dir, workers=2, **common)
    remote = tune(study / "mine.toml", tmp_path / "remote", fmu_dir, scheduler=address, **common)
    assert len(local) == 16 and (local["status"] == "ok").sum() >= 8
    pd.testing.assert_frame_equal(local.drop(columns=VARYING), remote.drop(columns=VARYING))
    columns = lambda path: pd.read_csv(path).drop(columns=VARYING)  # noqa: E731
    pd.testing.assert_frame_equal(columns(tmp_path / "local" / "trials.csv"),
                                  columns(tmp_path / "remote" / "trials.csv"))


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _children(parents: set[int]) -> list[int]:
    """The processes whose parent is one of `parents` (Linux /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if parent in parents:
                found.append(int(entry.name))
    return found


@needs_namespaces
def test_a_worker_killed_mid_study_loses_no_run_and_a_crash_is_retried_once(cluster, fmu_dir, tmp_path):
    """With the scheduler's default configuration (allowed-failures 3, saturation 1.1): a worker SIGKILLed
    while it runs loses nothing (its nanny starts a new one, which gets the shipped files); a run that
    segfaults is tried twice in all, then recorded, and the runs beside it are untouched."""
    from dask.distributed import Client

    address, _ = cluster
    build_package("tests.fixtures.crashing", "crashing_slave", "Crashing", tmp_path / "Crashing.fmu")
    (tmp_path / "crash.toml").write_text('[system.fmus.dut]\nfmu = "Crashing.fmu"\n[run]\nhorizon_s = 2.0\n'
                                         'step_size_s = 0.001\n[metrics]\noutput = "dut.out"\ncontrol = "dut.out"\n')
    crashes = [0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    (tmp_path / "study.toml").write_text(f'base = "crash.toml"\n[grid]\n"dut.crash" = {crashes}\n')
    killed: list[int] = []
    _, nannies = cluster

    def kill_a_busy_worker() -> None:
        """SIGKILL a worker process while it runs a run: the parent of a run process under our nannies (found
        in /proc: a Dask client in this thread would share the test's event loop)."""
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not killed:
            for worker in _children({n.pid for n in nannies}):
                if any(b"hosmc.studies.runhost" in _cmdline(c) for c in _children({worker})):
                    os.kill(worker, signal.SIGKILL)
                    killed.append(worker)
                    return
            time.sleep(0.1)

    killer = threading.Timer(1.0, kill_a_busy_worker)
    killer.start()
    frame = run_sweep(load_sweep(tmp_path / "study.toml"), fmu_dir, scheduler=address, progress=False)
    killer.join()
    assert killed, "no worker was busy to be killed"
    assert list(frame["run"]) == list(range(len(crashes)))
    assert list(frame["status"]) == ["failed" if c else "ok" for c in crashes], frame["error"].tolist()
    assert frame["error"][1].startswith("run process died (signal 11 (SIGSEGV), signal 11 (SIGSEGV)): the run "
                                        "killed its process 2 times")
    with Client(address, timeout=30) as client:
        client.wait_for_workers(2, timeout=60)  # the killed worker's nanny started another


@needs_namespaces
def test_resume_against_the_cluster_runs_only_the_missing_runs(study, cluster, fmu_dir, tmp_path):
    """`hosmc sweep --scheduler` killed midway (the client, not the cluster), then resumed against the same
    cluster: every run once, and the same table as a local run."""
    address, _ = cluster
    out = tmp_path / "study"
    command = [sys.executable, "-m", "hosmc", "sweep", str(study / "study.toml"), "--fmu-dir", str(fmu_dir),
               "--scheduler", address, "--no-progress"]
    proc = subprocess.Popen([*command, "--out", str(out)], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal = out / "runs.jsonl"
    recorded = kill_after_journal_lines(proc, journal, 1)
    assert 1 <= len(recorded) < 4 and not (out / "runs.csv").exists()
    done = subprocess.run([*command, "--resume", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"resuming: {len(recorded)} of 4 runs recorded" in done.stderr
    assert len(journal.read_text().splitlines()) == 4  # the recorded runs were not run again
    local = tmp_path / "local.csv"  # written as the command writes runs.csv, to compare file with file
    run_sweep(load_sweep(study / "study.toml"), fmu_dir, workers=2, progress=False).to_csv(local, index=False)
    pd.testing.assert_frame_equal(pd.read_csv(local).drop(columns=VARYING),
                                  pd.read_csv(out / "runs.csv").drop(columns=VARYING))
