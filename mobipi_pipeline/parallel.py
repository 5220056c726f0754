"""Worker processes for simulation (demo generation, rollouts): ``spawn`` pools, because MuJoCo and EGL
break under ``fork``, and one torch thread per worker."""

from __future__ import annotations

import os


def worker_init() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)
