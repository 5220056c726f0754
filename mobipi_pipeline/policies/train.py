"""Training loop shared by both policies: images on the training device as uint8, random crops, AdamW with a
warm-up + cosine schedule, EMA (diffusers ``EMAModel``) whose weights are the ones saved, a loss callback per
step (the asset and the command line send it to MLflow) and a progress bar."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch

from mobipi_pipeline.policies.checkpoint import build_policy
from mobipi_pipeline.policies.config import PolicyConfig
from mobipi_pipeline.policies.data import TrainingData, WindowSampler
from mobipi_pipeline.policies.normalizer import Normalizer


@dataclass
class TrainResult:
    policy: object
    losses: list[float] = field(default_factory=list)
    seconds: float = 0.0
    steps_per_second: float = 0.0
    device: str = "cpu"

    def summary(self) -> dict:
        k = max(1, len(self.losses) // 20)
        return {"steps": len(self.losses), "seconds": round(self.seconds, 2),
                "steps_per_second": round(self.steps_per_second, 2), "device": self.device,
                "loss_first": float(np.mean(self.losses[:k])), "loss_last": float(np.mean(self.losses[-k:]))}


def pick_device(device: str | None = None) -> torch.device:
    if device in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def train_policy(cfg: PolicyConfig, data: TrainingData, device: str | None = None,
                 on_step: Callable[[int, dict], None] | None = None, progress: bool = True) -> TrainResult:
    from diffusers.training_utils import EMAModel
    from tqdm import tqdm

    dev = pick_device(device)
    tc = cfg.train
    torch.manual_seed(tc.seed)
    policy = build_policy(cfg, data.task, Normalizer.fit(data.actions), Normalizer.fit(data.lowdim)).to(dev)
    if policy.algo == "bet":
        policy.set_bins(policy.action_norm.normalize(torch.as_tensor(data.actions)).numpy(), tc.seed)
    images = {c: torch.as_tensor(data.images[c]).to(dev) for c in cfg.encoder.cameras}
    lowdim = torch.as_tensor(data.lowdim).to(dev)
    actions = torch.as_tensor(data.actions).to(dev)
    sampler = WindowSampler(data, cfg.obs_horizon, policy.train_action_horizon, policy.action_offset, dev, tc.seed)
    gen = torch.Generator(device=dev)
    gen.manual_seed(tc.seed + 1)
    opt = torch.optim.AdamW(policy.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)

    def lr_at(step):
        if step < tc.warmup_steps:
            return (step + 1) / tc.warmup_steps
        p = (step - tc.warmup_steps) / max(1, tc.steps - tc.warmup_steps)
        return 0.5 * (1 + math.cos(math.pi * min(p, 1.0)))

    sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_at)
    ema = EMAModel(policy.parameters(), power=getattr(cfg, "ema_power", 0.75), use_ema_warmup=True) \
        if policy.algo == "diffusion" else None
    use_amp = dev.type == "cuda"
    if use_amp:
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    result = TrainResult(policy=policy, device=str(dev))
    policy.train()
    t0 = time.perf_counter()
    bar = tqdm(range(tc.steps), desc=f"train {cfg.algo} {data.task}", unit="step", disable=not progress)
    for step in bar:
        o_idx, a_idx, valid = sampler.sample(tc.batch_size)
        B, To = o_idx.shape
        flat = o_idx.reshape(-1)
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=use_amp):
            feats = policy.encode({c: images[c][flat] for c in images}, lowdim[flat], gen).view(B, To, -1)
        feats = feats.float()
        loss, metrics = policy.loss(feats, actions[a_idx], valid, gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()
        sched.step()
        if ema is not None:
            ema.step(policy.parameters())
        result.losses.append(metrics["loss"])
        if on_step is not None and step % tc.log_every == 0:
            on_step(step, {**metrics, "lr": sched.get_last_lr()[0]})
        if step % 50 == 0:
            bar.set_postfix(loss=f"{metrics['loss']:.4f}")
    bar.close()
    if dev.type == "cuda":
        torch.cuda.synchronize()
    result.seconds = time.perf_counter() - t0
    result.steps_per_second = tc.steps / max(result.seconds, 1e-9)
    if ema is not None:
        ema.copy_to(policy.parameters())
    policy.eval()
    return result
