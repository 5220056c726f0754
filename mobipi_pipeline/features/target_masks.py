"""Where the task's target sits in the demos' first frames: per demo and base camera, the fraction of each cell
of a coarse image grid that the target fixture covers; and the same first views re-rendered with the base moved
by small offsets (``view_offsets.py``).

The demos record the simulator state before each action, so the first frame's segmentation is re-rendered from
``states[0]`` in the demo's own scene (its scene spec), through the same cameras and at the same image size as
the recorded frames. The recorded RGB must come back exactly; a demo whose re-render differs is an error (its
state or scene is not the one its frames were taken in), never a silently wrong mask.

These masks let K_obj ask for the target *where the policy's training views show it* (``score.placement``),
not just anywhere in view.
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from mobipi_pipeline.errors import InputError

# recorded first frames and re-renders may differ by this much (mean absolute difference, 0-255): the same
# renderer on the same state gives 0; a different GL stack may shift a few pixels' shading
MAX_RGB_DIFF = 2.0
# cells per image side: DINO ViT-S/14's patch grid at 224 px, independent of the bank's descriptors (the policy
# encoder ablation's bank keeps the same masks)
PLACEMENT_GRID = 16


def coverage_grid(masks: np.ndarray | torch.Tensor, grid: int) -> torch.Tensor:
    """Boolean or fractional masks (..., H, W) -> the fraction of each of ``grid`` x ``grid`` cells they cover."""
    m = torch.as_tensor(masks).float()
    lead = m.shape[:-2]
    pooled = torch.nn.functional.adaptive_avg_pool2d(m.reshape(-1, 1, *m.shape[-2:]), grid)
    return pooled.reshape(*lead, grid, grid)


def demo_target_masks(demos_path, grid: int, progress: bool = True) -> torch.Tensor:
    """(M, cams, grid, grid) target coverage of the first frame of every demo (in ``DemoDataset`` order), for
    the base cameras of ``features.bank.CAMERA_KEYS``."""
    _, masks = demo_first_views(demos_path, grid, offsets=None, progress=progress)
    return masks[:, 0]


def demo_first_views(demos_path, grid: int, offsets=None, progress: bool = True):
    """Every demo's first view re-rendered from its ``states[0]``, once per base offset.

    ``offsets``: (J, 3) (forward m, left m, yaw rad) in the recorded base pose's frame, or None for the
    recorded pose alone. An offset of zero is checked against the recorded frame (``MAX_RGB_DIFF``); the
    others move the base (and the arm and cameras on it) rigidly, without a contact check. Returns (camera key
    -> (M, J, H, W, 3) uint8 RGB, where an offset of zero gives the recorded frame itself; (M, J, cams, grid,
    grid) target coverage)."""
    from mobipi_pipeline.demos.dataset import DemoDataset
    from mobipi_pipeline.features.cameras import CAMERA_KEYS
    from mobipi_pipeline.sim.geometry import rot2
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.scene_spec import SceneSpec

    offsets = np.zeros((1, 3)) if offsets is None else np.asarray(offsets, dtype=float).reshape(-1, 3)
    cams = [k.removesuffix("_image") for k in CAMERA_KEYS]
    rgbs, masks, env, env_spec = [], [], None, None
    with DemoDataset(demos_path) as ds:
        names = ds.demo_names
        try:
            for i, name in enumerate(names):
                g = ds.data[name]
                spec_json = g.attrs["spec_json"]
                if spec_json != env_spec:
                    if env is not None:
                        env.close()
                    env, env_spec = KitchenTaskEnv(SceneSpec.from_json(spec_json), ds.task, camera_names=[]), spec_json
                env.reset_episode(int(g.attrs["episode_seed"]))
                env.sim.set_state_from_flattened(g["states"][0])
                env.sim.forward()
                recorded = [g["obs"][k][0] for k in CAMERA_KEYS]
                pose = env.base_pose()
                label = env.target_label()
                demo_rgb, demo_masks = [], []
                for off in offsets:
                    moved = bool(np.any(off != 0.0))
                    if moved:
                        xy = pose[:2] + rot2(pose[2]) @ off[:2]
                        env.set_base_pose((xy[0], xy[1], pose[2] + off[2]))
                    views = env.render_views(cams, recorded[0].shape[0], depth=False, segmentation=True)
                    if not moved:
                        for cam, rec in zip(cams, recorded):
                            diff = float(np.abs(views[cam].rgb.astype(np.int16) - rec.astype(np.int16)).mean())
                            if diff > MAX_RGB_DIFF:
                                raise InputError(f"dataset {demos_path}: {name}'s first {cam} frame does not re-render "
                                                 f"from its states[0] (mean difference {diff:.1f} of 255): its target "
                                                 "mask cannot be recovered")
                    demo_rgb.append(recorded if not moved else [views[c].rgb for c in cams])
                    demo_masks.append(np.stack([views[c].labels == label for c in cams]))
                    if moved:
                        env.sim.set_state_from_flattened(g["states"][0])
                        env.sim.forward()
                rgbs.append(demo_rgb)
                masks.append(coverage_grid(np.stack(demo_masks), grid))
                if progress and ((i + 1) % 20 == 0 or i + 1 == len(names)):
                    print(f"  first views: {i + 1}/{len(names)} demos x {len(offsets)} base offsets", file=sys.stderr,
                          flush=True)
        finally:
            if env is not None:
                env.close()
    frames = {k: np.stack([[views[c] for views in demo] for demo in rgbs]) for c, k in enumerate(CAMERA_KEYS)}
    return frames, torch.stack(masks)
