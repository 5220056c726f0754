"""The data lake: a folder tree whose paths come from asset key + partition, with atomic writes.

Layout: ``<root>/<asset key segments...>/<partition>/`` (multi-dimensional partition keys ``a|b`` become
``a/b``). Writers get a fresh temp folder under ``<root>/.tmp`` and the finished folder replaces the
partition's folder by rename, so readers never see half-written data and a failed write leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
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
        tmp = self.root / ".tmp" / uuid.uuid4().hex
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


def replace_dir(src: Path, dest: Path) -> None:
    """Move folder ``src`` to ``dest``, replacing ``dest`` if it exists (two renames, old copy removed after)."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    old = None
    if dest.exists():
        old = dest.with_name(f".{dest.name}.old-{uuid.uuid4().hex[:8]}")
        os.replace(dest, old)
    os.replace(src, dest)
    if old is not None:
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
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    replace_dir(tmp, dest)
