"""Errors raised for bad user input.

``InputError`` carries one line that names the offending input and what is wrong with it; the command line
prints that line and exits with code 2.
"""

from __future__ import annotations

from typing import Iterable


class InputError(ValueError):
    """Bad input from a user (unknown key, malformed file, out-of-range value)."""


def unknown_choice(kind: str, value: object, valid: Iterable[object]) -> InputError:
    """An ``InputError`` for a value that is not one of the valid choices, listing them."""
    choices = ", ".join(str(v) for v in valid)
    return InputError(f"unknown {kind} {value!r}; valid choices: {choices}")


class CheckpointError(InputError):
    """A policy checkpoint is missing, malformed, of an unknown format, or for another task."""


class StepFailed(RuntimeError):
    """A step run through Dagster failed; the message names the step, its Dagster run and the cause."""
