"""Image quality metrics (torch): PSNR and SSIM (11x11 Gaussian window, sigma 1.5)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    mse = torch.mean((a - b) ** 2).clamp(min=1e-12)
    return float(10 * torch.log10(1.0 / mse))


def _window(size: int = 11, sigma: float = 1.5, channels: int = 3, dtype=torch.float32, device="cpu") -> torch.Tensor:
    g = torch.exp(-((torch.arange(size, dtype=dtype, device=device) - size // 2) ** 2) / (2 * sigma**2))
    g = g / g.sum()
    return (g[:, None] @ g[None, :]).expand(channels, 1, size, size).contiguous()


def ssim(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """SSIM of images [..., H, W, C] in [0, 1] (mean over the batch), differentiable."""
    x = a.reshape(-1, *a.shape[-3:]).permute(0, 3, 1, 2)
    y = b.reshape(-1, *b.shape[-3:]).permute(0, 3, 1, 2)
    C = x.shape[1]
    w = _window(channels=C, dtype=x.dtype, device=x.device)
    mu_x = F.conv2d(x, w, padding=5, groups=C)
    mu_y = F.conv2d(y, w, padding=5, groups=C)
    sxx = F.conv2d(x * x, w, padding=5, groups=C) - mu_x**2
    syy = F.conv2d(y * y, w, padding=5, groups=C) - mu_y**2
    sxy = F.conv2d(x * y, w, padding=5, groups=C) - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    m = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x**2 + mu_y**2 + c1) * (sxx + syy + c2))
    return m.mean()
