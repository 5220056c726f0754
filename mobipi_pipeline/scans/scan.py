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
                 fixture_state: dict[str, float] | None = None, progress: bool = False,
                 heading: str = "random", base_camera: bool = False) -> dict:
    """Write a scan of ``spec`` into ``out_dir``; returns a manifest (views, points, seed).

    ``fixture_state`` sets joints before the scan (default: every fixture closed, the room at rest);
    ``heading``: how each position's cameras turn (``scan_poses.HEADINGS``); ``base_camera``: a fifth camera
    a position at the robot's base cameras' height and tilt.
    """
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    out = Path(out_dir)
    for d in ("images", "depth", "labels"):
        (out / d).mkdir(parents=True, exist_ok=True)
    c2w, bases = scan_poses(spec, positions, seed, heading=heading, base_camera=base_camera)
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
            "scene": spec.key, "seed": int(seed), "heading": heading, "base_camera": base_camera, "scan_positions": bases.round(6).tolist()}
    (out / "transforms.json").write_text(json.dumps(meta, indent=1) + "\n")
    pts, cols, labs = scan_point_cloud(read_scan(out), seed=seed)
    np.savez_compressed(out / "points.npz", xyz=pts, rgb=cols, label=labs)
    return {"scene": spec.key, "views": len(frames), "size": size, "positions": positions, "seed": int(seed),
            "heading": heading, "fixture_state": {k: round(float(v), 6) for k, v in (fixture_state or {}).items()},
            "points": int(len(pts))}


def capture_profile_scan(spec: SceneSpec, profile, out_dir: str | Path, seed: int, progress: bool = False) -> dict:
    """``capture_scan`` with a run profile's scan settings (``scan_positions``, ``scan_image_size``,
    ``scan_heading``, ``scan_base_camera``; with ``scan_task_state`` the room as the profile's tasks' episodes find it): what the
    ``scene_scans`` asset writes."""
    from mobipi_pipeline.sim.footprint import tasks_fixture_state

    state = tasks_fixture_state(spec, profile.tasks) if profile.scan_task_state else None
    return capture_scan(spec, out_dir, profile.scan_positions, profile.scan_image_size, seed=seed, progress=progress,
                        fixture_state=state, heading=profile.scan_heading, base_camera=profile.scan_base_camera)

