"""Each run of a study in a process of its worker's own: the retry and time-limit rules kept by the study,
whatever the scheduler's configuration.

A Dask worker hands every run to a child process (one per worker thread, kept across runs, so that FMU
instances are reused). A run that kills that process (a native crash in an FMU, an out-of-memory kill) is
tried once more in a fresh one, then recorded as failed with the signal; a run that outlives the time limit
is killed with its process and recorded as timed out. The worker itself never dies of a run, so a crash
never takes the runs queued behind it, and a scheduler's `allowed-failures` (which an existing scheduler
reads from its own configuration, not the client's) is never reached: the rule holds on any cluster.

The protocol on the child's stdin and stdout: length-prefixed pickles, a (function, scenario path, paths,
args) request and a ("ok", value) or ("error", text) reply. The child writes nothing else to that stdout:
its file descriptor 1 is its stderr, so an FMU that prints cannot corrupt the replies.
"""
from __future__ import annotations

import contextlib
import importlib
import os
import pickle
import selectors
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

ATTEMPTS = 2  # a run that killed its process is tried once more, then recorded as failed
_HEADER = struct.Struct("!Q")


class RunDied(RuntimeError):
    """The run process died on every attempt: `signals` holds how each one ended."""

    def __init__(self, endings: list[str]):
        super().__init__(", ".join(endings))
        self.endings = endings


class RunTimedOut(RuntimeError):
    pass


def ending(returncode: int | None) -> str:
    """How a process ended, in words: 'signal 11 (SIGSEGV)', 'exit status 1'."""
    if returncode is None:
        return "still running"
    if returncode < 0:
        with contextlib.suppress(ValueError):
            return f"signal {-returncode} ({signal.Signals(-returncode).name})"
        return f"signal {-returncode}"
    return f"exit status {returncode}"


def _write(stream, value) -> None:
    data = pickle.dumps(value, protocol=5)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def _read_exactly(fd: int, size: int, deadline: float | None) -> bytes | None:
    """`size` bytes from fd, or None at end of file; RunTimedOut at the deadline."""
    chunks, left = [], size
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        while left:
            wait = None if deadline is None else deadline - time.monotonic()
            if wait is not None and wait <= 0 or not sel.select(wait):
                raise RunTimedOut()
            chunk = os.read(fd, min(left, 1 << 20))
            if not chunk:
                return None
            chunks.append(chunk)
            left -= len(chunk)
    return b"".join(chunks)


class RunProcess:
    """The child process of one worker thread (started on first use, again after it died)."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None

    def _start(self) -> subprocess.Popen:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        return subprocess.Popen([sys.executable, "-m", "hosmc.studies.runhost"], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, env=env, start_new_session=True)

    def stop(self) -> None:
        proc, self.proc = self.proc, None
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()

    def call(self, request: tuple, timeout_s: float | None):
        """The reply to one request; RunDied after ATTEMPTS deaths, RunTimedOut (the process killed)."""
        endings = []
        while len(endings) < ATTEMPTS:
            if self.proc is None or self.proc.poll() is not None:
                self.proc = self._start()
            deadline = None if timeout_s is None else time.monotonic() + timeout_s
            try:
                _write(self.proc.stdin, request)
                header = _read_exactly(self.proc.stdout.fileno(), _HEADER.size, deadline)
                reply = None if header is None else \
                    _read_exactly(self.proc.stdout.fileno(), _HEADER.unpack(header)[0], deadline)
            except RunTimedOut:
                self.stop()
                raise
            except (BrokenPipeError, OSError):
                reply = None
            if reply is not None:
                status, value = pickle.loads(reply)
                if status == "error":
                    raise RuntimeError(value)
                return value
            self.proc.wait()
            endings.append(ending(self.proc.returncode))
            self.proc = None
        raise RunDied(endings)


_THREADS = threading.local()


def run_in_child(function: str, scenario_path: Path, paths: dict[str, Path], args: tuple,
                 timeout_s: float | None):
    """function(scenario, paths, *args) in this thread's run process (see the module docstring)."""
    host = getattr(_THREADS, "host", None)
    if host is None:
        host = _THREADS.host = RunProcess()
    return host.call((function, str(scenario_path), {k: str(v) for k, v in paths.items()}, args), timeout_s)


def call_shipped(task, timeout_s: float | None) -> tuple[str, object]:
    """A shipment.Task in this thread's run process, as ("ok", value), ("died", [how each attempt ended]),
    ("timeout", None) or ("error", text): plain values, which travel back from a worker unchanged."""
    from hosmc.studies.shipment import local_path

    try:
        paths = {name: local_path(digest) for name, digest in task.fmus}
        return "ok", run_in_child(task.function, local_path(task.scenario), paths, task.args, timeout_s)
    except RunDied as err:
        return "died", err.endings
    except RunTimedOut:
        return "timeout", None
    except Exception as err:  # the function's own failure, or a file not shipped here
        return "error", str(err) if isinstance(err, RuntimeError) and type(err) is RuntimeError else \
            f"{type(err).__name__}: {err}"


def _die_with_parent() -> None:
    """Linux: end this process when the worker that started it ends (a hung run outlives no worker)."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def serve() -> None:
    """The child's loop: a request in, a reply out, until the worker closes the pipe."""
    _die_with_parent()
    replies = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # what an FMU prints goes to stderr, never into the replies
    sys.stdout = sys.stderr
    requests = sys.stdin.buffer
    scenarios: dict[str, object] = {}
    while True:
        header = requests.read(_HEADER.size)
        if len(header) < _HEADER.size:
            return
        function, scenario_path, paths, args = pickle.loads(requests.read(_HEADER.unpack(header)[0]))
        try:
            if scenario_path not in scenarios:
                scenarios[scenario_path] = pickle.loads(Path(scenario_path).read_bytes())
            module, _, name = function.partition(":")
            value = getattr(importlib.import_module(module), name)(
                scenarios[scenario_path], {k: Path(v) for k, v in paths.items()}, *args)
            reply = ("ok", value)
        except Exception as err:  # the function's own failure: the worker records it, the process goes on
            reply = ("error", f"{type(err).__name__}: {err}")
        _write(replies, reply)


if __name__ == "__main__":
    serve()
