"""Closed-loop use of a policy: keeps the feature history (each frame is encoded once) and the queue of
planned actions; ``act(obs)`` returns the next 7-D arm action. Seeded per episode, so a rollout is
reproducible."""

from __future__ import annotations

from collections import deque

import numpy as np
import torch

from mobipi_pipeline.policies.data import condition_vector, lowdim_vector


def runner_for(policy, device: str | torch.device = "cpu"):
    """The closed-loop runner of a loaded policy: the project's own (``PolicyRunner``), or the one another
    library's policy brings (``policy.runner()``: a robomimic policy's)."""
    if hasattr(policy, "runner"):
        return policy.runner()
    return PolicyRunner(policy, device)


class PolicyRunner:
    def __init__(self, policy, device: str | torch.device = "cpu"):
        self.policy = policy.eval()
        self.device = torch.device(device)
        self.feats: deque = deque(maxlen=policy.obs_horizon)
        self.queue: deque = deque()
        self.gen = torch.Generator()
        self.condition = np.zeros(6, np.float32)

    def reset(self, seed: int, episode_info: dict | None = None) -> None:
        self.feats.clear()
        self.queue.clear()
        self.gen.manual_seed(int(seed))
        self.condition = condition_vector(self.policy.task, episode_info or {})

    @torch.no_grad()
    def _encode(self, obs: dict[str, np.ndarray]) -> torch.Tensor:
        images = {c: torch.as_tensor(np.ascontiguousarray(obs[f"{c}_image"]))[None].to(self.device)
                  for c in self.policy.cameras}
        low = lowdim_vector(obs, self.condition, hemisphere=self.policy.hemisphere_quat)
        low = torch.as_tensor(low)[None].to(self.device)
        return self.policy.encode(images, low)[0]

    def needs_observation(self) -> bool:
        """Whether the next ``act`` reads its observation. A policy that plans action chunks re-plans from the
        last ``obs_horizon`` frames only, so the frame of a step with ``obs_horizon`` or more planned actions still
        ahead is never read: a Diffusion policy executing 8 actions a plan from 2 frames reads 2 steps in 8. A
        rollout skips rendering those steps (``act(None)``) and acts the same to the bit."""
        return len(self.queue) < self.policy.obs_horizon

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray] | None) -> np.ndarray:
        """The next action; ``obs`` may be ``None`` where ``needs_observation()`` is false."""
        if obs is None:
            if self.needs_observation():
                raise ValueError("this step's observation is read by the next plan: pass it")
            self.feats.append(None)  # leaves the history before the next plan reads it
            return np.asarray(self.queue.popleft(), np.float64)
        f = self._encode(obs)
        if not self.feats:
            for _ in range(self.policy.obs_horizon - 1):
                self.feats.append(f)  # pad the history with the first frame, as in training
        self.feats.append(f)
        if not self.queue:
            chunk = self.policy.predict(torch.stack(list(self.feats))[None], self.gen)[0].cpu().numpy()
            self.queue.extend(chunk[: self.policy.n_action_steps])
        return np.asarray(self.queue.popleft(), np.float64)
