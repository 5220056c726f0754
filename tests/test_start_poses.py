"""100 sampled start poses per scene satisfy every constraint, checked by code independent of the sampler:
grid and heading arithmetic by hand, collisions by MuJoCo contacts (not the sampler's analytic footprint)."""

import math

import numpy as np
import pytest

from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.layout import CANONICAL_SCENES
from mobipi_pipeline.sim.start_poses import sample_start_pose, sample_start_poses
from mobipi_pipeline.sim.tasks import TASKS, training_base_pose

TASK_LIST = list(TASKS)


def _footprint_corners(pose):
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    pts = []
    for lx in (-0.55, 0.45):  # base box back edge to the tucked arm's front
        for ly in (-0.25, 0.25):
            pts.append((x + c * lx - s * ly, y + s * lx + c * ly))
    return pts


@pytest.mark.parametrize("i,scene_key", list(enumerate(CANONICAL_SCENES)))
def test_start_poses_satisfy_constraints(scenes, i, scene_key):
    spec = scenes(scene_key)
    task = TASK_LIST[i % len(TASK_LIST)]
    goal = training_base_pose(spec, task)
    poses = sample_start_poses(spec, task, seed=i, episodes=100)
    env = KitchenTaskEnv(spec, task, camera_names=[], has_offscreen_renderer=False)
    env.reset_episode(0)
    try:
        for p in poses:
            x, y, yaw = p
            gx, gy = (x - 0.1) / 0.2, (y - 0.1) / 0.2
            assert abs(gx - round(gx)) < 1e-6 and abs(gy - round(gy)) < 1e-6, p  # 0.2 m grid
            h = math.degrees(yaw) % 360
            assert min(h % 30, 30 - h % 30) < 1e-4, p  # headings every 30 deg
            d = math.hypot(goal[0] - x, goal[1] - y)
            assert 0.5 - 1e-9 <= d <= 3.0 + 1e-9, p
            bearing = math.atan2(goal[1] - y, goal[0] - x)
            off = (bearing - yaw + math.pi) % (2 * math.pi) - math.pi
            assert abs(math.degrees(off)) <= 37.5 + 1e-6, p  # training pose inside the +-37.5 deg cone
            for cx, cy in _footprint_corners(p):
                assert 0 <= cx <= spec.width and 0 <= cy <= spec.depth, p
            assert not env.base_pose_collides(p), (p, env.robot_contacts())
            # straight sweep to the training pose: MuJoCo says collision-free at 10 points along it
            dyaw = (goal[2] - yaw + math.pi) % (2 * math.pi) - math.pi
            for t in np.linspace(0.1, 1.0, 10):
                q = np.array([x + t * (goal[0] - x), y + t * (goal[1] - y), yaw + t * dyaw])
                assert not env.base_pose_collides(q), (p, t)
    finally:
        env.close()


def test_start_poses_are_seeded(scenes):
    spec = scenes("test-0")
    a = sample_start_pose(spec, "close_drawer", seed=3, episode=7)
    np.testing.assert_array_equal(a, sample_start_pose(spec, "close_drawer", seed=3, episode=7))
    many = sample_start_poses(spec, "close_drawer", seed=3, episodes=20)
    assert len({tuple(p) for p in many}) > 5
    other = sample_start_poses(spec, "close_drawer", seed=4, episodes=20)
    assert not np.array_equal(many, other)
