"""Progress on the terminal for the long commands: a tqdm bar with an ETA, or nothing.

Every long command takes `--progress/--no-progress`; the default is to show it when stderr is a terminal.
"""
from __future__ import annotations

import sys
from collections.abc import Iterable


def bar(total: int, description: str, enabled: bool, unit: str = "run"):
    """A progress bar (tqdm) counting `total` items, or a silent stand-in with the same methods."""
    if not enabled:
        return _Silent()
    from tqdm import tqdm

    return tqdm(total=total, desc=description, unit=unit, file=sys.stderr, dynamic_ncols=True, leave=True)


def say(text: str, enabled: bool = True) -> None:
    """One line of what is happening (a build, a stage), on stderr."""
    if enabled:
        print(text, file=sys.stderr, flush=True)


def default_enabled() -> bool:
    return sys.stderr.isatty()


class _Silent:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> bool:
        return False


def tracked(items: Iterable, total: int, description: str, enabled: bool, unit: str = "run"):
    """Iterate `items` with a bar."""
    with bar(total, description, enabled, unit) as progress:
        for item in items:
            yield item
            progress.update()
