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
