"""A study on an external Dask cluster against the local one: runs per minute with 1 and 2 workers, and what
shipping the study's files costs (bytes, and the time to pack and register them on the cluster).

    python -m benchmarks.bench_cluster [--samples 4]

The external cluster is `dask scheduler` plus `dask worker` processes on loopback (what a deployment on
several hosts runs); the local one is hosmc's own LocalCluster. Both run the same Monte Carlo sweep (T1,
three laws, 10 s at 1 ms), every run's files shipped to the workers (studies/shipment.py).
"""
from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import time
from pathlib import Path

from hosmc.studies.sweep import expand, pack, run_sweep

from .bench_sweep import monte_carlo_study
from .common import table


@contextlib.contextmanager
def external_cluster(workers: int):
    from dask.distributed import Client

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--no-dashboard"], **quiet)]
    procs += [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                "--no-dashboard"], **quiet) for _ in range(workers)]
    try:
        with Client(address, timeout=30) as client:
            client.wait_for_workers(workers, timeout=120)
        yield address
    finally:
        for proc in reversed(procs):
            proc.kill()
            proc.wait()


def shipping_cost(sweep, fmu_dir: Path, address: str) -> tuple[int, int, float, float]:
    """(files, bytes, seconds to pack, seconds to register on the cluster) for one study."""
    from dask.distributed import Client

    from hosmc.studies.shipment import Shipment, ship, unship

    runs = expand(sweep)
    start = time.perf_counter()
    shipment = Shipment()
    pack(runs, Path(sweep.path).resolve().parent, fmu_dir, shipment)
    packed = time.perf_counter() - start
    with Client(address, timeout=30) as client:
        start = time.perf_counter()
        ship(client, shipment)
        shipped = time.perf_counter() - start
        unship(client)
    return len(shipment.files), shipment.size, packed, shipped


def main() -> None:
    fmu_dir, sweep = monte_carlo_study(__doc__, 4)
    rows, reference, cost = [], None, None
    for workers in (1, 2):
        for where in ("local", "external"):
            with contextlib.ExitStack() as stack:
                address = stack.enter_context(external_cluster(workers)) if where == "external" else None
                if address and cost is None:
                    cost = shipping_cost(sweep, fmu_dir, address)
                start = time.perf_counter()
                frame = run_sweep(sweep, fmu_dir, workers=workers, scheduler=address, progress=False)
                wall = time.perf_counter() - start
            same = frame.drop(columns="wall_time_s")
            identical = reference is None or same.equals(reference)
            reference = same if reference is None else reference
            rows.append([where, workers, len(frame), wall, 60 * len(frame) / wall, identical])
    print(f"Monte Carlo sweep, {len(reference)} runs of 10 s at 1 ms (the client's cluster start-up included for "
          "local; an external cluster is started before the clock)")
    print(table(["cluster", "workers", "runs", "wall s", "runs/min", "same results"], rows))
    files, size, packed, shipped = cost
    print(f"\nshipping one study: {files} files, {size / 1e6:.3g} MB; packed in {packed:.3g} s (FMUs already "
          f"built), registered on a 1-worker cluster in {shipped:.3g} s")


if __name__ == "__main__":
    main()
