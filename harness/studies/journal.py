"""The journal of a study: the rows of finished runs, one strict-JSON line each, so that a killed study keeps
them and `--resume` runs only the others."""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

from hosmc.errors import ScenarioError
from hosmc.results import strict


class Journal:
    """The rows of finished runs, one strict-JSON line each, appended and synced as they complete.

    Never truncated silently: a new study refuses a folder whose journal holds runs unless `overwrite`; a
    resumed one needs its journal. Read strictly: the last line cut by a kill (no newline, not JSON) is dropped
    and said; any other line that is not a strict JSON row with a run number is refused, naming its line."""

    def __init__(self, path: Path, resume: bool, overwrite: bool = False):
        self.path = Path(path)
        self.done: dict[int, dict] = {}
        if resume:
            if not self.path.is_file():
                raise ScenarioError(str(self.path), "(journal)", "does not exist: there is no study to resume in "
                                    f"{self.path.parent} (start one with --out)")
            self._read()
            return
        if not overwrite and self.path.is_file() and self.path.stat().st_size > 0:
            raise ScenarioError(str(self.path), "(journal)", "holds the runs of an earlier study: continue it with "
                                f"--resume {self.path.parent}, or start again with --overwrite (it is then emptied)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text("")

    def _read(self) -> None:
        def refuse(token: str):
            raise ValueError(f"{token} is not a strict JSON number")

        text = self.path.read_text(encoding="utf-8")
        lines = text.split("\n")
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                row = json.loads(line, parse_constant=refuse)
                if not isinstance(row, dict) or isinstance(row.get("run"), bool) or not isinstance(row.get("run"), int):
                    raise ValueError("not a row with an integer `run`")
            except ValueError as err:
                if number == len(lines) and not text.endswith("\n"):  # cut by a kill as it was written: run again
                    sys.stderr.write(f"{self.path}: line {number} was cut short (the study was killed while "
                                     "writing it): that run is run again\n")
                    with open(self.path, "r+", encoding="utf-8") as fh:  # appended rows start on a line of their own
                        fh.truncate(len(text.encode("utf-8")) - len(line.encode("utf-8")))
                    continue
                raise ScenarioError(str(self.path), f"line {number}", f"is not a journal row ({err}): the journal was "
                                    "edited or damaged; repair or remove that line, or start again with --overwrite"
                                    ) from None
            self.done[row["run"]] = {k: (math.nan if v is None else v) for k, v in row.items()}

    def check(self, runs: list[dict]) -> None:
        """A resumed study must be the same study: every recorded run's settings as expanded now."""
        for settings in runs:
            row = self.done.get(settings["run"])
            if row is not None and any(_differs(row.get(k), v) for k, v in settings.items()):
                raise ScenarioError(str(self.path), f"run {settings['run']}", "was recorded with other settings: "
                                    "the study changed since it was started; use a new --out")

    def add(self, row: dict) -> None:
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(strict(row), allow_nan=False) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        self.done[int(row["run"])] = row


def _differs(recorded, value) -> bool:
    if isinstance(value, float) and isinstance(recorded, (int, float)):
        return not (recorded == value or (math.isnan(recorded) and math.isnan(value)))
    return recorded != value
