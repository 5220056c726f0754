"""What a lake partition held when it was made (each file's size and SHA-256) and the check that it still holds it.

``mobipi run`` records a partition's manifest when the step that made it succeeds and checks it before it reuses
the partition: a file that was truncated, rewritten or removed since makes the step run again. Files added
later (a ``mobipi policy eval`` writing beside a checkpoint) are not the step's and are ignored.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_CHUNK = 1 << 20


def file_sha256(path: Path) -> str:
    """The file's SHA-256, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def tree_sha256(path: Path) -> str:
    """One SHA-256 of a file, or of a folder's every file (their relative paths and contents, in order)."""
    path = Path(path)
    if path.is_file():
        return file_sha256(path)
    h = hashlib.sha256()
    for rel, (_, digest) in manifest(path).items():
        h.update(f"{rel}\0{digest}\n".encode())
    return h.hexdigest()


def manifest(folder: Path) -> dict[str, list]:
    """``{path relative to folder: [size in bytes, sha256 hex]}`` of every file under ``folder`` (a file: itself)."""
    folder = Path(folder)
    if folder.is_file():
        return {folder.name: [folder.stat().st_size, file_sha256(folder)]}
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    return {p.relative_to(folder).as_posix(): [p.stat().st_size, file_sha256(p)] for p in files}


def first_change(folder: Path, recorded: dict[str, list]) -> str | None:
    """None if every file of ``recorded`` is still under ``folder`` with its size and content; else what differs,
    for the first file that does (sizes are compared before any content is read)."""
    folder = Path(folder)
    base = folder.parent if folder.is_file() else folder
    for rel, (size, _) in recorded.items():
        p = base / rel
        if not p.is_file():
            return f"{rel} is missing"
        now = p.stat().st_size
        if now != size:
            return f"{rel} is {now:,} bytes, was {size:,}"
    for rel, (_, digest) in recorded.items():
        if file_sha256(base / rel) != digest:
            return f"{rel} has other content than it was made with"
    return None
