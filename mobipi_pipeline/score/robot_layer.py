"""The robot's own arm in its base cameras, to composite onto splat renders.

The base cameras see the arm: about 15 % of each 112 px first frame of the demos is robot. A scan parks the
robot out of sight, so a splat render of a candidate pose shows the room alone, and K_id compares arm-less
renders with demo frames that have the arm. At the reset the arm sits at the same joint angles relative to
the cameras in every episode, so its pixels are (up to shading) the same at every base pose: one render of
the robot alone per camera, at the score's render size, stands for it.

``robot_layer`` renders it from a training kitchen with every other geom hidden (the robot's model only; the
test scene is not read). ``SplatRenderer(robot_layer=...)`` pastes its pixels over each render and counts
target pixels only where the arm does not cover them, as the demos' target masks (re-rendered with the robot
in place) do. Measured on smoke's CPU splats: ``docs/results/2026-12-21_cpu_smoke_resize/``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

REFERENCE_SCENE = "train-0"


@dataclass(frozen=True)
class RobotLayer:
    rgb: np.ndarray   # (cams, H, W, 3) uint8, the renderer's camera order
    mask: np.ndarray  # (cams, H, W) bool: where the arm is

    @property
    def size(self) -> int:
        return int(self.rgb.shape[1])


@functools.lru_cache(maxsize=4)
def robot_layer(task: str, size: int, scene: str = REFERENCE_SCENE) -> RobotLayer:
    """The robot at its reset in ``task``'s base cameras (``score.renderers.CAMS`` order), ``size`` px."""
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.score.renderers import CAMS
    from mobipi_pipeline.sim.frustum_cull import geoms_hidden
    from mobipi_pipeline.sim.kitchen_env import LABEL_ROBOT, KitchenTaskEnv

    env = KitchenTaskEnv(load_scene(scene), task, camera_names=[])
    try:
        env.reset_episode(0)
        with geoms_hidden(env.sim.model._model, ~env._robot_geom, env.sim._render_context_offscreen.vopt):
            views = env.render_views(list(CAMS), size, depth=False, segmentation=True)
    finally:
        env.close()
    return RobotLayer(rgb=np.stack([views[c].rgb for c in CAMS]),
                      mask=np.stack([views[c].labels == LABEL_ROBOT for c in CAMS]))
