"""Typed policy configs and the size presets a profile picks (``tiny`` for tests and smoke, ``small``, ``paper``).

Observation spec shared by both algorithms: the base cameras' RGB images (training-time augmentations by name,
``AUGMENTATIONS``; centre crop at inference) and low-dim proprioception in the base frame (end-effector position and quaternion,
gripper fingers) plus a task condition (the stove's chosen knob, one-hot; empty for other tasks).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from mobipi_pipeline.errors import InputError, unknown_choice

ALGOS = ("bet", "diffusion")
LOWDIM_KEYS = ("robot0_eef_pos_base", "robot0_eef_quat_base", "robot0_gripper_qpos")
ACTION_DIM = 7


AUGMENTATIONS = {
    "crop": "random crop of crop_size px (robomimic's crop randomizer); centre crop at inference",
    "shift": "pad by shift_pad px (edge pixels) and crop back at a random offset (DrQ's random shift)",
    "color": "random brightness, contrast, saturation and per-channel gains of relative size color_jitter",
}


@dataclass(frozen=True)
class EncoderConfig:
    cameras: tuple[str, ...] = ("agentview_left", "agentview_right")
    image_size: int = 128          # images are resized to this side if the dataset differs
    crop_size: int = 116           # the side the encoder sees: random crop with "crop", else the centre crop
    width: int = 64                # channels of the first ResNet stage (ResNet-18: 64)
    blocks: tuple[int, ...] = (2, 2, 2, 2)
    keypoints: int = 32            # spatial-softmax keypoints per camera
    feature_dim: int = 64          # per-camera feature after the keypoint projection
    lowdim_dim: int = 9 + 6        # proprioception (9) + stove knob one-hot (6)
    color_jitter: float = 0.0      # strength of "color" (see encoder.jitter_colors)
    augment: tuple[str, ...] = ("crop",)  # training-time image augmentations, applied in AUGMENTATIONS' order
    shift_pad: int = 4             # pixels of "shift" on each side

    def __post_init__(self):
        bad = [a for a in self.augment if a not in AUGMENTATIONS]
        if bad:
            raise unknown_choice("image augmentation", bad[0], AUGMENTATIONS)
        if not 0 < self.crop_size <= self.image_size:
            raise InputError(f"crop size {self.crop_size} must be between 1 and the image side {self.image_size} px")
        if self.shift_pad < 0 or self.shift_pad >= self.image_size // 2:
            raise InputError(f"shift_pad {self.shift_pad} must be between 0 and {self.image_size // 2 - 1} px "
                             f"(half the image side {self.image_size})")
        if "color" in self.augment and not self.color_jitter > 0:
            raise InputError(f"augmentation 'color' needs color_jitter > 0, got {self.color_jitter}")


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


# small and paper policies: random crop plus DrQ's random shift, and a mild colour jitter (the test kitchens'
# floors, walls and lights are colours no training kitchen has)
_ROBUST = dict(augment=("crop", "shift", "color"), color_jitter=0.1)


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
        "bet": BeTConfig(encoder=EncoderConfig(width=32, **_ROBUST), train=TrainConfig(steps=5_000, batch_size=64, lr=3e-4),
                         obs_horizon=10, n_bins=32, n_layers=4, width=256, heads=4),
        "diffusion": DiffusionConfig(encoder=EncoderConfig(width=32, **_ROBUST), train=TrainConfig(steps=5_000, batch_size=64,
                                                                                         lr=3e-4),
                                     down_dims=(128, 256, 512)),
    },
    "paper": {"bet": BeTConfig(encoder=EncoderConfig(**_ROBUST), train=TrainConfig(steps=100_000)),
              "diffusion": DiffusionConfig(encoder=EncoderConfig(**_ROBUST), train=TrainConfig(steps=100_000))},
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


def with_augment(cfg: PolicyConfig, augment, color_jitter: float | None = None,
                 shift_pad: int | None = None) -> PolicyConfig:
    """``cfg`` with other training-time image augmentations (names of ``AUGMENTATIONS``; checked here)."""
    enc = cfg.encoder
    kw = {"augment": tuple(augment)}
    if color_jitter is not None:
        kw["color_jitter"] = float(color_jitter)
    elif "color" in kw["augment"] and not enc.color_jitter > 0:
        kw["color_jitter"] = _ROBUST["color_jitter"]
    if shift_pad is not None:
        kw["shift_pad"] = int(shift_pad)
    return dataclasses.replace(cfg, encoder=dataclasses.replace(enc, **kw))


def config_from_dict(d: dict) -> PolicyConfig:
    d = dict(d)
    algo = d.get("algo")
    cls = {"bet": BeTConfig, "diffusion": DiffusionConfig}.get(algo)
    if cls is None:
        raise InputError(f"policy config names unknown algorithm {algo!r}")
    e = _tuplify(d.pop("encoder"))
    if "augment" not in e:  # checkpoints from before the named augmentations: the crop, and colour if it was on
        e["augment"] = ("crop", "color") if e.get("color_jitter", 0.0) > 0 else ("crop",)
    enc = EncoderConfig(**e)
    train = TrainConfig(**d.pop("train"))
    return cls(encoder=enc, train=train, **_tuplify(d))


__all__ = ["ALGOS", "ACTION_DIM", "AUGMENTATIONS", "LOWDIM_KEYS", "EncoderConfig", "TrainConfig", "BeTConfig", "DiffusionConfig",
           "PolicyConfig", "preset", "with_steps", "with_augment", "config_to_dict", "config_from_dict"]
