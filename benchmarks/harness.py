"""What the benchmarks share: their command-line inputs (scene keys, a feature bank), each checked before any
work starts, a bad one ending the benchmark with one line naming the flag and what is wrong (exit 2); the env
timed alone, the limit the rollout and demo benchmarks measure against; and their markdown tables, with a
figure's ratio to its limit. Every script in this folder imports what it needs from here (``from harness
import ...``; Python puts the script's folder on the path)."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Iterable, Sequence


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


def env_step_seconds(spec, task: str, observe, steps: int = 60, pose=None, warmup: int = 5) -> float:
    """Seconds of one env step with zero arm actions, ``observe(env)`` called before each (the renders the
    caller's workload takes), from ``pose`` or the training pose (episode seed 1 with a pose, else 0)."""
    import numpy as np

    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    env = KitchenTaskEnv(spec, task, camera_names=(), use_camera_obs=False, camera_size=128)
    try:
        env.reset_episode(1 if pose is not None else 0, base_pose=pose)
        a = np.zeros(7)
        for _ in range(warmup):
            observe(env)
            env.step_arm(a)
        t = time.perf_counter()
        for _ in range(steps):
            observe(env)
            env.step_arm(a)
        return (time.perf_counter() - t) / steps
    finally:
        env.close()


def table_header(headers: Sequence[str]) -> list[str]:
    """A markdown table's first two lines."""
    return ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]


def table_row(cells: Iterable[object]) -> str:
    """One markdown table row (cells as they print)."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def markdown_table(headers: Sequence[str], rows: Iterable[Iterable[object]]) -> list[str]:
    """A whole markdown table, one string a line."""
    return table_header(headers) + [table_row(r) for r in rows]


def ratio(figure: float, limit: float) -> str:
    """A figure's ratio to its limit as the tables print it (two decimals; "—" without a limit)."""
    return f"{figure / limit:.2f}" if limit else "—"
