"""K_obj by placement: is the target where the policy's training views show it?

The reference's K_obj asks only that the target be in view. A pose turned 60-90 degrees away, or standing half
a metre to the side, often still sees it, and DINO's similarity of kitchen fronts stays high there (close_door,
test-3: K_id 0.84 at the training-relative pose, 0.79-0.82 turned +60..90 degrees). The bank's first frames
show the target at one place in the image, so this K_obj compares where the render's label channel puts the
target with where it sits in the demos: the soft intersection-over-union, per base camera, of the target's
coverage of each patch cell against its mean coverage over the bank's first frames, averaged over the cameras
that see the target in the demos. It is 1 for a perfect match and falls towards 0 as the view moves away.
"""

from __future__ import annotations

import torch

# a camera takes part where the target covers at least this fraction of its first frames on average
MIN_BANK_COVERAGE = 0.002


def placement_reference(bank) -> tuple[torch.Tensor, torch.Tensor]:
    """The bank's mean target coverage per camera (cams, g, g) and which cameras take part (cams,) bool."""
    if bank.target_masks is None:
        raise ValueError(f"the feature bank of {bank.task} has no target masks, which K_obj 'placement' needs: "
                         "rebuild it from its demos (mobipi bank build, or re-materialise dino_feature_banks), or "
                         "score with kobj='visible'")
    ref = bank.target_masks.float().mean(0)
    used = ref.mean((-1, -2)) >= MIN_BANK_COVERAGE
    if not bool(used.any()):
        raise ValueError(f"the feature bank of {bank.task}: no base camera sees the target in its first frames")
    return ref, used


def k_place(reference: torch.Tensor, used: torch.Tensor, cover: torch.Tensor) -> torch.Tensor:
    """Candidate coverage (B, cams, g, g) -> (B,) soft IoU with ``reference``, mean over the ``used`` cameras."""
    ref = reference.to(cover.device)[None]
    inter = torch.minimum(cover, ref).sum((-1, -2))
    union = torch.maximum(cover, ref).sum((-1, -2)).clamp(min=1e-6)
    iou = (inter / union)[:, used.to(cover.device)]
    return iou.mean(1)
