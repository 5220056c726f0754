"""The command line's checks of one argument, each an ``InputError`` naming the flag, the rule and the value."""

from __future__ import annotations

from pathlib import Path

from mobipi_pipeline.errors import InputError, unknown_choice


def choice(kind: str, value, valid) -> None:
    if value not in valid:
        raise unknown_choice(kind, value, valid)


def at_least(flag: str, value, low) -> None:
    if value < low:
        raise InputError(f"{flag} must be at least {low}, got {value}")


def within(flag: str, value, low, high, unit: str = "") -> None:
    """``low <= value <= high``, else "must be between ..." (integers) or "must be in [...]" (fractions)."""
    if not (low <= value <= high):
        if isinstance(low, int) and isinstance(high, int):
            raise InputError(f"{flag} must be between {low} and {high}{' ' + unit if unit else ''}, got {value}")
        raise InputError(f"{flag} must be in [{low:g}, {high:g}], got {value}")


def suffix(flag: str, value: str, *suffixes: str) -> Path:
    """The path ``value``, which must end in one of ``suffixes`` (case-insensitive)."""
    path = Path(value)
    if path.suffix.lower() not in suffixes:
        raise InputError(f"{flag} {value!r} must end in {' or '.join(suffixes)}")
    return path
