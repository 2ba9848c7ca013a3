"""File helpers of the run record: making directories, whole writes, and the summary's JSON."""
from __future__ import annotations

import errno
import json
import math
import os
from pathlib import Path
from typing import Any


def make_dirs(path: Path) -> list[Path]:
    """``mkdir -p path``; return the directories it created, outermost first."""
    missing: list[Path] = []
    p = path
    while not p.exists():
        missing.append(p)
        if p.parent == p:
            break
        p = p.parent
    made: list[Path] = []
    for d in reversed(missing):
        try:
            d.mkdir()
        except FileExistsError:
            if not d.is_dir():
                raise
            continue
        except OSError:
            for m in reversed(made):
                try:
                    m.rmdir()
                except OSError:
                    pass
            raise
        made.append(d)
    if not missing and not path.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "not a directory (a file of that name is in the way)")
    return made


def write_all(fd: int, data: bytes, offset: int) -> None:
    """pwrite all of ``data`` at ``offset``, however many calls it takes (a short write is not an error)."""
    view = memoryview(data)
    while view:
        n = os.pwrite(fd, view, offset)
        if n <= 0:
            raise OSError(errno.EIO, f"write of {len(view)} bytes wrote nothing")
        view, offset = view[n:], offset + n


def file_id(st: os.stat_result) -> tuple[int, int]:
    return st.st_dev, st.st_ino


def why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def encode_summary(summary: dict[str, Any]) -> bytes:
    return (json.dumps(finite(summary), indent=2, sort_keys=False, default=str, allow_nan=False) + "\n").encode()


def finite(value: Any) -> Any:
    """Replace NaN and infinities (invalid JSON) by None, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value
