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
