"""What a study sends to its cluster, so that no run names a path of the client's machine.

A cluster's workers may share no filesystem with the client: they have neither its FMU cache, nor the user's
plant FMU, nor the csv signals beside a scenario. So the client reads everything once (the FMUs, built where
they are built-in; every base scenario, loaded and checked, csv signals and all) and ships the bytes to the
cluster once per study, each file under the SHA-256 of its content. They travel as a Dask worker plugin:
the scheduler keeps it and gives it to every worker that joins later, a replacement for a dead one
included, and each worker unpacks it into a temporary folder of its own. A task then carries only the
digests (`Task`); `local_path` finds the worker's copy.
"""
from __future__ import annotations

import hashlib
import os
import pickle
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from distributed.diagnostics.plugin import WorkerPlugin

_LOCAL: dict[str, Path] = {}  # in a worker process: digest -> its unpacked copy
_PREFIX = "hosmc-shipment-"


def digest_of(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class Task:
    """One run as a worker receives it: what to call and the digests of its scenario and FMUs."""

    function: str  # "module:name", called as function(scenario, paths, *args) in the run process
    scenario: str  # digest of the pickled Scenario
    fmus: tuple  # (instance, digest) pairs
    args: tuple = ()


class Shipment:
    """The files of a study, by digest (built on the client)."""

    def __init__(self) -> None:
        self.files: dict[str, bytes] = {}
        self.names: dict[str, str] = {}  # digest -> the file name it is unpacked under (messages name the file)
        self._by_path: dict[str, str] = {}

    def add(self, data: bytes, name: str = "scenario.pickle") -> str:
        digest = digest_of(data)
        self.files.setdefault(digest, data)
        self.names.setdefault(digest, name)
        return digest

    def add_file(self, path: Path) -> str:
        """A file's digest, read once per study however many runs use it."""
        key = str(Path(path).resolve())
        if key not in self._by_path:
            self._by_path[key] = self.add(Path(path).read_bytes(), Path(path).name)
        return self._by_path[key]

    def task(self, function: str, scenario, paths: dict[str, Path], *args) -> Task:
        """The Task of a run of `scenario` (a Scenario, or the digest of one already added) on these FMUs."""
        key = scenario if isinstance(scenario, str) else self.add(pickle.dumps(scenario, protocol=5))
        return Task(function, key, tuple((name, self.add_file(p)) for name, p in paths.items()), args)

    @property
    def size(self) -> int:
        return sum(len(v) for v in self.files.values())


class _Unpack(WorkerPlugin):
    """Unpacks a shipment into the worker's own temporary folder at setup, removes it at teardown."""

    idempotent = True  # registered again under the same name (the same content): nothing to do

    def __init__(self, files: dict[str, bytes], names: dict[str, str]):
        self.files, self.names = files, names
        self.folder: str | None = None

    def setup(self, worker=None) -> None:
        self.folder = tempfile.mkdtemp(prefix="hosmc_shipped_")
        for digest, data in self.files.items():
            path = Path(self.folder) / digest[:16] / self.names[digest]
            path.parent.mkdir()
            path.write_bytes(data)
            _LOCAL[digest] = path

    def teardown(self, worker=None) -> None:
        for digest in self.files:
            _LOCAL.pop(digest, None)
        if self.folder:
            shutil.rmtree(self.folder, ignore_errors=True)


def ship(client, shipment: Shipment) -> str:
    """Send what the cluster does not hold yet (one plugin per content; a study that ships the same files
    again sends nothing). The plugins go when the client closes (cluster.dask_client)."""
    name = _PREFIX + digest_of("".join(sorted(shipment.files)).encode())
    shipped = client.__dict__.setdefault("hosmc_shipped", set())
    if name not in shipped:
        client.register_plugin(_Unpack(dict(shipment.files), dict(shipment.names)), name=name)
        shipped.add(name)
    return name


def unship(client) -> None:
    """Remove every shipment this client sent (best effort: the scheduler may be gone)."""
    for name in client.__dict__.get("hosmc_shipped", ()):
        try:
            client.unregister_worker_plugin(name)
        except Exception:  # the scheduler or its workers are gone: nothing left to remove
            pass
    client.__dict__["hosmc_shipped"] = set()


def local_path(digest: str) -> Path:
    """The worker's copy of a shipped file (KeyError: not shipped to this worker)."""
    path = _LOCAL.get(digest)
    if path is None or not path.exists():
        raise KeyError(f"file {digest[:12]} was not shipped to this worker (pid {os.getpid()})")
    return path
