"""Command-line inputs shared by the benchmarks that take scene keys or a feature bank: each is checked before
any work starts, and a bad one ends the benchmark with one line naming the flag and what is wrong (exit 2)."""

from __future__ import annotations

import sys
from pathlib import Path


def fail(msg: str) -> None:
    """One line on stderr, exit 2 (the project's bad-input convention)."""
    print(msg, file=sys.stderr)
    raise SystemExit(2)


def scenes_or_exit(keys: list[str], flag: str = "--scenes") -> list:
    """The scene specs of ``keys``, every key checked before any work starts."""
    from mobipi_pipeline.errors import InputError
    from mobipi_pipeline.scene_registry import load_scene

    try:
        return [load_scene(k) for k in keys]
    except InputError as e:
        fail(f"{flag}: {e}")


def bank_or_exit(path: Path, task: str, flag: str = "--bank"):
    """The feature bank at ``path``, which must be ``task``'s."""
    from mobipi_pipeline.features.bank import FeatureBank

    path = Path(path)
    if not path.is_file():
        fail(f"{flag}: {path} is not a file")
    try:
        bank = FeatureBank.load(path)
    except Exception as e:  # a file that is not a bank
        fail(f"{flag}: {path} is not a feature bank ({e})")
    if bank.task != task:
        fail(f"{flag}: {path} is a {bank.task!r} bank, not {task!r}")
    return bank
