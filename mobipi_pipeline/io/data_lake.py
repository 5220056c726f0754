"""The data lake: a folder tree whose paths come from asset key + partition, with atomic writes.

Layout: ``<root>/<asset key segments...>/<partition>/`` (multi-dimensional partition keys ``a|b`` become
``a/b``). Writers get a fresh temp folder under ``<root>/.tmp`` (named after its owner process) and the finished folder replaces the
partition's folder by rename, so readers never see half-written data and a failed write leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import tempfile
import uuid
from pathlib import Path
from typing import Iterator, Sequence

from mobipi_pipeline.errors import InputError

_SAFE = re.compile(r"^[A-Za-z0-9_.\-]+$")
PROJECT_ROOT = Path(__file__).resolve().parents[2]


def default_root() -> Path:
    """``$MOBIPI_DATA_LAKE`` if set, else ``data_lake/`` in the project folder."""
    env = os.environ.get("MOBIPI_DATA_LAKE")
    return Path(env).expanduser().resolve() if env else PROJECT_ROOT / "data_lake"


def cache_root() -> Path:
    """Derived, re-creatable files (decimated meshes, converted weights): ``$MOBIPI_CACHE`` or ``<project>/.cache``."""
    env = os.environ.get("MOBIPI_CACHE")
    return Path(env).expanduser() if env else PROJECT_ROOT / ".cache"


def _segments(asset: str | Sequence[str]) -> list[str]:
    segs = [asset] if isinstance(asset, str) else list(asset)
    for s in segs:
        if not _SAFE.match(s):
            raise InputError(f"asset key segment {s!r} has characters other than letters, digits, '_', '.', '-'")
    return segs


def _partition_segments(partition: str | None) -> list[str]:
    if partition is None:
        return []
    segs = partition.split("|")
    for s in segs:
        if not _SAFE.match(s) or s in (".", ".."):
            raise InputError(f"partition key {partition!r} cannot be used as a path")
    return segs


class DataLake:
    def __init__(self, root: str | Path | None = None):
        self.root = Path(root).expanduser().resolve() if root else default_root()

    def path(self, asset: str | Sequence[str], partition: str | None = None) -> Path:
        return self.root.joinpath(*_segments(asset), *_partition_segments(partition))

    def exists(self, asset, partition=None) -> bool:
        return self.path(asset, partition).exists()

    def require(self, asset: str, partition: str | None, name: str) -> Path:
        """Path of ``name`` inside an upstream partition, or a clear error if it was never materialised."""
        path = self.path(asset, partition) / name
        if not path.exists():
            raise InputError(f"{asset} partition {partition} is not materialised ({path} missing)")
        return path

    def _tmp(self) -> Path:
        from mobipi_pipeline.io.storage_errors import naming_refused_writes

        tmp = self.root / ".tmp" / temp_name()
        with naming_refused_writes("data lake", self.root):
            tmp.mkdir(parents=True)
        return tmp

    @contextlib.contextmanager
    def writing(self, asset, partition=None) -> Iterator[Path]:
        """Yield a temp folder; on success it atomically becomes the partition's folder (replacing the old one)."""
        with _staged(self._tmp(), self.path(asset, partition)) as tmp:
            yield tmp

    def write_bytes(self, asset, partition, name: str, data: bytes) -> Path:
        dest = self.path(asset, partition) / name
        atomic_write_bytes(dest, data)
        return dest

    def write_json(self, asset, partition, name: str, obj) -> Path:
        return self.write_bytes(asset, partition, name, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def temp_name() -> str:
    """A temp folder's name that says which process owns it (``<host>+<pid>+<start>+<uuid>``), so a later start
    can remove what a killed process left (``resources.stale_state``)."""
    from mobipi_pipeline.process_control import owner

    return owner().replace(":", "+") + "+" + uuid.uuid4().hex


def temp_owner(name: str) -> str | None:
    """The owner string in a name made by :func:`temp_name`, None for any other name."""
    parts = name.split("+")
    return ":".join(parts[:3]) if len(parts) == 4 else None


def check_writable(path: str | Path, flag: str, folder: bool = False) -> Path:
    """Fail early, before any work, where output ``path`` (a file, or a ``folder``) cannot be written: an
    ``InputError`` naming ``flag`` (a folder where a file goes or the reverse, a parent that is a file, or a
    folder this user cannot write)."""
    path = Path(path).expanduser()
    if path.is_dir() and not folder:
        raise InputError(f"{flag} {str(path)!r} is a folder; expected a file path")
    if path.exists() and not path.is_dir() and folder:
        raise InputError(f"{flag} {str(path)!r} is a file; expected a folder")
    parent = path.parent
    while not parent.exists():  # the nearest folder that exists is where the missing ones would be made
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"{flag} {str(path)!r}: {parent} is a file, not a folder")
    try:  # a real write (access() says yes to root on a folder it may not write, e.g. a read-only mount)
        fd, probe = tempfile.mkstemp(prefix=".mobipi-probe-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise InputError(f"{flag} {str(path)!r}: {parent} is not writable ({e.strerror})") from None
    return path


def replace_dir(src: Path, dest: Path) -> None:
    """Move folder ``src`` to ``dest``, replacing ``dest`` if it exists (renames; the old copy removed after).
    Safe against a concurrent writer of the same ``dest``: the last rename wins, neither fails."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    olds = []
    for _ in range(50):
        try:
            os.replace(src, dest)  # replaces a missing or empty dest
            break
        except OSError as e:
            if e.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise
        old = dest.with_name(f".{dest.name}.old-{uuid.uuid4().hex[:8]}")
        try:
            os.replace(dest, old)
            olds.append(old)
        except FileNotFoundError:  # another writer moved it first
            pass
    else:
        raise OSError(f"could not move {src} to {dest}: another process keeps replacing it")
    for old in olds:
        shutil.rmtree(old, ignore_errors=True)


def atomic_write_bytes(dest: Path, data: bytes) -> None:
    """Write a file via a temp file in the same folder and a rename."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, dest)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_output_dir(dest: str | Path) -> Iterator[Path]:
    """For command-line outputs: build into a sibling temp folder, rename into place on success."""
    dest = Path(dest).expanduser().resolve()
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.tmp-{uuid.uuid4().hex[:8]}")
    tmp.mkdir()
    with _staged(tmp, dest) as t:
        yield t


@contextlib.contextmanager
def _staged(tmp: Path, dest: Path) -> Iterator[Path]:
    """Yield ``tmp``; if the body succeeds it replaces ``dest``, if it fails it is removed."""
    from mobipi_pipeline.io.storage_errors import naming_refused_writes

    try:  # (the OSError of a refused write names no file, or the temp file: the line names the partition)
        with naming_refused_writes("data lake: writing", dest):
            yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    replace_dir(tmp, dest)
