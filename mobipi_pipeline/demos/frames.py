"""Object frames and end-effector poses used by MimicGen-style generation.

Each task has one *interaction frame* on its target fixture (a 4x4 world pose): the microwave door's hinge
rotated with the door (close_door), the drawer's front at the push point (close_drawer), the faucet lever's hub
(turn_on_faucet), the start button (turn_on_microwave) and the episode's chosen knob (turn_on_stove). Source
trajectories are stored relative to it and re-targeted to a new scene by ``T_new @ inv(T_src) @ T_eef``.
"""

from __future__ import annotations

import math

import numpy as np

from mobipi_pipeline.sim.layout import COUNTER_HEIGHT
from mobipi_pipeline.sim.scene_spec import SceneSpec

# close_drawer is pushed this far in from the drawer front's edge on the robot's side (the training pose stands
# beside that edge, w/2 + 0.30 m from the centre), so the reach is the same 0.42 m sideways for every drawer width.
# Pushed at the centre, the 0.45-0.60 m drawers put it 0.53-0.60 m out; at the wide ones the arm ran out of reach
# 1.5-1.9 cm before the stop (train-2, 0.595 m: 2 of 3 expert episodes failed, train-3 1 of 3; the threshold is
# 1.5 cm), so demos closed it 0-1.3 cm short and the policy learned a push that ends at the threshold. Pushed
# here, the expert closes it to the stop in all 30 episodes (3 in each of the 10 kitchens).
DRAWER_PUSH_INSET = 0.12


def drawer_push_x(drawer) -> float:
    """The push point's x in the drawer cabinet's module frame (``DRAWER_PUSH_INSET`` in from its -x edge)."""
    return -drawer.width / 2 + DRAWER_PUSH_INSET


def pose_matrix(pos, yaw: float = 0.0, R: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    if R is None:
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    T[:3, :3] = R
    T[:3, 3] = pos
    return T


def _module_point(f, local_xy, z) -> np.ndarray:
    c, s = math.cos(f.yaw), math.sin(f.yaw)
    return np.array([f.x + c * local_xy[0] - s * local_xy[1], f.y + s * local_xy[0] + c * local_xy[1], z])


def object_frame(spec: SceneSpec, task: str, fixture_state: dict[str, float], info: dict | None = None) -> np.ndarray:
    """The task's interaction frame (4x4, world) for a given initial fixture state."""
    info = info or {}
    f = spec.fixture(spec.targets[task])
    if task == "close_door":
        phi = fixture_state[f.joint("door").name]
        return pose_matrix(_module_point(f, (-f.width / 2, -0.01), f.z + f.height / 2), f.yaw - phi)
    if task == "close_drawer":
        q = fixture_state[f.joint("drawer").name]
        from mobipi_pipeline.sim.mjcf import FRONT_TOP

        dh = float(f.params.get("drawer_height", 0.15))
        # the bottom edge of its front, at the push point
        return pose_matrix(_module_point(f, (drawer_push_x(f), -0.02 - q), FRONT_TOP - dh), f.yaw)
    if task == "turn_on_faucet":
        fx = float(f.params.get("faucet_side", 0.0))
        return pose_matrix(_module_point(f, (fx, 0.52), COUNTER_HEIGHT + 0.245), f.yaw)
    if task == "turn_on_microwave":
        from mobipi_pipeline.sim.mjcf import microwave_button_local

        bx, bz = microwave_button_local(f)
        return pose_matrix(_module_point(f, (bx, -0.012), f.z + bz), f.yaw)
    if task == "turn_on_stove":
        from mobipi_pipeline.sim.mjcf import stove_knob_local

        kx, ky = stove_knob_local(f, int(info["knob"]))
        return pose_matrix(_module_point(f, (kx, ky), COUNTER_HEIGHT + 0.012), f.yaw)
    raise ValueError(task)


def eef_pose_world(env) -> np.ndarray:
    site = env.robots[0].eef_site_id["right"]
    return pose_matrix(np.array(env.sim.data.site_xpos[site]), R=np.array(env.sim.data.site_xmat[site]).reshape(3, 3))


def base_frame(env) -> np.ndarray:
    bid = env._base_body_id
    return pose_matrix(np.array(env.sim.data.body_xpos[bid]), R=np.array(env.sim.data.body_xmat[bid]).reshape(3, 3))


def mat_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    from mobipi_pipeline.sim.geometry import mat_to_quat

    w, x, y, z = mat_to_quat(R)
    return np.array([x, y, z, w])


def eef_in_base(env) -> np.ndarray:
    """End-effector pose in the base frame as 7 numbers (x, y, z, qx, qy, qz, qw)."""
    T = np.linalg.inv(base_frame(env)) @ eef_pose_world(env)
    return np.concatenate([T[:3, 3], mat_to_quat_xyzw(T[:3, :3])])
