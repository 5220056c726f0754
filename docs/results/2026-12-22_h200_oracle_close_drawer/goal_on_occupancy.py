"""The close_drawer training pose against the oracle profile's occupancy grid of test-0 and test-4: how many of
the base box's samples are occupied and how many lie outside the grid's floor rectangle (the planner's goal
test: margin -0.05 m, base box only). Scans into /tmp/goal_scan_<scene>.

    python goal_on_occupancy.py
"""
import numpy as np

from mobipi_pipeline.profiles import PROFILES
from mobipi_pipeline.scans.scan import capture_profile_scan
from mobipi_pipeline.seeds import partition_seed
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.scans.nerfstudio_format import read_scan
from mobipi_pipeline.scans.occupancy import build_occupancy, FOOTPRINT_OFFSET, FOOTPRINT_HALF
from mobipi_pipeline.sim.tasks import training_base_pose
for key in ("test-0", "test-4"):
    spec = load_scene(key); g = training_base_pose(spec, "close_drawer")
    capture_profile_scan(spec, PROFILES["oracle"], f"/tmp/goal_scan_{key}", seed=partition_seed("scene_scans", key))
    occ = build_occupancy(read_scan(f"/tmp/goal_scan_{key}"))
    m = -0.05
    back = FOOTPRINT_OFFSET[0] - FOOTPRINT_HALF[0] - m; front = FOOTPRINT_OFFSET[0] + FOOTPRINT_HALF[0] + m
    s = occ._box_samples(back, front, -FOOTPRINT_HALF[1] - m, FOOTPRINT_HALF[1] + m)
    c, sn = np.cos(g[2]), np.sin(g[2])
    wx = g[0] + c * s[:, 0] - sn * s[:, 1]; wy = g[1] + sn * s[:, 0] + c * s[:, 1]
    i, j, inside = occ.cells(np.stack([wx, wy], -1))
    hit = occ.occupied[j, i] & inside
    fx0, fy0, fx1, fy1 = occ.floor
    out_floor = ~((wx >= fx0) & (wx <= fx1) & (wy >= fy0) & (wy <= fy1))
    print(key, "goal", np.round(g, 3), "occupied samples", int(hit.sum()), "outside floor", int(out_floor.sum()), "of", len(s))
    print("   floor rect", np.round(occ.floor, 3), "box y range", round(wy.min(), 3), round(wy.max(), 3), "x", round(wx.min(), 3), round(wx.max(), 3))
    if hit.any(): print("   occupied at", np.round(np.stack([wx[hit], wy[hit]], 1)[:5], 3))
    print("   room", spec.width, spec.depth)
