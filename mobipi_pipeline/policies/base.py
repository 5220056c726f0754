"""What every policy shares: the observation encoder, the normalisers, and the encode/predict interface.

Shapes: ``encode`` takes images ``{camera: (N, H, W, 3) uint8}`` and raw low-dim ``(N, 15)`` and returns
features ``(N, D)``; ``predict`` takes features ``(B, obs_horizon, D)`` and returns actions
``(B, action_horizon, A)`` in the env's units (OSC deltas and gripper, each in [-1, 1]; A = 7, or 10 with the
base controller's forward / side / turn inputs for mobile policies).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from mobipi_pipeline.policies.config import PolicyConfig
from mobipi_pipeline.policies.encoder import ObservationEncoder
from mobipi_pipeline.policies.normalizer import Normalizer


class Policy(nn.Module):
    algo: str = ""
    # its low-dim inputs take the quaternion on the reset's hemisphere (sim.geometry.hemisphere_quat); False
    # only for a loaded checkpoint of a format trained on the recorded signs
    hemisphere_quat: bool = True

    def __init__(self, cfg: PolicyConfig, task: str, action_norm: Normalizer, lowdim_norm: Normalizer):
        super().__init__()
        self.cfg = cfg
        self.task = task
        self.action_norm = action_norm
        self.lowdim_norm = lowdim_norm
        self.encoder = ObservationEncoder(cfg.encoder)
        self.action_dim = int(np.asarray(action_norm.low).size)  # 7 (arm) or 10 (arm + base, bc_with_nav)

    @property
    def obs_horizon(self) -> int:
        return self.cfg.obs_horizon

    @property
    def action_horizon(self) -> int:
        return self.cfg.action_horizon

    @property
    def n_action_steps(self) -> int:
        return getattr(self.cfg, "n_action_steps", self.cfg.action_horizon)

    @property
    def cameras(self) -> tuple[str, ...]:
        return self.cfg.encoder.cameras

    def encode(self, images: dict[str, torch.Tensor], lowdim: torch.Tensor, generator=None) -> torch.Tensor:
        return self.encoder(images, self.lowdim_norm.normalize(lowdim), generator)

    def loss(self, feats: torch.Tensor, actions: torch.Tensor, valid: torch.Tensor,
             generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        """feats (B, To, D); actions (B, Ta, 7) raw; valid (B, Ta) bool -> loss, metrics."""
        raise NotImplementedError

    @torch.no_grad()
    def predict(self, feats: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        raise NotImplementedError

    # which window of actions a training sample covers, relative to the current frame
    action_offset: int = 0
    train_action_horizon: int = 1
