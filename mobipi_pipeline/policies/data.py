"""Training data for policies: a demo dataset held in memory, and observation/action windows sampled from it.

Frames are indexed globally; ``episode_of[i]`` and ``starts``/``ends`` give each frame's episode. Windows that
run off an episode repeat its first (observations) or last (actions) frame, as Diffusion Policy pads.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import torch

from mobipi_pipeline.errors import InputError
from mobipi_pipeline.policies.config import LOWDIM_KEYS
from mobipi_pipeline.sim.geometry import hemisphere_quat

KNOBS = 6


def condition_vector(task: str, episode_info: dict) -> np.ndarray:
    """The task condition: the stove's chosen knob one-hot (the language string's only content); zeros else."""
    v = np.zeros(KNOBS, np.float32)
    if task == "turn_on_stove" and "knob" in episode_info:
        v[int(episode_info["knob"])] = 1.0
    return v


def lowdim_vector(obs: dict[str, np.ndarray], condition: np.ndarray, hemisphere: bool = True) -> np.ndarray:
    """(..., 15): end-effector position (3) and quaternion (4) in the base frame, gripper (2), condition (6).
    ``hemisphere``: the quaternion's sign from ``hemisphere_quat`` (off only for checkpoints trained on the
    recorded signs: format ``mobipi-policy/1``)."""
    parts = [np.asarray(obs[k], np.float32) for k in LOWDIM_KEYS]
    if hemisphere:
        i = LOWDIM_KEYS.index("robot0_eef_quat_base")
        parts[i] = hemisphere_quat(parts[i])
    lead = parts[0].shape[:-1]
    return np.concatenate(parts + [np.broadcast_to(condition, lead + condition.shape)], -1)


@dataclass
class TrainingData:
    task: str
    images: dict[str, np.ndarray]   # camera -> (N, H, W, 3) uint8
    lowdim: np.ndarray              # (N, 15) float32, raw
    actions: np.ndarray             # (N, 7) float32; (N, 10) for mobile demos (arm + base)
    starts: np.ndarray              # (E,) first frame of each episode
    ends: np.ndarray                # (E,) one past the last frame
    demo_names: list[str]
    source: str

    @property
    def num_frames(self) -> int:
        return len(self.actions)

    def episode_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        ep = np.repeat(np.arange(len(self.starts)), self.ends - self.starts)
        return self.starts[ep], self.ends[ep]


def load_training_data(path, cameras, mask: str | None = "train", max_demos: int | None = None) -> TrainingData:
    """Read a demo dataset (validated) into memory: only the given cameras, low-dim keys and actions."""
    from mobipi_pipeline.demos.dataset import DemoDataset

    with DemoDataset(path) as ds:
        task = ds.task
        names = ds.demo_names
        if mask is not None:
            try:
                masked = ds.mask(mask)
                names = [n for n in names if n in set(masked)] or names
            except InputError:
                pass
        if max_demos is not None:
            names = names[:max_demos]
        imgs = {c: [] for c in cameras}
        low, act, starts, ends = [], [], [], []
        n = 0
        for name in names:
            g = ds.data[name]
            for c in cameras:
                key = f"{c}_image"
                if key not in g["obs"]:
                    raise InputError(f"dataset {path}: {name} has no camera {c!r} (obs/{key})")
                imgs[c].append(g["obs"][key][()])
            info = json.loads(g.attrs.get("episode_info", "{}"))  # attrs only: no second read of the arrays
            obs = {k: g["obs"][k][()] for k in LOWDIM_KEYS}
            low.append(lowdim_vector(obs, condition_vector(task, info)))
            a = g["actions"][()].astype(np.float32)
            act.append(a)
            starts.append(n)
            n += len(a)
            ends.append(n)
    return TrainingData(task=task, images={c: np.concatenate(v) for c, v in imgs.items()},
                        lowdim=np.concatenate(low), actions=np.concatenate(act), starts=np.asarray(starts),
                        ends=np.asarray(ends), demo_names=list(names), source=str(path))


class WindowSampler:
    """Random minibatches of (observation window, action window) index arrays, on the training device."""

    def __init__(self, data: TrainingData, obs_horizon: int, action_horizon: int, action_offset: int,
                 device: torch.device, seed: int):
        self.To, self.Ta, self.offset = obs_horizon, action_horizon, action_offset
        s, e = data.episode_bounds()
        self.start = torch.as_tensor(s, device=device)
        self.end = torch.as_tensor(e, device=device)
        self.N = data.num_frames
        self.device = device
        self.gen = torch.Generator(device=device)
        self.gen.manual_seed(int(seed))

    def sample(self, batch: int):
        """obs_idx (B, To), act_idx (B, Ta), act_valid (B, Ta) bool (False where the window ran off the start)."""
        i = torch.randint(0, self.N, (batch,), device=self.device, generator=self.gen)
        s, e = self.start[i, None], self.end[i, None]
        o = i[:, None] - self.To + 1 + torch.arange(self.To, device=self.device)
        a = i[:, None] + self.offset + torch.arange(self.Ta, device=self.device)
        valid = a >= s
        return o.clamp(min=s, max=e - 1), a.clamp(min=s, max=e - 1), valid
