"""Dense DINO patch descriptors of RGB images (B, H, W, 3) uint8 -> (B, P, D) float, batched, bf16 on CUDA."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
INPUT_SIZE = 224


class DenseDino:
    """Wraps a ``Dinov2Model``: ``patches(images)`` -> (B, 256, 384) last-layer patch tokens (CLS dropped),
    ``cls(images)`` -> (B, 384)."""

    def __init__(self, model, device: str | None = None, batch_size: int | None = None,
                 torch_compile: bool = False):
        """``batch_size``: images per forward pass (default 256 on CUDA, 64 on the CPU).

        ``torch_compile``: run the model through ``torch.compile`` (inductor, batch dimension dynamic, so the varying
        number of views that pass the cheap checks does not recompile). The first call then compiles (tens of
        seconds); ``benchmarks/search_speed.py`` times it beside the eager model and prints their difference.
        Off by default: not measured on the GPU yet.
        """
        self.device = device or ("cuda" if torch.cuda.is_available() else "cpu")
        self.dtype = torch.bfloat16 if self.device == "cuda" else torch.float32
        self.model = model.to(self.device, self.dtype).eval()
        self._forward = torch.compile(self.model, dynamic=True) if torch_compile else self.model
        self.batch_size = batch_size or (256 if self.device == "cuda" else 64)
        self.mean = torch.tensor(IMAGENET_MEAN, device=self.device).view(1, 3, 1, 1)
        self.std = torch.tensor(IMAGENET_STD, device=self.device).view(1, 3, 1, 1)

    def _prep(self, images) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(images) if not torch.is_tensor(images) else images, device=self.device)
        if x.dtype == torch.uint8:
            x = x.float() / 255.0
        x = x.permute(0, 3, 1, 2).float()
        if x.shape[-1] != INPUT_SIZE or x.shape[-2] != INPUT_SIZE:
            x = F.interpolate(x, size=(INPUT_SIZE, INPUT_SIZE), mode="bilinear", align_corners=False, antialias=True)
        return ((x - self.mean) / self.std).to(self.dtype)

    @torch.no_grad()
    def tokens(self, images) -> torch.Tensor:
        out = []
        for i in range(0, len(images), self.batch_size):
            out.append(self._forward(pixel_values=self._prep(images[i:i + self.batch_size])).last_hidden_state.float())
        return torch.cat(out)

    def patches(self, images) -> torch.Tensor:
        return self.tokens(images)[:, 1:]

    def cls(self, images) -> torch.Tensor:
        return self.tokens(images)[:, 0]
