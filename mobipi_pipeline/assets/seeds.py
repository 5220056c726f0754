"""Seeds derived from partition keys (never from the clock)."""

import zlib


def partition_seed(*parts: str) -> int:
    """A stable 31-bit seed from partition key parts (CRC32 of the joined keys)."""
    return zlib.crc32("|".join(parts).encode()) & 0x7FFFFFFF
