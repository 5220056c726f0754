"""Storage that refuses a write (a full disk, a quota, a file size limit, a read-only mount), told in one line
that names the place: from an ``OSError``'s errno, or from sqlite's own words where the Dagster home or the
MLflow store is a sqlite file (sqlite reports a refused write as "disk I/O error" or "database or disk is
full", without the path or the cause)."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
from pathlib import Path
from typing import Callable, Iterator

from mobipi_pipeline.errors import InputError

_ERRNOS = {errno.ENOSPC: "no space left on the device", errno.EDQUOT: "disk quota exceeded",
           errno.EFBIG: "file too large", errno.EROFS: "read-only file system"}
_SQLITE = ("disk i/o error", "database or disk is full", "attempt to write a readonly database")


def _chain(exc: BaseException):
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        yield exc
        exc = exc.__cause__ or exc.__context__


def refused_write(exc: BaseException) -> str | None:
    """What refused the write, where ``exc`` (or an exception it was raised from) is storage refusing one."""
    for e in _chain(exc):
        if isinstance(e, OSError) and e.errno in _ERRNOS:
            return _ERRNOS[e.errno]
        text = str(e).lower()
        if type(e).__name__ in ("OperationalError", "DatabaseError") and any(s in text for s in _SQLITE):
            return next(s for s in _SQLITE if s in text).replace("i/o", "I/O")
    return None


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return ""


def storage_state(path: str | Path) -> str:
    """Free space where ``path`` is (its nearest existing folder), and this process's file size limit if set."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    parts = []
    try:
        parts.append(f"{_size(shutil.disk_usage(p).free)} free there now")
    except OSError:
        pass
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
        if soft != resource.RLIM_INFINITY:
            parts.append(f"file size limit (ulimit -f) {_size(soft)}")
    except (ImportError, ValueError, OSError):
        pass
    return ", ".join(parts)


def refused_write_error(what: str, path: str | Path, reason: str) -> InputError:
    state = storage_state(path)
    return InputError(f"{what} {path}: a write was refused ({reason}{'; ' + state if state else ''})")


@contextlib.contextmanager
def naming_refused_writes(what: str, path: str | Path, on_refused: Callable[[], None] | None = None) -> Iterator[None]:
    """The body's refused write (full disk, file size limit, …) raised again as one line naming ``what`` at
    ``path``; ``on_refused`` first undoes what the body half-made. Any other error passes unchanged."""
    try:
        yield
    except Exception as e:
        reason = refused_write(e)
        if reason is None:
            raise
        if on_refused is not None:
            on_refused()
        raise refused_write_error(what, path, reason) from None


def storage_error_line(exc: BaseException) -> str | None:
    """The one line for a refused write that reached the command line without a place named: the places a
    command writes (the Dagster home, the data lake) and their state; None for any other error."""
    reason = refused_write(exc)
    if reason is None:
        return None
    places = [(name, os.environ.get(var)) for name, var in (("the Dagster home", "DAGSTER_HOME"),
                                                            ("the data lake", "MOBIPI_DATA_LAKE"))]
    filename = next((e.filename for e in _chain(exc) if isinstance(e, OSError) and e.filename), None)
    where = f"{filename}" if filename else " or ".join(f"{n} {p}" for n, p in places if p) or "the output"
    state = storage_state(filename or next((p for _, p in places if p), "."))
    return f"writing {where}: a write was refused ({reason}{'; ' + state if state else ''})"
