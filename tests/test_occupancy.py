"""The scan-based occupancy grid agrees with MuJoCo contact checks on >= 98 % of 1,000 random base poses."""

import numpy as np

from mobipi_pipeline.scans.nerfstudio_format import read_scan
from mobipi_pipeline.scans.occupancy import OccupancyGrid, build_occupancy, write_occupancy
from mobipi_pipeline.scans.scan import capture_scan
from mobipi_pipeline.sim.footprint import inside_floor
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv


def test_occupancy_agrees_with_mujoco(scenes, tmp_path):
    spec = scenes("train-0")
    capture_scan(spec, tmp_path / "scan", positions=24, size=96, seed=1)
    grid = build_occupancy(read_scan(tmp_path / "scan"))
    meta = write_occupancy(grid, tmp_path / "occ")
    again = OccupancyGrid.from_npz(tmp_path / "occ" / "occupancy.npz")
    np.testing.assert_array_equal(again.occupied, grid.occupied)
    assert 0.05 < meta["occupied_fraction"] < 0.9
    rng = np.random.default_rng(0)
    poses = rng.uniform([0, 0, -np.pi], [spec.width, spec.depth, np.pi], (1000, 3))
    free = grid.is_free(poses[:, 0], poses[:, 1], poses[:, 2])
    env = KitchenTaskEnv(spec, "close_door", camera_names=[], has_offscreen_renderer=False)
    env.reset_episode(0)
    env.set_fixture_state({j.name: j.closed for f in spec.fixtures for j in f.joints})  # the scanned state
    truth = np.array([not env.base_pose_collides(p) for p in poses]) & inside_floor(spec, poses)
    env.close()
    agreement = float((free == truth).mean())
    assert 0.2 < truth.mean() < 0.8  # the sample has both outcomes
    assert agreement >= 0.98, agreement
    # vectorised over any broadcastable shape
    assert grid.is_free(poses[:6, 0].reshape(2, 3), poses[:6, 1].reshape(2, 3), 0.0).shape == (2, 3)


def test_arm_band_lies_under_the_tucked_arm(scenes):
    """The arm grid's band starts just under the tucked arm: every collision geom of the robot that reaches
    ahead of the base box, at reset, lies 1.5-5 cm above ARM_Z_MIN and within ARM_FRONT. A countertop microwave
    under the gripper is then no arm obstacle (with the band from 1.0 m it was: close_drawer's training pose in
    test-0 and close_door's in four test scenes failed K_col, though MuJoCo finds no contact there)."""
    from mobipi_pipeline.sim.footprint import ARM_FRONT, ARM_Z_MIN, FOOTPRINT_HALF, FOOTPRINT_OFFSET

    front = FOOTPRINT_OFFSET[0] + FOOTPRINT_HALF[0]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    for key, task in (("train-0", "close_drawer"), ("test-1", "turn_on_stove")):
        env = KitchenTaskEnv(scenes(key), task, camera_names=[], has_offscreen_renderer=False)
        env.reset_episode(3)
        m, d = env.sim.model, env.sim.data
        x, y, yaw = env.base_pose()
        low, reach = [], []
        for g in np.nonzero(env._robot_geom)[0]:
            if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
                continue  # visual geoms do not collide
            corners = d.geom_xpos[g] + (m.geom_aabb[g, :3] + signs * m.geom_aabb[g, 3:]) @ d.geom_xmat[g].reshape(3, 3).T
            ahead = (corners[:, 0] - x) * np.cos(yaw) + (corners[:, 1] - y) * np.sin(yaw)
            if ahead.max() > front + 1e-3:
                low.append(corners[:, 2].min())
                reach.append(ahead.max())
        env.close()
        assert len(low) >= 4, (key, low)  # the fingers, hand and wrist links
        assert ARM_Z_MIN + 0.015 <= min(low) <= ARM_Z_MIN + 0.05, (key, min(low))  # under the arm, and close
        assert max(reach) <= ARM_FRONT, (key, max(reach))


def test_quick_occupancy_one_scan_several_arm_bands(scenes):
    """One throw-away scan, one grid per arm band: the base band is the same, a lower arm band flags more."""
    from mobipi_pipeline.scans.quick_occupancy import quick_occupancy

    low, high = quick_occupancy(scenes("test-0"), positions=12, size=64, arm_z_mins=(1.0, 1.245))
    np.testing.assert_array_equal(low.occupied, high.occupied)
    assert (high.occupied_high <= low.occupied_high).all() and low.occupied_high.sum() > high.occupied_high.sum()
