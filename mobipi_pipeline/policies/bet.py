"""Behavior Transformer: k-means action bins, a causal transformer over the observation history, bin
classification (focal loss) plus per-bin offset regression, and sampling at inference."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from mobipi_pipeline.policies.base import Policy
from mobipi_pipeline.policies.config import BeTConfig


def kmeans(x: np.ndarray, k: int, seed: int, iters: int = 50) -> np.ndarray:
    """Seeded k-means (k-means++ initialisation, Lloyd iterations) of (N, D) points -> (k, D) centres."""
    rng = np.random.default_rng(seed)
    x = np.asarray(x, np.float64)
    k = min(k, len(np.unique(x, axis=0)))
    centres = [x[rng.integers(len(x))]]
    d2 = ((x - centres[0]) ** 2).sum(1)
    for _ in range(1, k):
        centres.append(x[rng.choice(len(x), p=d2 / d2.sum())] if d2.sum() > 0 else x[rng.integers(len(x))])
        d2 = np.minimum(d2, ((x - centres[-1]) ** 2).sum(1))
    c = np.stack(centres)
    for _ in range(iters):
        lab = ((x[:, None] - c[None]) ** 2).sum(-1).argmin(1)
        new = np.stack([x[lab == j].mean(0) if (lab == j).any() else c[j] for j in range(len(c))])
        if np.allclose(new, c):
            break
        c = new
    return c.astype(np.float32)


class BeTPolicy(Policy):
    algo = "bet"

    def __init__(self, cfg: BeTConfig, task, action_norm, lowdim_norm, centres: np.ndarray | None = None):
        super().__init__(cfg, task, action_norm, lowdim_norm)
        K, A, W = cfg.n_bins, self.action_dim, cfg.width
        self.register_buffer("centres", torch.zeros(K, A) if centres is None else torch.as_tensor(centres))
        self.inp = nn.Linear(self.encoder.out_dim, W)
        self.pos = nn.Parameter(torch.zeros(1, cfg.obs_horizon, W))
        layer = nn.TransformerEncoderLayer(W, cfg.heads, 4 * W, cfg.dropout, batch_first=True, norm_first=True,
                                           activation="gelu")
        self.transformer = nn.TransformerEncoder(layer, cfg.n_layers, enable_nested_tensor=False)
        self.ln = nn.LayerNorm(W)
        self.logits = nn.Linear(W, K)
        self.offsets = nn.Linear(W, K * A)
        nn.init.normal_(self.pos, std=0.02)

    @property
    def train_action_horizon(self) -> int:
        return self.cfg.obs_horizon

    @property
    def action_offset(self) -> int:
        return -(self.cfg.obs_horizon - 1)

    def set_bins(self, normalised_actions: np.ndarray, seed: int) -> None:
        c = kmeans(normalised_actions, self.cfg.n_bins, seed)
        self.centres = torch.as_tensor(np.pad(c, ((0, self.cfg.n_bins - len(c)), (0, 0)), mode="edge"),
                                       device=self.centres.device)

    def _heads(self, feats: torch.Tensor):
        T = feats.shape[1]
        h = self.inp(feats) + self.pos[:, -T:]
        mask = torch.triu(torch.full((T, T), float("-inf"), device=feats.device), diagonal=1)
        h = self.ln(self.transformer(h, mask=mask, is_causal=True))
        B = h.shape[0]
        return self.logits(h), self.offsets(h).view(B, T, self.cfg.n_bins, self.action_dim)

    def loss(self, feats, actions, valid, generator=None):
        a = self.action_norm.normalize(actions)
        logits, offsets = self._heads(feats)
        bins = torch.cdist(a.reshape(-1, a.shape[-1]), self.centres).argmin(-1).view(a.shape[:2])
        v = valid.float()
        ce = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), bins.reshape(-1), reduction="none").view(v.shape)
        pt = torch.exp(-ce)
        focal = ((1 - pt) ** 2 * ce * v).sum() / v.sum().clamp(min=1)
        chosen = offsets.gather(2, bins[..., None, None].expand(-1, -1, 1, self.action_dim)).squeeze(2)
        target = a - self.centres[bins]
        mse = (((chosen - target) ** 2).mean(-1) * v).sum() / v.sum().clamp(min=1)
        loss = focal + self.cfg.offset_loss_weight * mse
        return loss, {"loss": float(loss.detach()), "bin_loss": float(focal.detach()), "offset_loss": float(mse.detach())}

    @torch.no_grad()
    def predict(self, feats, generator=None):
        logits, offsets = self._heads(feats)
        logits, offsets = logits[:, -1], offsets[:, -1]
        probs = torch.softmax(logits / max(self.cfg.temperature, 1e-6), -1)
        b = torch.multinomial(probs.float().cpu(), 1, generator=generator).to(feats.device).squeeze(-1)
        a = self.centres[b] + offsets[torch.arange(len(b), device=feats.device), b]
        return self.action_norm.unnormalize(a.clamp(-1, 1)).clamp(-1, 1)[:, None]
