"""Atomic file writes shared by the package, the solvers and the benchmarks.

A file is written to a temporary name in its own folder, flushed to disk and moved into
place with ``os.replace``, so a reader never sees a half-written file and an interrupted
writer leaves the previous version intact.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["atomic_write", "jsonable", "write_json_atomic"]


def atomic_write(path: str | os.PathLike, write: Callable[[Any], None], *, binary: bool = False,
                 suffix: str = ".tmp") -> Path:
    """Create ``path`` by ``write(fh)`` on an open temporary file, then ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=suffix)
    try:
        with os.fdopen(fd, "wb" if binary else "w") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def jsonable(x):
    """``json.dump`` default for numpy scalars and arrays and dataclasses."""
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if dataclasses.is_dataclass(x):
        return dataclasses.asdict(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_json_atomic(path: str | os.PathLike, data: Any, *, indent: int = 2, sort_keys: bool = False) -> Path:
    """Write ``data`` as JSON to ``path`` atomically (numpy values and dataclasses allowed)."""
    def write(fh):
        json.dump(data, fh, indent=indent, sort_keys=sort_keys, default=jsonable)
        fh.write("\n")

    return atomic_write(path, write)
