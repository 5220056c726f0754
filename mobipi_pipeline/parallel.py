"""Worker processes for simulation (demo generation, rollouts): ``spawn`` pools, because MuJoCo and EGL
break under ``fork``, and one torch thread per worker. Workers leave Ctrl-C to their parent and exit once the
parent is gone (``process_control.follow_parent``)."""

from __future__ import annotations

import os


def worker_init() -> None:
    from mobipi_pipeline.process_control import follow_parent

    follow_parent()
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)


STEP_CORES_ENV = "MOBIPI_STEP_CORES"


def step_workers(cap: int) -> int:
    """Episode workers for one step's pool: the cores, at most ``cap``, and at most ``$MOBIPI_STEP_CORES``,
    which the main job sets to each of its steps' share when it runs several at once."""
    cores = os.cpu_count() or 1
    share = os.environ.get(STEP_CORES_ENV, "")
    return max(1, min(cores, cap, int(share) if share.isdigit() and int(share) > 0 else cores))
