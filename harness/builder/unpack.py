"""Extract an FMU archive only inside its own folder (no absolute paths, '..' or links) and only when its
size is sane (a bounded total, no member compressed more than a zip bomb would be). Checked before writing."""
from __future__ import annotations

import stat
import zipfile
from pathlib import Path

MAX_TOTAL_BYTES = 1 << 30  # 1 GiB unpacked: far above any FMU of this field, far below a disk
MAX_RATIO = 200  # members over 1 MiB compressed more than this are a zip bomb, not an FMU
_RATIO_FROM_BYTES = 1 << 20


class UnsafeArchiveError(ValueError):
    """An FMU archive member that would land outside the extraction folder, or an archive too large."""


def safe_extract(archive: Path, target: Path) -> Path:
    """Extract `archive` into `target`, refusing any member that escapes it (checked before writing)."""
    target = Path(target).resolve()
    with zipfile.ZipFile(archive) as zf:
        total = 0
        for info in zf.infolist():
            name = info.filename
            total += info.file_size
            if total > MAX_TOTAL_BYTES:
                raise UnsafeArchiveError(f"{archive}: unpacks to more than {MAX_TOTAL_BYTES >> 20} MiB: refused")
            if info.file_size > _RATIO_FROM_BYTES and info.file_size > MAX_RATIO * max(info.compress_size, 1):
                raise UnsafeArchiveError(f"{archive}: member {name!r} unpacks {info.file_size} bytes from "
                                         f"{info.compress_size} (more than {MAX_RATIO}x): refused as a zip bomb")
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
