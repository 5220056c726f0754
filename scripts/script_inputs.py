"""Command-line inputs shared by the CPU-proxy scripts (``fidelity_sim.py``, ``kcol_agreement.py``,
``kid_profile.py``): each is checked up front and a bad one ends the script with a message that names the
flag and what is wrong."""

from __future__ import annotations

import sys
from pathlib import Path


def scenes_or_exit(keys: list[str], flag: str = "--scenes") -> list:
    """The scene specs of ``keys``, every key checked before any work starts."""
    from mobipi_pipeline.errors import InputError
    from mobipi_pipeline.scene_registry import load_scene

    try:
        return [load_scene(k) for k in keys]
    except InputError as e:
        sys.exit(f"{flag}: {e}")


def bank_or_exit(path: Path, task: str, flag: str = "--bank"):
    """The feature bank at ``path``, which must be ``task``'s."""
    from mobipi_pipeline.features.bank import FeatureBank

    path = Path(path)
    if not path.is_file():
        sys.exit(f"{flag}: {path} is not a file")
    try:
        bank = FeatureBank.load(path)
    except Exception as e:  # a file that is not a bank
        sys.exit(f"{flag}: {path} is not a feature bank ({e})")
    if bank.task != task:
        sys.exit(f"{flag}: {path} is a {bank.task!r} bank, not {task!r}")
    return bank
