"""Typed policy configs and the size presets a profile picks (``tiny`` for tests and smoke, ``small``, ``paper``).

Observation spec shared by both algorithms: the base cameras' RGB images (random crop during training, centre
crop at inference) and low-dim proprioception in the base frame (end-effector position and quaternion,
gripper fingers) plus a task condition (the stove's chosen knob, one-hot; empty for other tasks).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from mobipi_pipeline.errors import InputError, unknown_choice

ALGOS = ("bet", "diffusion")
LOWDIM_KEYS = ("robot0_eef_pos_base", "robot0_eef_quat_base", "robot0_gripper_qpos")
ACTION_DIM = 7


@dataclass(frozen=True)
class EncoderConfig:
    cameras: tuple[str, ...] = ("agentview_left", "agentview_right")
    image_size: int = 128          # images are resized to this side if the dataset differs
    crop_size: int = 116           # random crop (train) / centre crop (inference)
    width: int = 64                # channels of the first ResNet stage (ResNet-18: 64)
    blocks: tuple[int, ...] = (2, 2, 2, 2)
    keypoints: int = 32            # spatial-softmax keypoints per camera
    feature_dim: int = 64          # per-camera feature after the keypoint projection
    lowdim_dim: int = 9 + 6        # proprioception (9) + stove knob one-hot (6)
    color_jitter: float = 0.0      # training-time colour augmentation strength (0 = off; see encoder.jitter_colors)


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 5_000
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 1e-6
    warmup_steps: int = 200
    seed: int = 0
    log_every: int = 1


@dataclass(frozen=True)
class BeTConfig:
    encoder: EncoderConfig = EncoderConfig()
    train: TrainConfig = TrainConfig()
    obs_horizon: int = 10          # frame stack
    action_horizon: int = 1        # actions returned per call (BeT predicts the current step)
    n_bins: int = 64               # k-means action bins
    n_layers: int = 6
    width: int = 512
    heads: int = 8
    dropout: float = 0.1
    offset_loss_weight: float = 10.0
    temperature: float = 1.0       # softmax temperature when sampling a bin
    algo: str = "bet"


@dataclass(frozen=True)
class DiffusionConfig:
    encoder: EncoderConfig = EncoderConfig()
    train: TrainConfig = TrainConfig()
    obs_horizon: int = 2
    action_horizon: int = 16       # predicted chunk
    n_action_steps: int = 8        # executed before re-planning
    down_dims: tuple[int, ...] = (256, 512, 1024)
    kernel_size: int = 5
    diffusion_embed_dim: int = 128
    train_timesteps: int = 100
    inference: str = "ddim"        # "ddpm" (100 steps) or "ddim"
    inference_steps: int = 10      # DDIM steps
    ema_power: float = 0.75
    algo: str = "diffusion"


PolicyConfig = BeTConfig | DiffusionConfig


def _tiny_encoder(**kw) -> EncoderConfig:
    return EncoderConfig(image_size=48, crop_size=44, width=8, blocks=(1, 1, 1, 1), keypoints=8, feature_dim=16, **kw)


PRESETS: dict[str, dict[str, PolicyConfig]] = {
    "tiny": {
        "bet": BeTConfig(encoder=_tiny_encoder(), train=TrainConfig(steps=200, batch_size=16, lr=1e-3, warmup_steps=10),
                         obs_horizon=3, n_bins=8, n_layers=2, width=64, heads=2, dropout=0.0),
        "diffusion": DiffusionConfig(encoder=_tiny_encoder(), train=TrainConfig(steps=200, batch_size=16, lr=1e-3,
                                                                                 warmup_steps=10),
                                     action_horizon=8, n_action_steps=4, down_dims=(32, 64), diffusion_embed_dim=32,
                                     inference_steps=5),
    },
    "small": {
        "bet": BeTConfig(encoder=EncoderConfig(width=32), train=TrainConfig(steps=5_000, batch_size=64, lr=3e-4),
                         obs_horizon=10, n_bins=32, n_layers=4, width=256, heads=4),
        "diffusion": DiffusionConfig(encoder=EncoderConfig(width=32), train=TrainConfig(steps=5_000, batch_size=64,
                                                                                         lr=3e-4),
                                     down_dims=(128, 256, 512)),
    },
    "paper": {"bet": BeTConfig(train=TrainConfig(steps=100_000)), "diffusion": DiffusionConfig(train=TrainConfig(steps=100_000))},
}


def preset(algo: str, size: str) -> PolicyConfig:
    if algo not in ALGOS:
        raise unknown_choice("policy algorithm", algo, ALGOS)
    if size not in PRESETS:
        raise unknown_choice("policy size preset", size, PRESETS)
    return PRESETS[size][algo]


def with_steps(cfg: PolicyConfig, steps: int | None) -> PolicyConfig:
    if steps is None:
        return cfg
    if steps < 1:
        raise InputError(f"--steps must be at least 1, got {steps}")
    return dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, steps=int(steps)))


def config_to_dict(cfg: PolicyConfig) -> dict:
    return dataclasses.asdict(cfg)


def _tuplify(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def config_from_dict(d: dict) -> PolicyConfig:
    d = dict(d)
    algo = d.get("algo")
    cls = {"bet": BeTConfig, "diffusion": DiffusionConfig}.get(algo)
    if cls is None:
        raise InputError(f"policy config names unknown algorithm {algo!r}")
    enc = EncoderConfig(**_tuplify(d.pop("encoder")))
    train = TrainConfig(**d.pop("train"))
    return cls(encoder=enc, train=train, **_tuplify(d))


__all__ = ["ALGOS", "ACTION_DIM", "LOWDIM_KEYS", "EncoderConfig", "TrainConfig", "BeTConfig", "DiffusionConfig",
           "PolicyConfig", "preset", "with_steps", "config_to_dict", "config_from_dict"]
