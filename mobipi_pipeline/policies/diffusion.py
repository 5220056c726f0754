"""Diffusion Policy: observation horizon 2, a 16-step action chunk denoised by a 1-D conv U-Net; DDPM training
(100 steps, ``diffusers`` schedulers), DDPM-100 or DDIM inference. EMA weights are kept by the trainer."""

from __future__ import annotations

import torch
from torch.nn import functional as F

from mobipi_pipeline.policies.base import Policy
from mobipi_pipeline.policies.config import DiffusionConfig
from mobipi_pipeline.policies.unet1d import ConditionalUnet1D


def make_scheduler(kind: str, train_timesteps: int):
    from diffusers import DDIMScheduler, DDPMScheduler

    cls = {"ddpm": DDPMScheduler, "ddim": DDIMScheduler}[kind]
    return cls(num_train_timesteps=train_timesteps, beta_schedule="squaredcos_cap_v2", clip_sample=True,
               prediction_type="epsilon")


class DiffusionPolicy(Policy):
    algo = "diffusion"

    def __init__(self, cfg: DiffusionConfig, task, action_norm, lowdim_norm):
        super().__init__(cfg, task, action_norm, lowdim_norm)
        if cfg.action_horizon % (2 ** (len(cfg.down_dims) - 1)):
            raise ValueError(f"action_horizon {cfg.action_horizon} must be divisible by 2^{len(cfg.down_dims) - 1}")
        self.unet = ConditionalUnet1D(self.action_dim, cfg.obs_horizon * self.encoder.out_dim, cfg.down_dims,
                                      cfg.kernel_size, cfg.diffusion_embed_dim)
        self.train_scheduler = make_scheduler("ddpm", cfg.train_timesteps)
        self.inference = cfg.inference

    @property
    def train_action_horizon(self) -> int:
        return self.cfg.action_horizon

    def loss(self, feats, actions, valid, generator=None):
        a = self.action_norm.normalize(actions)
        B = a.shape[0]
        noise = torch.randn(a.shape, generator=generator, device=a.device)
        t = torch.randint(0, self.cfg.train_timesteps, (B,), device=a.device, generator=generator)
        noisy = self.train_scheduler.add_noise(a, noise, t)
        pred = self.unet(noisy, t, feats.reshape(B, -1))
        loss = F.mse_loss(pred, noise)
        return loss, {"loss": float(loss.detach())}

    @torch.no_grad()
    def predict(self, feats, generator=None):
        B = feats.shape[0]
        cond = feats.reshape(B, -1)
        sched = make_scheduler(self.inference, self.cfg.train_timesteps)
        sched.set_timesteps(self.cfg.train_timesteps if self.inference == "ddpm" else self.cfg.inference_steps)
        x = torch.randn((B, self.cfg.action_horizon, self.action_dim), generator=generator).to(feats.device)
        for t in sched.timesteps:
            eps = self.unet(x, t.expand(B).to(feats.device), cond)
            x = sched.step(eps, t, x, generator=generator).prev_sample
        return self.action_norm.unnormalize(x.clamp(-1, 1)).clamp(-1, 1)
