"""One ``mobipi run`` at a time on a profile's lake: an exclusive ``flock`` on ``<ledger>/lock``.

Two runs on one lake would both find every step not yet done and both run it (the ledger keeps the last
writer). The lock is the kernel's: it goes with the process that holds it, however that process ends, so a
killed run leaves nothing to clean up; the file keeps the holder's pid and start time for the message.
"""

from __future__ import annotations

import fcntl
import os
import time
from contextlib import contextmanager
from pathlib import Path

from mobipi_pipeline.errors import InputError


@contextmanager
def exclusive_run(folder: Path, what: str):
    """Hold the lock of ``folder`` for the block; if another process holds it, an ``InputError`` naming it."""
    path = Path(folder) / "lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "a process"
            raise InputError(f"{what}: another mobipi run ({holder}) is working on it; wait for it to end "
                             "or stop it") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}, since {time.strftime('%H:%M:%S')}".encode(), 0)
        yield
    finally:
        os.close(fd)  # (closing the descriptor releases the lock)
