"""The occupancy grid's base check against MuJoCo's contacts on uniform random base poses, with the bands and
floor rectangle of today (feet box to 0.40 m, column over 0.05-1.0 m, the rectangle grown to the scan's base
positions) and as they were before 2026-12-22 (0.05-1.0 m over the whole feet box, the floor points' rectangle).

    MUJOCO_GL=egl .venv/bin/python benchmarks/occupancy_agreement.py [--scenes train-0 test-0 ...] \
        [--poses 1000] [--out FILE.md]

Each scene is scanned as tests/test_occupancy.py scans train-0 (24 random positions, 96 px, seed 1, fixtures
closed); the truth is ``KitchenTaskEnv.base_pose_collides`` at the reset arm pose and the footprint inside the
room. About 12 s a scene on the 2-core CPU.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
from pathlib import Path

import numpy as np

from harness import fail, scenes_or_exit, table_header, table_row

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv=None) -> None:
    from mobipi_pipeline.io.data_lake import atomic_write_bytes
    from mobipi_pipeline.scans.nerfstudio_format import read_scan
    from mobipi_pipeline.scans.occupancy import build_occupancy, scan_points
    from mobipi_pipeline.scans.scan import capture_scan
    from mobipi_pipeline.sim.footprint import inside_floor
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=[f"{s}-{i}" for s in ("train", "test") for i in range(5)])
    ap.add_argument("--poses", type=int, default=1000, help="uniform random base poses per scene")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.poses < 1:
        fail(f"--poses: must be >= 1, got {a.poses}")
    specs = scenes_or_exit(a.scenes)  # every key checked before the first scan
    lines = table_header(["scene", "poses free in MuJoCo", "now: agree", "now: free on grid, colliding",
                          "before: agree", "before: free on grid, colliding"])
    tot = np.zeros(5)
    for key, spec in zip(a.scenes, specs):
        with tempfile.TemporaryDirectory() as d:
            capture_scan(spec, f"{d}/scan", positions=24, size=96, seed=1)
            scan = read_scan(f"{d}/scan")
            now = build_occupancy(scan)
            pts = scan_points(scan)
        fl = pts[np.abs(pts[:, 2]) < 0.02][:, :2]
        before = dataclasses.replace(now, occupied_low=now.occupied,
                                     floor=np.r_[np.percentile(fl, 0.2, 0), np.percentile(fl, 99.8, 0)])
        poses = np.random.default_rng(0).uniform([0, 0, -np.pi], [spec.width, spec.depth, np.pi], (a.poses, 3))
        env = KitchenTaskEnv(spec, "close_door", camera_names=[], has_offscreen_renderer=False)
        env.reset_episode(0)
        env.set_fixture_state({j.name: j.closed for f in spec.fixtures for j in f.joints})  # the scanned state
        truth = np.array([not env.base_pose_collides(p) for p in poses]) & inside_floor(spec, poses)
        env.close()
        row = []
        for g in (now, before):
            free = g.is_free(poses[:, 0], poses[:, 1], poses[:, 2])
            row += [float((free == truth).mean()), int((free & ~truth).sum())]
        tot += [truth.sum(), row[0] * a.poses, row[1], row[2] * a.poses, row[3]]
        lines.append(table_row([key, int(truth.sum()), f"{row[0]:.1%}", row[1], f"{row[2]:.1%}", row[3]]))
        print(lines[-1], flush=True)
    n = a.poses * len(a.scenes)
    lines.append(table_row(["all", f"{int(tot[0])} of {n:,}", f"{tot[1] / n:.2%}", int(tot[2]), f"{tot[3] / n:.2%}",
                            int(tot[4])]))
    text = "\n".join(lines) + "\n"
    print(lines[-1])
    if a.out:
        atomic_write_bytes(a.out, text.encode())


if __name__ == "__main__":
    main()
