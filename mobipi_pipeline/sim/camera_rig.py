"""Base pose -> camera pose for the robot's base cameras, without a simulator (used by splat renders and the
pose search). Matches MuJoCo's camera frames (tested): OpenGL axes, camera-to-world 4x4."""

from __future__ import annotations

import numpy as np

from mobipi_pipeline.sim.geometry import camera_look_quat, quat_to_mat

# mobilebase0_support sits 0.70 m above the base point plus the torso lift (0.20 m at reset)
SUPPORT_HEIGHT = 0.70 + 0.20
BASE_CAMERA_RIG = {
    "agentview_left": ((-0.5, 0.35, 1.05), (0.824, -0.178, -0.537)),
    "agentview_right": ((-0.5, -0.35, 1.05), (0.824, 0.178, -0.537)),
}
FOVY_DEG = 60.0


def camera_in_base(camera: str) -> np.ndarray:
    pos, forward = BASE_CAMERA_RIG[camera]
    T = np.eye(4)
    T[:3, :3] = quat_to_mat(camera_look_quat(forward))
    T[:3, 3] = (pos[0], pos[1], pos[2] + SUPPORT_HEIGHT)
    return T


def base_cameras_c2w(poses: np.ndarray, camera: str) -> np.ndarray:
    """Camera-to-world (N, 4, 4) of ``camera`` for base poses (N, 3)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    B = np.zeros((len(poses), 4, 4))
    B[:, 0, 0], B[:, 0, 1], B[:, 1, 0], B[:, 1, 1] = c, -s, s, c
    B[:, 2, 2] = B[:, 3, 3] = 1.0
    B[:, 0, 3], B[:, 1, 3] = poses[:, 0], poses[:, 1]
    return B @ camera_in_base(camera)
