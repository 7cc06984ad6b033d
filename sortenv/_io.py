"""Atomic writes and validating reads shared by the package, the solvers and the benchmarks.

A file is written to a temporary name in its own folder, flushed to disk and moved into
place with ``os.replace``, so a reader never sees a half-written file and an interrupted
writer leaves the previous version intact.

Every saved artifact is read back through :func:`read_json` or :func:`read_npz`: a missing,
empty, truncated or corrupted file, a wrong format tag or version, and a missing or wrongly
typed field each raise :class:`ArtifactError` (a ``ValueError``) naming the file, the field
and what was expected.  ``.npz`` files are read with ``allow_pickle=False``, never unpickled.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import zipfile
from collections.abc import Callable, Collection
from pathlib import Path
from typing import Any

__all__ = ["ArtifactError", "append_record", "atomic_write", "field", "jsonable", "read_json", "read_npz", "read_records",
           "resume_records", "write_json_atomic"]


def atomic_write(path: str | os.PathLike, write: Callable[[Any], None], *, binary: bool = False,
                 suffix: str = ".tmp") -> Path:
    """Create ``path`` by ``write(fh)`` on an open temporary file, then ``os.replace``.

    The file gets the permissions ``open()`` would give a new file (``0o666`` less the umask,
    usually ``0644``: readable by others), not ``mkstemp``'s private ``0600``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=suffix)
    umask = os.umask(0)
    os.umask(umask)
    try:
        with os.fdopen(fd, "wb" if binary else "w") as fh:
            os.chmod(fh.fileno(), 0o666 & ~umask)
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


# ----------------------------------------------------------------------------- validating reads
class ArtifactError(ValueError):
    """A saved file that cannot be read as what it claims to be (names the file and the field)."""


def _kind(x: Any) -> str:
    return type(x).__name__


def field(record: Any, name: str, types: type | tuple[type, ...], *, path: str | os.PathLike, where: str = "") -> Any:
    """``record[name]``, checked to be of ``types`` (``bool`` is never taken for a number)."""
    at = f"{where}.{name}" if where else name
    if not isinstance(record, dict):
        raise ArtifactError(f"{os.fspath(path)}: {where or 'the file'} is a {_kind(record)}, expected a JSON object "
                            f"with the field {name!r}")
    if name not in record:
        raise ArtifactError(f"{os.fspath(path)}: field {at!r} is missing; the file may be truncated or from another tool")
    value = record[name]
    types = types if isinstance(types, tuple) else (types,)
    numeric = any(t in (int, float) for t in types) and bool not in types
    if not isinstance(value, types) or (numeric and isinstance(value, bool)):
        names = " or ".join(t.__name__ for t in types)
        raise ArtifactError(f"{os.fspath(path)}: field {at!r} is {value!r} ({_kind(value)}), expected {names}")
    return value


def _check_tag(get, path: str, fmt: str | None, versions: tuple[int, ...] | None) -> None:
    if fmt is not None:
        got = get("format")
        if got != fmt:
            raise ArtifactError(f"{path}: format is {got!r}, expected {fmt!r}; this is not that kind of file")
    if versions is not None:
        got = get("version")
        if isinstance(got, bool) or not isinstance(got, int) or got not in versions:
            raise ArtifactError(f"{path}: version is {got!r} ({_kind(got)}), expected an integer in {list(versions)}; "
                                "write the file again with this version of BallSort")


def read_json(path: str | os.PathLike, *, what: str, format: str | None = None,
              versions: tuple[int, ...] | None = None, hint: str = "") -> dict:
    """The JSON object in ``path`` (a ``what``), with its ``format``/``version`` checked when given.

    ``hint`` (how to make the file again) is added to the message of a missing or unreadable file.
    """
    p = os.fspath(path)
    tail = f"; {hint}" if hint else ""
    if not os.path.isfile(p):
        raise FileNotFoundError(f"no {what} at {p}{tail}")
    try:
        with open(p, encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise ArtifactError(f"{p}: cannot read the {what} ({exc}){tail}") from None
    if not text.strip():
        raise ArtifactError(f"{p}: the {what} file is empty{tail}")
    try:
        rec = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ArtifactError(f"{p}: the {what} is not valid JSON (truncated or corrupted? {exc}){tail}") from None
    if not isinstance(rec, dict):
        raise ArtifactError(f"{p}: the {what} is a JSON {_kind(rec)}, expected an object{tail}")
    _check_tag(rec.get, p, format, versions)
    return rec


def read_npz(path: str | os.PathLike, *, what: str, format: str | None = None,
             versions: tuple[int, ...] | None = None, arrays: dict[str, str] | None = None) -> dict:
    """The arrays of the ``.npz`` file ``path`` (a ``what``), read without pickle.

    ``arrays`` maps each required field to the numpy dtype kinds allowed (``"iu"``, ``"f"``,
    ``"b"``, ``"U"``...); ``format`` (a string field) and ``version`` (an integer field) are
    checked when given.  Returns ``{name: array}``; 0-d ``format``/``version`` stay arrays.
    """
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"no {what} at {p}")
    if os.path.getsize(p) == 0:
        raise ArtifactError(f"{p}: the {what} file is empty")
    if not zipfile.is_zipfile(p):
        raise ArtifactError(f"{p}: the {what} is not an .npz (zip) archive: truncated or corrupted")
    import numpy as np

    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, OSError, EOFError, KeyError) as exc:
        raise ArtifactError(f"{p}: the {what} cannot be read: truncated or corrupted ({_kind(exc)}: {exc})") from None
    except ValueError as exc:  # object arrays that would need pickle
        raise ArtifactError(f"{p}: the {what} holds data that cannot be read without pickle ({exc})") from None

    def scalar(name):
        a = data.get(name)
        if a is None or a.shape != ():
            return None if a is None else a.tolist()
        if name == "version" and a.dtype.kind not in "iu":
            return a.item()  # a string or float version is refused by _check_tag
        return a.item()

    _check_tag(scalar, p, format, versions)
    for name, kinds in (arrays or {}).items():
        if name not in data:
            raise ArtifactError(f"{p}: field {name!r} is missing; the file may be truncated or from another tool")
        if data[name].dtype.kind not in kinds:
            raise ArtifactError(f"{p}: field {name!r} has dtype {data[name].dtype}, expected kind {kinds!r}")
    return data


# ----------------------------------------------------------------------------- resumable records
def read_records(path: str | os.PathLike, key: str | Collection[str]) -> list[dict]:
    """The JSON objects, one per line of ``path``, whose ``"key"`` is ``key`` (the settings they were
    made with; a collection of keys: any of them), in file order; a torn last line (an interrupted append)
    and other settings' lines are skipped.  A missing file has none."""
    p = Path(path)
    if not p.exists():
        return []
    keys = {key} if isinstance(key, str) else set(key)
    out = []
    for line in p.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and isinstance(rec.get("key"), str) and rec["key"] in keys:
            out.append(rec)
    return out


def resume_records(path: str | os.PathLike, key: str | Collection[str], *, fresh: bool = False) -> list[dict]:
    """Where a resumable run starts: ``path``'s folder made, the file removed first when ``fresh``,
    then the finished records of :func:`read_records`."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if fresh and p.exists():
        p.unlink()
    return read_records(p, key)


def append_record(path: str | os.PathLike, record: dict) -> None:
    """Append one JSON object as a line of ``path`` and flush it to disk (what :func:`read_records` reads back).
    After a torn last line (an append interrupted mid-line) the record starts a line of its own: appended to the
    torn one it would be lost with it, and a resumed run would do it again."""
    p = Path(path)
    torn = False
    if p.exists() and p.stat().st_size:
        with open(p, "rb") as fh:
            fh.seek(-1, os.SEEK_END)
            torn = fh.read(1) != b"\n"
    with open(p, "a", encoding="utf-8") as fh:
        fh.write(("\n" if torn else "") + json.dumps(record, default=jsonable) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
