"""The scan-based occupancy grid agrees with MuJoCo contact checks on >= 98 % of 1,000 random base poses."""

import numpy as np

from mobipi_pipeline.scans.nerfstudio_format import read_scan
from mobipi_pipeline.scans.occupancy import OccupancyGrid, build_occupancy, write_occupancy
from mobipi_pipeline.scans.scan import capture_profile_scan, capture_scan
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


def test_base_bands_fit_the_robot_body(scenes):
    """Below PEDESTAL_TOP the feet box is the robot's whole footprint; between PEDESTAL_TOP and the band's top
    (1.0 m) every collision geom of the robot behind the base box's front lies inside the column box."""
    from mobipi_pipeline.scans.occupancy import Z_MAX
    from mobipi_pipeline.sim.footprint import COLUMN_AHEAD, COLUMN_HALF_WIDTH, FOOTPRINT_HALF, FOOTPRINT_OFFSET, PEDESTAL_TOP

    front = FOOTPRINT_OFFSET[0] + FOOTPRINT_HALF[0]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    env = KitchenTaskEnv(scenes("test-3"), "close_door", camera_names=[], has_offscreen_renderer=False)
    env.reset_episode(3)
    m, d = env.sim.model, env.sim.data
    x, y, yaw = env.base_pose()
    column, feet_top = 0, None
    for g in np.nonzero(env._robot_geom)[0]:
        if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
            continue
        c = d.geom_xpos[g] + (m.geom_aabb[g, :3] + signs * m.geom_aabb[g, 3:]) @ d.geom_xmat[g].reshape(3, 3).T
        ahead = (c[:, 0] - x) * np.cos(yaw) + (c[:, 1] - y) * np.sin(yaw)
        side = -(c[:, 0] - x) * np.sin(yaw) + (c[:, 1] - y) * np.cos(yaw)
        if m.geom_id2name(g) == "mobilebase0_pedestal_feet_col":
            feet_top = c[:, 2].max()
            continue
        if c[:, 2].min() < Z_MAX and c[:, 2].max() > PEDESTAL_TOP and ahead.max() <= front:
            column += 1
            assert COLUMN_AHEAD[0] <= ahead.min() and ahead.max() <= COLUMN_AHEAD[1], (m.geom_id2name(g), ahead)
            assert np.abs(side).max() <= COLUMN_HALF_WIDTH, (m.geom_id2name(g), side)
    env.close()
    assert column >= 3  # the support posts and link0
    assert PEDESTAL_TOP - 0.03 <= feet_top <= PEDESTAL_TOP, feet_top


def test_every_training_pose_is_free_and_reachable_on_the_oracle_scans(scenes, tmp_path):
    """Each task's training pose in test-0..4 passes the planner's goal check and K_col's check on the grid of
    the oracle profile's scan (fixtures heading, the tasks' doors open), and in test-0 the planner reaches it
    from every evaluation start pose. Before the floor rectangle covered the scan's base positions and the band
    above the feet box shrank to the column, 11 of the 25 poses failed, so policy_default's drive never
    started there; before the planner counted the start's footprint as floor, 6 of test-0's 20 start poses
    (9 of the profile's 100) had no path."""
    from mobipi_pipeline.benchmark.evaluation import evaluation_seeds
    from mobipi_pipeline.nav.planner import plan_path
    from mobipi_pipeline.profiles import PROFILES
    from mobipi_pipeline.seeds import partition_seed
    from mobipi_pipeline.sim.footprint import footprint_rects, rect_corners
    from mobipi_pipeline.sim.start_poses import sample_start_pose
    from mobipi_pipeline.sim.tasks import training_base_pose

    profile = PROFILES["oracle"]
    for key in profile.test_scenes:
        spec = scenes(key)
        capture_profile_scan(spec, profile, tmp_path / key, seed=partition_seed("scene_scans", key))
        scan = read_scan(tmp_path / key)
        occ = build_occupancy(scan)
        corners = rect_corners(footprint_rects(np.array(scan.meta["scan_positions"]))).reshape(-1, 2)
        assert (corners >= occ.floor[:2] - 1e-9).all() and (corners <= occ.floor[2:] + 1e-9).all()
        assert (occ.seen_floor[:2] >= occ.floor[:2]).all() and (occ.seen_floor[2:] <= occ.floor[2:]).all()
        for task in profile.tasks:
            goal = training_base_pose(spec, task)
            x0, y0, x1, y1 = occ.seen_floor  # the search's box holds the pose
            assert x0 <= goal[0] <= x1 and y0 <= goal[1] <= y1, (key, task, "search box")
            assert occ.is_free(*goal, margin=-0.05, arm=False), (key, task, "planner goal check")
            assert occ.is_free(*goal, margin=-0.05), (key, task, "K_col")
            if key != "test-0":
                continue
            for seed in evaluation_seeds(task, key, profile.eval_seeds):
                for e in range(profile.eval_episodes):
                    plan_path(occ, sample_start_pose(spec, task, seed=seed, episode=e), goal)  # Unreachable fails it
