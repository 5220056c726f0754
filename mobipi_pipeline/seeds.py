"""Seeds derived from partition keys (never from the clock)."""

import zlib


def partition_seed(*parts: str) -> int:
    """A stable 31-bit seed from partition key parts (CRC32 of the joined keys)."""
    return zlib.crc32("|".join(parts).encode()) & 0x7FFFFFFF


def search_seeds(task: str, scene: str, n: int) -> list[int]:
    """The seeds of the ``pose_optimisation_runs`` searches of (task, scene)."""
    return [partition_seed("pose_optimisation_runs", task, scene, str(i)) % 100_000 for i in range(n)]
