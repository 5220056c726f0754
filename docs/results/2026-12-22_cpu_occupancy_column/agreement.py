"""The occupancy grid's base check against MuJoCo's contacts on 1,000 uniform random base poses a scene, with the
feet box / column bands and the floor rectangle grown to the scan's base positions (now), and with the whole
0.05-1.0 m band over the feet box and the floor points' rectangle only (before). Each scene is scanned as
tests/test_occupancy.py scans train-0 (24 random positions, 96 px, seed 1, fixtures closed); the truth is
``KitchenTaskEnv.base_pose_collides`` at the reset arm pose and the footprint inside the room.

    MUJOCO_GL=egl .venv/bin/python docs/results/2026-12-22_cpu_occupancy_column/agreement.py
"""
import dataclasses
import tempfile

import numpy as np

from mobipi_pipeline.scans.nerfstudio_format import read_scan
from mobipi_pipeline.scans.occupancy import build_occupancy, scan_points
from mobipi_pipeline.scans.scan import capture_scan
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.sim.footprint import inside_floor
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

print("| scene | poses free in MuJoCo | now: agree | now: free on grid, colliding | before: agree | before: free on grid, colliding |")
print("|---|---|---|---|---|---|")
tot = np.zeros(5)
for key in [f"{s}-{i}" for s in ("train", "test") for i in range(5)]:
    spec = load_scene(key)
    with tempfile.TemporaryDirectory() as d:
        capture_scan(spec, f"{d}/scan", positions=24, size=96, seed=1)
        scan = read_scan(f"{d}/scan")
        now = build_occupancy(scan)
        pts = scan_points(scan)
        fl = pts[np.abs(pts[:, 2]) < 0.02][:, :2]
        before = dataclasses.replace(now, occupied_low=now.occupied,
                                     floor=np.r_[np.percentile(fl, 0.2, 0), np.percentile(fl, 99.8, 0)])
    poses = np.random.default_rng(0).uniform([0, 0, -np.pi], [spec.width, spec.depth, np.pi], (1000, 3))
    env = KitchenTaskEnv(spec, "close_door", camera_names=[], has_offscreen_renderer=False)
    env.reset_episode(0)
    env.set_fixture_state({j.name: j.closed for f in spec.fixtures for j in f.joints})
    truth = np.array([not env.base_pose_collides(p) for p in poses]) & inside_floor(spec, poses)
    env.close()
    row = []
    for g in (now, before):
        free = g.is_free(poses[:, 0], poses[:, 1], poses[:, 2])
        row += [float((free == truth).mean()), int((free & ~truth).sum())]
    tot += [truth.sum(), *row[:1], row[1], row[2], row[3]]
    print(f"| {key} | {int(truth.sum())} | {row[0]:.1%} | {row[1]} | {row[2]:.1%} | {row[3]} |", flush=True)
print(f"| all | {int(tot[0])} of 10,000 | {tot[1] / 10:.2%} | {int(tot[2])} | {tot[3] / 10:.2%} | {int(tot[4])} |")
