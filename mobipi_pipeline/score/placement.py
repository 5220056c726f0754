"""K_obj by placement: is the target where the policy's training views show it?

The reference's K_obj asks only that the target be in view; a pose turned far away, or standing half a metre
to the side, often still sees it while DINO's similarity of kitchen fronts stays high. The bank's first frames
show the target at one place in the image, so this K_obj compares where the render's label channel puts the
target with where it sits in the demos: per bank image, the soft intersection-over-union of the target's
coverage of each grid cell, averaged over the base cameras that see the target in the demos; then, as K_id
does, the mean of the top-k bank images. It is 1 for a perfect match and falls towards 0 as the view moves.
It compares per image, not against the bank's mean mask, which blurs where the demos' fixture states differ
(measurements: ``docs/design/score.md``).
"""

from __future__ import annotations

import torch

from mobipi_pipeline.features.bank import best_view

# a camera takes part where the target covers at least this fraction of its first frames on average
MIN_BANK_COVERAGE = 0.002


def placement_reference(bank) -> tuple[torch.Tensor, torch.Tensor]:
    """The bank's target masks (M, cams, g, g) as floats and which cameras take part (cams,) bool."""
    if bank.target_masks is None:
        raise ValueError(f"the feature bank of {bank.task} has no target masks, which K_obj 'placement' needs: "
                         "rebuild it from its demos (mobipi bank build, or re-materialise dino_feature_banks), or "
                         "score with kobj='visible'")
    masks = bank.target_masks.float()
    used = masks.mean((0, 2, 3)) >= MIN_BANK_COVERAGE
    if not bool(used.any()):
        raise ValueError(f"the feature bank of {bank.task}: no base camera sees the target in its first frames")
    return masks, used


def k_place(masks: torch.Tensor, used: torch.Tensor, cover: torch.Tensor, top_k: int = 5,
            chunk: int = 256, views_per_demo: int = 1) -> torch.Tensor:
    """Candidate coverage (B, cams, g, g) -> (B,): soft IoU with each bank image's ``masks`` (M, cams, g, g),
    mean over the ``used`` cameras, each demo's best view (``views_per_demo`` images each, as in K_id), mean
    of the top-k demos. ``chunk`` candidates at a time keep the (chunk, M, cams, g, g) intermediates small
    (~50 MB for a 100-image bank)."""

    ref = masks.to(cover.device)[None]                                   # (1, M, cams, g, g)
    used = used.to(cover.device)
    out = []
    for i in range(0, len(cover), chunk):
        c = cover[i:i + chunk, None].float()                              # (b, 1, cams, g, g)
        inter = torch.minimum(c, ref).sum((-1, -2))
        union = torch.maximum(c, ref).sum((-1, -2)).clamp(min=1e-6)
        iou = best_view((inter / union)[..., used].mean(-1), views_per_demo)  # (b, demos)
        out.append(iou.topk(min(top_k, iou.shape[1]), dim=1).values.mean(1))
    return torch.cat(out) if out else cover.new_zeros(0)
