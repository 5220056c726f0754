"""A feature bank without demos: each scene's reset view at its training pose, one image per scene and base
camera, with the target masks from the same render's labels.

A demo's first frame is the scene right after ``reset_episode``, so these views stand in for a bank of first
frames where no demos exist yet: tests, benchmarks and quick checks of the score on a few scenes.
"""

from __future__ import annotations

import numpy as np

from mobipi_pipeline.features.bank import CAMERA_KEYS, FeatureBank, build_bank
from mobipi_pipeline.features.target_masks import PLACEMENT_GRID, coverage_grid


def reset_views(specs, task: str, size: int = 128, episode: int = 0) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """({camera key: (n, size, size, 3) RGB}, (n, cams, size, size) target masks): one reset view per scene."""
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    if not specs:
        raise ValueError("reset_views: specs is empty (one scene at least)")
    cams = [k.removesuffix("_image") for k in CAMERA_KEYS]
    frames: dict[str, list] = {k: [] for k in CAMERA_KEYS}
    masks = []
    for spec in specs:
        env = KitchenTaskEnv(spec, task, camera_names=[])
        try:
            env.reset_episode(episode)
            v = env.render_views(cams, size, depth=False, segmentation=True)
            label = env.target_label()
        finally:
            env.close()
        for c, k in zip(cams, CAMERA_KEYS):
            frames[k].append(v[c].rgb)
        masks.append(np.stack([v[c].labels == label for c in cams]))
    return {k: np.stack(f) for k, f in frames.items()}, np.stack(masks)


def reset_view_bank(specs, task: str, dino, dim: int = 64, phrase: str = "reset view", size: int = 128,
                    repeat: int = 1) -> FeatureBank:
    """The bank of ``specs``' reset views (each ``repeat`` times: a bank of the paper's size for timing)."""
    if repeat < 1:
        raise ValueError(f"reset_view_bank: repeat must be >= 1, got {repeat}")
    frames, masks = reset_views(specs, task, size)
    frames = {k: np.repeat(f, repeat, 0) for k, f in frames.items()}
    grid = coverage_grid(np.repeat(masks, repeat, 0), PLACEMENT_GRID)
    return build_bank(frames, dino, task, phrase, dim=dim, target_masks=grid)
