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
    """SSIM of images [..., H, W, C] in [0, 1] (mean over the batch), differentiable. The five local moments
    come from one separable Gaussian blur of [x, y, x^2, y^2, xy] (a row pass and a column pass, 2 x 11 taps a
    pixel instead of 121; with zero padding the same sums as the 11 x 11 window, to rounding)."""
    x = a.reshape(-1, *a.shape[-3:]).permute(0, 3, 1, 2)
    y = b.reshape(-1, *b.shape[-3:]).permute(0, 3, 1, 2)
    C = x.shape[1]
    mu_x, mu_y, xx, yy, xy = _blur(torch.cat([x, y, x * x, y * y, x * y], 1)).split(C, 1)
    sxx, syy, sxy = xx - mu_x**2, yy - mu_y**2, xy - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    m = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x**2 + mu_y**2 + c1) * (sxx + syy + c2))
    return m.mean()


def _blur(z: torch.Tensor, size: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """(N, C, H, W) -> the same, each channel convolved with the normalised Gaussian (``_window``'s 1-D factor),
    zero padding."""
    g = torch.exp(-((torch.arange(size, dtype=z.dtype, device=z.device) - size // 2) ** 2) / (2 * sigma**2))
    g = g / g.sum()
    C, r = z.shape[1], size // 2
    z = F.conv2d(z, g.view(1, 1, 1, size).expand(C, 1, 1, size), padding=(0, r), groups=C)
    return F.conv2d(z, g.view(1, 1, size, 1).expand(C, 1, size, 1), padding=(r, 0), groups=C)
