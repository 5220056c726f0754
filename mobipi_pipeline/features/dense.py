"""Dense DINO patch descriptors of RGB images (B, H, W, 3) uint8 -> (B, P, D) float, batched, bf16 on CUDA.

Images are resized to the DINO input side (224 px by default: 16 x 16 patches of ViT-S/14). A smaller side
(``input_size``, a multiple of 14) gives fewer patches and a much cheaper forward pass; a feature bank records
the side it was built at and its scorer asks for the same one (``tokens(images, input_size=...)``)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
INPUT_SIZE = 224
PATCH_SIZE = 14


def check_input_size(input_size, what: str = "DINO input size") -> int:
    """``input_size`` as an int, or a ValueError naming it unless it is a positive multiple of the patch side."""
    if isinstance(input_size, bool) or not isinstance(input_size, (int, np.integer)) or input_size <= 0 \
            or input_size % PATCH_SIZE:
        raise ValueError(f"{what} must be a positive multiple of {PATCH_SIZE} px (ViT-S/14 patches), "
                         f"got {input_size!r}")
    return int(input_size)


class DenseDino:
    """Wraps a ``Dinov2Model``: ``patches(images)`` -> (B, 256, 384) last-layer patch tokens (CLS dropped),
    ``cls(images)`` -> (B, 384)."""

    def __init__(self, model, device: str | None = None, batch_size: int | None = None,
                 torch_compile: bool = False, input_size: int = INPUT_SIZE, dtype: torch.dtype | None = None):
        """``input_size``: the side images are resized to before the model (a multiple of 14; default 224).

        ``batch_size``: images per forward pass (default 256 on CUDA, 64 on the CPU).

        ``torch_compile``: run the model through ``torch.compile`` (inductor, batch dimension dynamic, so the varying
        number of views that pass the cheap checks does not recompile). The first call then compiles (tens of
        seconds); ``benchmarks/search_speed.py`` times it beside the eager model and prints their difference.
        Off by default: on an H200 it was 54 against 66 ms for 1,024 views, but +4 % in the whole scorer, and the
        compile costs ~40 s a process (``docs/design/score.md``).

        ``dtype``: the model's precision (default bfloat16 on CUDA, float32 on the CPU).
        """
        self.device = device or ("cuda" if torch.cuda.is_available() else "cpu")
        self.dtype = dtype or (torch.bfloat16 if self.device == "cuda" else torch.float32)
        self.model = model.to(self.device, self.dtype).eval()
        self._forward = torch.compile(self.model, dynamic=True) if torch_compile else self.model
        self.batch_size = batch_size or (256 if self.device == "cuda" else 64)
        self.input_size = check_input_size(input_size)
        self.mean = torch.tensor(IMAGENET_MEAN, device=self.device).view(1, 3, 1, 1)
        self.std = torch.tensor(IMAGENET_STD, device=self.device).view(1, 3, 1, 1)

    def _prep(self, images, size: int) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(images) if not torch.is_tensor(images) else images, device=self.device)
        if x.dtype == torch.uint8:
            x = x.float() / 255.0
        x = x.permute(0, 3, 1, 2).float()
        if x.shape[-1] != size or x.shape[-2] != size:
            x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
        return ((x - self.mean) / self.std).to(self.dtype)

    @torch.no_grad()
    def tokens(self, images, input_size: int | None = None) -> torch.Tensor:
        """(B, 1 + P, D): CLS first, then the (input_size / 14)^2 patch tokens; ``input_size`` defaults to this
        model's."""
        size = self.input_size if input_size is None else check_input_size(input_size)
        out = []
        for i in range(0, len(images), self.batch_size):
            x = self._prep(images[i:i + self.batch_size], size)
            out.append(self._forward(pixel_values=x).last_hidden_state.float())
        return torch.cat(out)

    def patches(self, images, input_size: int | None = None) -> torch.Tensor:
        return self.tokens(images, input_size)[:, 1:]

    def cls(self, images, input_size: int | None = None) -> torch.Tensor:
        return self.tokens(images, input_size)[:, 0]
