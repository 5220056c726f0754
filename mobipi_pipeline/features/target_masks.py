"""Where the task's target sits in the demos' first frames: per demo and base camera, the fraction of each cell
of a coarse image grid that the target fixture covers.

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
    from mobipi_pipeline.demos.dataset import DemoDataset
    from mobipi_pipeline.features.cameras import CAMERA_KEYS
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.scene_spec import SceneSpec

    cams = [k.removesuffix("_image") for k in CAMERA_KEYS]
    out, env, env_spec = [], None, None
    with DemoDataset(demos_path) as ds:
        task, names = ds.task, ds.demo_names
        try:
            for i, name in enumerate(names):
                g = ds.data[name]
                spec_json = g.attrs["spec_json"]
                if spec_json != env_spec:
                    if env is not None:
                        env.close()
                    env, env_spec = KitchenTaskEnv(SceneSpec.from_json(spec_json), task, camera_names=[]), spec_json
                env.reset_episode(int(g.attrs["episode_seed"]))
                env.sim.set_state_from_flattened(g["states"][0])
                env.sim.forward()
                recorded = [g["obs"][k][0] for k in CAMERA_KEYS]
                views = env.render_views(cams, recorded[0].shape[0], depth=False, segmentation=True)
                for cam, rec in zip(cams, recorded):
                    diff = float(np.abs(views[cam].rgb.astype(np.int16) - rec.astype(np.int16)).mean())
                    if diff > MAX_RGB_DIFF:
                        raise InputError(f"dataset {demos_path}: {name}'s first {cam} frame does not re-render from "
                                         f"its states[0] (mean difference {diff:.1f} of 255): its target mask "
                                         "cannot be recovered")
                label = env.target_label()
                out.append(np.stack([views[c].labels == label for c in cams]))
                if progress and ((i + 1) % 20 == 0 or i + 1 == len(names)):
                    print(f"  target masks: {i + 1}/{len(names)} demos", file=sys.stderr, flush=True)
        finally:
            if env is not None:
                env.close()
    return coverage_grid(np.stack(out), grid)
