"""1-D temporal conv U-Net conditioned by FiLM on (diffusion-step embedding, observation features)."""

from __future__ import annotations

import math

import torch
from torch import nn


def _groups(c: int) -> int:
    return math.gcd(8, c)


class StepEmbedding(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.Mish(), nn.Linear(4 * dim, dim))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freq = torch.exp(-math.log(10000) * torch.arange(half, device=t.device, dtype=torch.float32) / max(half - 1, 1))
        e = t.float()[:, None] * freq[None]
        return self.mlp(torch.cat([e.sin(), e.cos()], -1))


class ConvBlock(nn.Sequential):
    def __init__(self, cin: int, cout: int, k: int):
        super().__init__(nn.Conv1d(cin, cout, k, padding=k // 2), nn.GroupNorm(_groups(cout), cout), nn.Mish())


class CondResBlock(nn.Module):
    def __init__(self, cin: int, cout: int, cond_dim: int, k: int):
        super().__init__()
        self.b1, self.b2 = ConvBlock(cin, cout, k), ConvBlock(cout, cout, k)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * cout))
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x, cond):
        h = self.b1(x)
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        h = self.b2(h * scale + bias)
        return h + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """x (B, T, A), step (B,), cond (B, C) -> (B, T, A). T must be divisible by 2^(len(down_dims) - 1)."""

    def __init__(self, action_dim: int, cond_dim: int, down_dims=(256, 512, 1024), kernel_size: int = 5,
                 step_dim: int = 128):
        super().__init__()
        self.step = StepEmbedding(step_dim)
        c = step_dim + cond_dim
        dims = [action_dim, *down_dims]
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
            last = i == len(down_dims) - 1
            self.down.append(nn.ModuleList([CondResBlock(a, b, c, kernel_size), CondResBlock(b, b, c, kernel_size),
                                            nn.Conv1d(b, b, 3, 2, 1) if not last else nn.Identity()]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([CondResBlock(mid, mid, c, kernel_size), CondResBlock(mid, mid, c, kernel_size)])
        self.up = nn.ModuleList()
        rev = list(reversed(down_dims))
        for a, b in zip(rev[:-1], rev[1:]):
            self.up.append(nn.ModuleList([CondResBlock(2 * a, b, c, kernel_size), CondResBlock(b, b, c, kernel_size),
                                          nn.ConvTranspose1d(b, b, 4, 2, 1)]))
        self.final = nn.Sequential(ConvBlock(down_dims[0], down_dims[0], kernel_size), nn.Conv1d(down_dims[0], action_dim, 1))

    def forward(self, x, step, cond):
        g = torch.cat([self.step(step), cond], -1)
        h = x.transpose(1, 2)
        skips = []
        for r1, r2, down in self.down:
            h = r2(r1(h, g), g)
            skips.append(h)
            h = down(h)
        for r in self.mid:
            h = r(h, g)
        for r1, r2, up in self.up:
            h = torch.cat([h, skips.pop()], 1)
            h = up(r2(r1(h, g), g))
        return self.final(h).transpose(1, 2)
