"""The robot's observation at the current simulator state, identical for recorded demos and policy rollouts.

Keys (names as in the demo datasets): ``<camera>_image`` (H, W, 3) uint8 for each requested camera,
``robot0_eef_pos_base`` (3,), ``robot0_eef_quat_base`` (4, xyzw) and ``robot0_gripper_qpos`` (2,), float32.
Proprioception is in the base frame: the world-frame base pose is never part of an observation. Policies of
robomimic's may also read ``object-state`` (the fixtures' joint values, :func:`object_state`), the vector
robomimic's robosuite wrapper requires of every environment.
"""

from __future__ import annotations

import numpy as np

from mobipi_pipeline.demos.frames import eef_in_base


def robot_observation(env, cameras, size: int) -> dict[str, np.ndarray]:
    views = env.render_views(list(cameras), size=size, depth=False, segmentation=False) if cameras else {}
    obs = {f"{c}_image": views[c].rgb for c in cameras}
    p = eef_in_base(env)
    g_idx = env.robots[0]._ref_gripper_joint_pos_indexes["right"]
    obs["robot0_eef_pos_base"] = np.asarray(p[:3], np.float32)
    obs["robot0_eef_quat_base"] = np.asarray(p[3:], np.float32)
    obs["robot0_gripper_qpos"] = np.asarray(env.sim.data.qpos[g_idx], np.float32)
    return obs


def object_state(env) -> np.ndarray:
    """The fixtures' joint values, in the env's fixture order (robomimic's ``object-state``)."""
    return np.asarray(list(env.fixture_state().values()), np.float32)
