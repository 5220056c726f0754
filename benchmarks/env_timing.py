"""The env alone, timed: the limit the rollout and demo benchmarks measure against."""

from __future__ import annotations

import time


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
