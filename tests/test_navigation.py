"""Navigation: grid plans on the scan's occupancy map, driven by the simulated base's velocity controller."""

import numpy as np
import pytest

from mobipi_pipeline.nav.drive import drive
from mobipi_pipeline.nav.planner import Unreachable, plan_path
from mobipi_pipeline.scans.nerfstudio_format import read_scan
from mobipi_pipeline.scans.occupancy import build_occupancy
from mobipi_pipeline.scans.scan import capture_scan
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.observations import eef_in_base
from mobipi_pipeline.sim.start_poses import sample_start_pose
from mobipi_pipeline.sim.tasks import training_base_pose

TASK = "turn_on_stove"


@pytest.fixture(scope="module")
def world(scenes, tmp_path_factory):
    spec = scenes("test-1")
    d = tmp_path_factory.mktemp("nav")
    capture_scan(spec, d, positions=40, size=96, seed=0)
    occ = build_occupancy(read_scan(d))
    env = KitchenTaskEnv(spec, TASK, camera_names=(), use_camera_obs=False)
    yield spec, occ, env
    env.close()


def test_reaches_a_reachable_goal_within_tolerance(world):
    """The base reaches the goal, and the arm arrives tucked as a reset at the goal leaves it (the policy starts
    from there: a drive that moved the arm put every mobile episode outside the demos)."""
    spec, occ, env = world
    goal = training_base_pose(spec, TASK)
    arm = env.robots[0]._ref_joint_pos_indexes
    env.reset_episode(0, base_pose=goal)
    arm_at_reset, eef_at_reset = env.sim.data.qpos[arm].copy(), eef_in_base(env)[:3].copy()
    for ep in range(2):
        start = sample_start_pose(spec, TASK, seed=1, episode=ep)
        plan = plan_path(occ, start, goal)
        assert np.allclose(plan.waypoints[0, :2], start[:2]) and np.allclose(plan.waypoints[-1], goal)
        assert plan.length >= np.linalg.norm(goal[:2] - start[:2]) - 1e-6
        assert occ.is_free(plan.waypoints[:-1, 0], plan.waypoints[:-1, 1], plan.waypoints[:-1, 2], margin=-0.05).all()
        env.reset_episode(ep, base_pose=start)
        r = drive(env, plan.waypoints)
        assert r.position_error < 0.02 and r.yaw_error < np.radians(1.5), (r.position_error, r.yaw_error)
        assert not r.collided, r.contacts
        assert np.linalg.norm(env.base_pose()[:2] - goal[:2]) < 0.02
        np.testing.assert_allclose(env.sim.data.qpos[arm], arm_at_reset, atol=0.01)
        np.testing.assert_allclose(eef_in_base(env)[:3], eef_at_reset, atol=0.005)


def test_unreachable_goals_are_reported(world):
    spec, occ, env = world
    start = sample_start_pose(spec, TASK, seed=1, episode=0)
    stove = spec.fixture(spec.targets[TASK])
    inside_counter = np.array([stove.x, stove.y, stove.yaw])
    with pytest.raises(Unreachable, match="collides"):
        plan_path(occ, start, inside_counter)
    # a free goal walled off: block every cell around it on a copy of the grid
    import dataclasses

    goal = training_base_pose(spec, TASK)
    walled = dataclasses.replace(occ, occupied=occ.occupied.copy(), occupied_low=occ.occupied_low.copy())
    cx, cy = goal[0] - 0.6 * np.cos(goal[2]), goal[1] - 0.6 * np.sin(goal[2])
    i, j, _ = occ.cells(np.array([[cx, cy]]))
    r = int(0.9 / occ.resolution)
    jj, ii = np.ogrid[: occ.occupied.shape[0], : occ.occupied.shape[1]]
    ring = (np.hypot(ii - i[0], jj - j[0]) > r - 2) & (np.hypot(ii - i[0], jj - j[0]) < r)
    walled.occupied[ring] = walled.occupied_low[ring] = True
    with pytest.raises(Unreachable, match="no free path"):
        plan_path(walled, start, goal)
