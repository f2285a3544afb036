"""The Dask side of a study: the client (a local cluster of single-threaded worker processes, or an existing
scheduler) and the loop that collects the runs and never waits for ever (a time limit per run, a bounded wait
for workers, the runs that killed their workers recorded with the signal)."""
from __future__ import annotations

import contextlib
import logging
import math
import os
import re
import time

# A local cluster's retry of a run whose *worker* died (killed from outside: a run only ever kills its run process,
# runhost.py); then the run is recorded as failed. An existing scheduler keeps its own setting (default 3).
RETRIES_AFTER_A_WORKER_DIED = 1


def worker_death(settings: dict, err: BaseException, client, label: str) -> dict:
    """The row of a run that killed every worker it ran on, with the signals the nannies saw."""
    signals: set[int] = set()
    for _ in range(20):  # the nanny logs the death a moment after the scheduler learns of it
        try:
            for lines in client.get_worker_logs(nanny=True).values():
                signals.update(int(m) for _, text in lines for m in re.findall(r"killed by signal (\d+)", text))
        except Exception:  # best effort: the logs may be gone with the workers
            break
        if signals:
            break
        time.sleep(0.1)
    cause = f" (signal {', '.join(str(s) for s in sorted(signals))})" if signals else ""
    return failed_row(settings, label, f"worker died{cause}: every worker process that took this run died "
                       f"under it (killed from outside, or out of memory); {type(err).__name__}: {err}")


@contextlib.contextmanager
def dask_client(workers: int = 2, scheduler: str | None = None):
    """A Dask client: of an existing scheduler, or of a local cluster of `workers` single-threaded processes
    (closed on exit, with the shipments it sent). A local cluster also queues nothing on its workers (saturation 1.0)
    and retries a run whose worker died once; the study keeps its own rules on any cluster (settle, runhost.py)."""
    import dask
    from dask.distributed import Client, LocalCluster

    with dask.config.set({"distributed.scheduler.allowed-failures": RETRIES_AFTER_A_WORKER_DIED,
                          "distributed.scheduler.worker-saturation": 1.0}):
        cluster = None
        if scheduler:
            client = Client(scheduler)
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR)
            client = Client(cluster)
            client.hosmc_workers = workers  # what settle asks the cluster for if it loses every worker
        try:
            yield client
        finally:
            from hosmc.studies.shipment import unship

            unship(client)
            client.close()
            if cluster is not None:
                cluster.close()


def _threads(client) -> int:
    """The worker threads the cluster has now (at least 1: a cluster still starting takes one run)."""
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # the scheduler is gone: the loop below finds out
        return 1


def settle(jobs: list, submit, client, label_of, run_timeout_s: float, no_worker_wait_s: float):
    """(settings, row) of every job as it finishes, `submit(settings)` giving its future; `label_of(settings)`:
    what a run without a row of its own is summarised under.

    The rules hold on any scheduler, whatever its configuration: no more runs are submitted than the cluster
    has worker threads (one run per thread, none queued behind another on a worker); every run keeps its own
    time limit and retry in its worker's run process (runhost.py), and this loop is the backstop: a run still
    processing run_timeout_s after a worker took it is cancelled with that worker's process and recorded as
    timed out; when the cluster has had no worker for no_worker_wait_s (a local one is asked for new ones
    first), the runs left are recorded as failed. A run whose worker died (killed from outside) is run again by
    the scheduler; one that killed every worker it ran on is recorded with the signals the nannies saw."""
    from distributed import KilledWorker, wait

    queue, left, started, without = list(jobs), {}, {}, None
    queue.reverse()  # popped from the end: submitted in the order given
    while queue or left:
        room = _threads(client) - len(left)
        while queue and room > 0:
            settings = queue.pop()
            left[submit(settings)] = settings
            room -= 1
        try:
            done = wait(list(left), timeout=1.0, return_when="FIRST_COMPLETED").done
        except TimeoutError:
            done = set()
        for future in done:
            settings = left.pop(future)
            try:
                yield settings, future.result()
            except KilledWorker as err:
                yield settings, worker_death(settings, err, client, label_of(settings))
            except Exception as err:  # cancelled, or lost with the cluster
                yield settings, failed_row(settings, label_of(settings), f"{type(err).__name__}: {err}")
        now = time.monotonic()
        try:
            processing = client.processing()
        except Exception:  # the scheduler is gone: nothing more will finish
            processing = {}
        by_key = {f.key: f for f in left}
        for worker, keys in processing.items():
            for key in keys:
                started.setdefault(key, now)
                if key in by_key and now - started[key] > run_timeout_s:
                    future = by_key.pop(key)
                    future.cancel()
                    with contextlib.suppress(Exception):  # a hang ends only with its process
                        client.run(_exit_process, workers=[worker], wait=False)
                    settings = left.pop(future)
                    yield settings, failed_row(settings, label_of(settings), f"timed out: still running after "
                                                f"{run_timeout_s:g} s (--run-timeout); its worker process was killed",
                                                status="timeout")
        if processing or not (left or queue):
            without = None
            continue
        without = without or now
        if now - without > 5.0 and getattr(client, "hosmc_workers", None):  # our local cluster: new workers
            with contextlib.suppress(Exception):
                client.cluster.scale(0)
                client.cluster.scale(client.hosmc_workers)
            client.hosmc_workers = None  # once
        if now - without > no_worker_wait_s:
            for future in list(left):
                future.cancel()
            for settings in [*left.values(), *reversed(queue)]:
                yield settings, failed_row(settings, label_of(settings), f"no worker left: the cluster had no "
                                           f"worker for {no_worker_wait_s:g} s, so this run never ran")
            left.clear()
            queue.clear()


async def _exit_process() -> None:
    """Run on a worker whose run hangs: the process ends at once (its nanny starts a new one)."""
    os._exit(1)


def failed_row(settings: dict, label: str, error: str, status: str = "failed") -> dict:
    """The row of a run that left no result of its own."""
    return dict(settings, label=label, fell=False, status=status, stopped_at_s=math.nan,
                wall_time_s=math.nan, error=error)
