"""ResNet-18-style image encoder with spatial-softmax keypoints, one per camera, plus the low-dim input.

GroupNorm instead of BatchNorm (batch statistics do not survive small batches and EMA). Images enter as uint8
(B, H, W, 3). In training, the config's ``augment`` names what is applied per sample: "shift" (DrQ's padded
random shift), "crop" (a random crop; otherwise, and always in eval mode, the centre crop) and "color" (random
brightness, contrast, saturation and per-channel gains: the scenes' floors, walls and lights differ in colour).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from mobipi_pipeline.policies.config import EncoderConfig


def _norm(c: int) -> nn.GroupNorm:
    return nn.GroupNorm(max(1, min(8, c // 4)), c)


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.n1 = _norm(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.n2 = _norm(cout)
        self.skip = None
        if stride != 1 or cin != cout:
            self.skip = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), _norm(cout))

    def forward(self, x):
        y = F.relu(self.n1(self.conv1(x)))
        y = self.n2(self.conv2(y))
        return F.relu(y + (x if self.skip is None else self.skip(x)))


class SpatialSoftmax(nn.Module):
    """Expected (x, y) image coordinates of ``k`` learned keypoint heatmaps: (B, C, H, W) -> (B, 2k)."""

    def __init__(self, cin: int, k: int):
        super().__init__()
        self.proj = nn.Conv2d(cin, k, 1)

    def forward(self, x):
        h = self.proj(x)
        B, K, H, W = h.shape
        p = torch.softmax(h.reshape(B, K, H * W), dim=-1).reshape(B, K, H, W)
        ys = torch.linspace(-1, 1, H, device=x.device, dtype=p.dtype)
        xs = torch.linspace(-1, 1, W, device=x.device, dtype=p.dtype)
        ex = (p.sum(2) * xs).sum(-1)
        ey = (p.sum(3) * ys).sum(-1)
        return torch.stack([ex, ey], -1).reshape(B, 2 * K)


class ResNetEncoder(nn.Module):
    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        w = cfg.width
        self.stem = nn.Sequential(nn.Conv2d(3, w, 7, 2, 3, bias=False), _norm(w), nn.ReLU(), nn.MaxPool2d(3, 2, 1))
        layers, cin = [], w
        for i, n in enumerate(cfg.blocks):
            cout = w * 2 ** i
            for j in range(n):
                layers.append(BasicBlock(cin, cout, 2 if (j == 0 and i > 0) else 1))
                cin = cout
        self.layers = nn.Sequential(*layers)
        self.pool = SpatialSoftmax(cin, cfg.keypoints)
        self.out = nn.Linear(2 * cfg.keypoints, cfg.feature_dim)

    def forward(self, x):
        return self.out(self.pool(self.layers(self.stem(x))))


def shift_images(images: torch.Tensor, pad: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """DrQ's random shift: (N, H, W, 3) uint8 padded by ``pad`` edge pixels on each side, then cropped back to
    H x W at a random offset per image (a shift of up to ``pad`` pixels either way)."""
    if pad <= 0:
        return images
    N, H, W, _ = images.shape
    x = F.pad(images.permute(0, 3, 1, 2).float(), (pad, pad, pad, pad), mode="replicate")
    tops = torch.randint(0, 2 * pad + 1, (N,), device=images.device, generator=generator)
    lefts = torch.randint(0, 2 * pad + 1, (N,), device=images.device, generator=generator)
    n = torch.arange(N, device=images.device)[:, None, None]
    rows = (tops[:, None] + torch.arange(H, device=images.device))[:, :, None]
    cols = (lefts[:, None] + torch.arange(W, device=images.device))[:, None, :]
    return x.permute(0, 2, 3, 1)[n, rows, cols].to(torch.uint8)


def crop_images(images: torch.Tensor, crop: int, train: bool, generator: torch.Generator | None = None) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, 3, crop, crop) float in [-1, 1]; random crop per image when ``train``."""
    N, H, W, _ = images.shape
    crop = min(crop, H, W)
    if train:
        tops = torch.randint(0, H - crop + 1, (N,), device=images.device, generator=generator)
        lefts = torch.randint(0, W - crop + 1, (N,), device=images.device, generator=generator)
        ar = torch.arange(crop, device=images.device)
        n = torch.arange(N, device=images.device)[:, None, None]
        images = images[n, (tops[:, None] + ar)[:, :, None], (lefts[:, None] + ar)[:, None, :]]
    else:
        top, left = (H - crop) // 2, (W - crop) // 2
        images = images[:, top:top + crop, left:left + crop]
    return images.permute(0, 3, 1, 2).float().div(127.5).sub(1.0)


def jitter_colors(x: torch.Tensor, strength: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """(N, 3, H, W) in [-1, 1] -> the same with per-image colour changes of relative size ``strength``:
    brightness and contrast and saturation factors in [1 - s, 1 + s], per-channel gains in [1 - s/3, 1 + s/3]."""
    if strength <= 0:
        return x
    N = x.shape[0]

    def factor(*shape, s=strength):
        return 1.0 + s * (2.0 * torch.rand((N, *shape), device=x.device, generator=generator) - 1.0)

    y = (x + 1.0) * 0.5
    y = y * factor(1, 1, 1)                                                   # brightness
    y = (y - y.mean(dim=(1, 2, 3), keepdim=True)) * factor(1, 1, 1) + y.mean(dim=(1, 2, 3), keepdim=True)
    grey = (0.299 * y[:, 0:1] + 0.587 * y[:, 1:2] + 0.114 * y[:, 2:3])
    y = grey + (y - grey) * factor(1, 1, 1)                                   # saturation
    y = y * factor(3, 1, 1, s=strength / 3)                                   # white balance
    return y.clamp(0.0, 1.0) * 2.0 - 1.0


class ObservationEncoder(nn.Module):
    """Frames -> features: concat(per-camera ResNet features, normalised low-dim). Output dim ``out_dim``."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.cfg = cfg
        self.cams = nn.ModuleDict({c: ResNetEncoder(cfg) for c in cfg.cameras})
        self.out_dim = cfg.feature_dim * len(cfg.cameras) + cfg.lowdim_dim

    def forward(self, images: dict[str, torch.Tensor], lowdim: torch.Tensor, generator=None) -> torch.Tensor:
        """images[c]: (N, H, W, 3) uint8; lowdim: (N, lowdim_dim) normalised -> (N, out_dim)."""
        feats = []
        for c, enc in self.cams.items():
            img = images[c]
            if img.shape[1] != self.cfg.image_size:
                img = resize_uint8(img, self.cfg.image_size)
            aug = self.cfg.augment if self.training else ()
            if "shift" in aug:
                img = shift_images(img, self.cfg.shift_pad, generator)
            x = crop_images(img, self.cfg.crop_size, "crop" in aug, generator)
            if "color" in aug:
                x = jitter_colors(x, self.cfg.color_jitter, generator)
            feats.append(enc(x))
        feats.append(lowdim)
        return torch.cat(feats, -1)


def resize_uint8(images: torch.Tensor, size: int) -> torch.Tensor:
    x = images.permute(0, 3, 1, 2).float()
    x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    return x.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1)
