"""Seeded scans of a simulated kitchen: RGB, metric depth and fixture labels from the reference scan pattern,
with the robot out of sight, written in the nerfstudio-style format plus a 2 cm labelled point cloud."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mobipi_pipeline.scans.nerfstudio_format import DEPTH_SCALE, intrinsics, read_scan, write_frame
from mobipi_pipeline.scans.pointcloud import scan_point_cloud
from mobipi_pipeline.scans.scan_poses import scan_poses
from mobipi_pipeline.sim.scene_spec import SceneSpec

FOVY = 60.0
ROBOT_PARKING = (-1000.0, -1000.0, 0.0)  # beyond the far clip plane: the robot is invisible in scans


def capture_scan(spec: SceneSpec, out_dir: str | Path, positions: int, size: int, seed: int,
                 fixture_state: dict[str, float] | None = None, progress: bool = False) -> dict:
    """Write a scan of ``spec`` into ``out_dir``; returns a manifest (views, points, seed).

    ``fixture_state`` sets joints before the scan (default: every fixture closed, the room at rest).
    """
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    out = Path(out_dir)
    for d in ("images", "depth", "labels"):
        (out / d).mkdir(parents=True, exist_ok=True)
    c2w, bases = scan_poses(spec, positions, seed)
    env = KitchenTaskEnv(spec, "close_door", camera_names=[])
    try:
        env.reset_episode(0)
        closed = {j.name: j.closed for f in spec.fixtures for j in f.joints}
        env.set_fixture_state({**closed, **(fixture_state or {})})
        env.set_base_pose(ROBOT_PARKING)
        frames = []
        for i, M in enumerate(tqdm(c2w, desc=f"scan {spec.key}", unit="view", disable=not progress)):
            v = env.render_from_pose(M, size, FOVY)
            fr = write_frame(out, i, v.rgb, v.depth, v.labels)
            fr["transform_matrix"] = M.tolist()
            frames.append(fr)
        label_names = list(env.label_names)
    finally:
        env.close()
    meta = {**intrinsics(size, FOVY), "frames": frames, "labels": label_names, "depth_unit_scale_factor": DEPTH_SCALE,
            "scene": spec.key, "seed": int(seed), "scan_positions": bases.round(6).tolist()}
    (out / "transforms.json").write_text(json.dumps(meta, indent=1) + "\n")
    pts, cols, labs = scan_point_cloud(read_scan(out), seed=seed)
    np.savez_compressed(out / "points.npz", xyz=pts, rgb=cols, label=labs)
    return {"scene": spec.key, "views": len(frames), "size": size, "positions": positions, "seed": int(seed),
            "points": int(len(pts))}
