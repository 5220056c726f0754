"""Visual feasibility S_v: the mean fraction of the base cameras' images covered by the task's target fixture
(simulator segmentation) over views sampled near the training-relative pose (N(0, sigma^2) on x, y, yaw)."""

from __future__ import annotations

import numpy as np

from mobipi_pipeline.evaluation.feasibility import perturbed_poses


def visual_feasibility(spec, task: str, n: int = 8, sigma: float = 0.05, seed: int = 0, size: int = 128) -> float:
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.tasks import training_base_pose

    env = KitchenTaskEnv(spec, task, camera_names=(), use_camera_obs=False)
    try:
        env.reset_episode(seed)
        target = env.target_label()
        fracs = []
        for p in perturbed_poses(training_base_pose(spec, task), sigma, n, seed):
            env.set_base_pose(p)
            views = env.render_views(["agentview_left", "agentview_right"], size, depth=False, segmentation=True)
            fracs.append(np.mean([(v.labels == target).mean() for v in views.values()]))
        return float(np.mean(fracs))
    finally:
        env.close()
