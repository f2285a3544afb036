"""Extract an FMU archive only inside its own folder: no absolute paths, no '..', no links."""
from __future__ import annotations

import stat
import zipfile
from pathlib import Path


class UnsafeArchiveError(ValueError):
    """An FMU archive member that would land outside the extraction folder."""


def safe_extract(archive: Path, target: Path) -> Path:
    """Extract `archive` into `target`, refusing any member that escapes it (checked before writing)."""
    target = Path(target).resolve()
    with zipfile.ZipFile(archive) as zf:
        for info in zf.infolist():
            name = info.filename
            mode = info.external_attr >> 16
            if stat.S_ISLNK(mode):
                raise UnsafeArchiveError(f"{archive}: member {name!r} is a symbolic link")
            if "\\" in name or name.startswith("/") or ":" in name.split("/")[0]:
                raise UnsafeArchiveError(f"{archive}: member {name!r} has an absolute or drive path")
            dest = (target / name).resolve()
            if dest != target and target not in dest.parents:
                raise UnsafeArchiveError(f"{archive}: member {name!r} would be written outside {target}")
        zf.extractall(target)
    return target
