"""The harness's errors: they subclass built-in types and carry the fields a user needs to act."""
from __future__ import annotations


class ScenarioError(ValueError):
    """A scenario file that cannot be run: names the file and the offending key."""

    def __init__(self, file: str, key: str, message: str):
        super().__init__(f"{file}: {key}: {message}")
        self.file, self.key, self.message = file, key, message


class SimulationError(RuntimeError):
    """An FMU call that failed: which instance, which FMI function, what status, at what simulation time."""

    def __init__(self, instance: str, function: str, status: str, time_s: float, detail: str = ""):
        text = f"{instance}: {function} returned {status} at t = {time_s:.6g} s"
        super().__init__(text + (f": {detail}" if detail else ""))
        self.instance, self.function, self.status, self.time_s, self.detail = instance, function, status, time_s, detail


class DeadlineOverruns(SimulationError):
    """A real-time run that missed more deadlines than it was allowed (`--max-overruns`)."""

    def __init__(self, overruns: int, limit: int, time_s: float):
        RuntimeError.__init__(self, f"{overruns} deadline overruns by t = {time_s:.6g} s, more than the "
                                    f"{limit} allowed (--max-overruns)")
        self.instance, self.function, self.status, self.time_s = "(real time)", "deadline", "overrun", time_s
        self.detail, self.overruns, self.limit = "", overruns, limit


class BuildError(RuntimeError):
    """An FMU could not be built (no C compiler, no Python headers, a slave that does not load)."""
