"""A robomimic 0.3.0 policy checkpoint served to this project from robomimic's own environment.

    <robomimic environment>/bin/python -m mobipi_pipeline.peers.robomimic_policy_server MODEL.pth [--device cpu]
                                                                                           [--threads 1]

The project's rollouts run in its own environment, where robomimic cannot be imported (its torchvision and the
project's torch do not load together, ``scripts/setup.sh``); ``policies/robomimic.py`` starts this server and
talks to it over its stdin and stdout (``peers/wire.py``). Everything robomimic prints goes to stderr. The policy
is robomimic's own: ``FileUtils.policy_from_checkpoint`` builds it (algorithm, observation keys and encoders,
GMM heads, RNN state), observations are processed by robomimic's ``ObsUtils.process_obs`` and frames stacked as
robomimic's ``FrameStackWrapper`` stacks them for a rollout (the first frame repeated at a reset).

Requests (dicts with ``op``): ``reset`` (``seed``: seeds torch's generator, which robomimic's GMM and Gaussian
heads sample from, and starts robomimic's episode), ``act`` (``obs``: one observation, the demos' keys and image
orientation) -> ``action``, ``tokens`` (``camera``, ``images`` (B, H, W, 3) uint8) -> the image encoder's backbone
feature map as (B, 1 + h*w, C) tokens (their mean first), ``close`` (the loop: ``peers/serve.py``).
"""

from __future__ import annotations

import json
import sys
from collections import deque

import numpy as np

from mobipi_pipeline.peers.serve import server_main, with_mean_token


class RobomimicServer:
    def __init__(self, path: str, device: str = "cpu", threads: int = 1):
        import torch

        from mobipi_pipeline.peers.robomimic_train import _mujoco_py_for_robomimic

        torch.set_num_threads(max(1, int(threads)))
        _mujoco_py_for_robomimic()  # (robomimic's env utils import it; no env is built here)
        import robomimic
        import robomimic.utils.file_utils as FileUtils
        import robomimic.utils.obs_utils as ObsUtils
        from robomimic.models.obs_nets import ObservationEncoder

        self.torch, self.ObsUtils = torch, ObsUtils
        self.device = torch.device(device)
        self.policy, ckpt = FileUtils.policy_from_checkpoint(device=self.device, ckpt_path=path)
        cfg = json.loads(ckpt["config"])
        shape = ckpt["shape_metadata"]
        self.keys = list(shape["all_obs_keys"])
        self.frame_stack = int(cfg["train"].get("frame_stack", 1))
        self.encoder = next((m for m in self.policy.policy.nets.modules() if isinstance(m, ObservationEncoder)),
                            None)
        rgb = [k for k in self.keys if ObsUtils.key_is_obs_modality(key=k, obs_modality="rgb")]
        self.history: dict[str, deque] | None = None
        channels = {}
        for k in rgb:
            net = self.encoder.obs_nets[k] if self.encoder is not None else None
            backbone = getattr(net, "backbone", None)
            if backbone is not None:  # by camera
                channels[k[: -len("_image")]] = int(backbone.output_shape(list(shape["all_shapes"][k]))[0])
        self.info = {"robomimic": robomimic.__version__, "algo_name": ckpt["algo_name"],
                     "env_metadata": ckpt.get("env_metadata", {}), "obs_keys": self.keys, "rgb_keys": rgb,
                     "shapes": {k: list(v) for k, v in shape["all_shapes"].items()}, "ac_dim": int(shape["ac_dim"]),
                     "frame_stack": self.frame_stack, "seq_length": int(cfg["train"].get("seq_length", 1)),
                     "encoder_channels": channels}

    def op_reset(self, seed: int) -> dict:
        self.torch.manual_seed(int(seed))
        self.policy.start_episode()
        self.history = None
        return {}

    def op_act(self, obs: dict) -> dict:
        missing = [k for k in self.keys if k not in obs]
        if missing:
            raise KeyError(f"the observation lacks {', '.join(missing)}")
        ob = {k: self.ObsUtils.process_obs(obs=np.asarray(obs[k]), obs_key=k) for k in self.keys}
        if self.frame_stack > 1:
            if self.history is None:  # robomimic's FrameStackWrapper at a reset: the first frame, repeated
                self.history = {k: deque([v] * self.frame_stack, maxlen=self.frame_stack) for k, v in ob.items()}
            else:
                for k, v in ob.items():
                    self.history[k].append(v)
            ob = {k: np.stack(list(h)) for k, h in self.history.items()}
        with self.torch.no_grad():
            action = self.policy(ob)
        return {"action": np.asarray(action, np.float64)}

    def op_tokens(self, camera: str, images: np.ndarray) -> dict:
        torch = self.torch
        if camera not in self.info["encoder_channels"]:
            raise KeyError(f"no convolutional image encoder for camera {camera!r} (encoded: "
                           f"{', '.join(self.info['encoder_channels']) or 'none'})")
        key = f"{camera}_image"
        x = torch.as_tensor(self.ObsUtils.process_obs(obs=np.asarray(images), obs_key=key)).float().to(self.device)
        with torch.no_grad():
            rnd = self.encoder.obs_randomizers[key]
            if rnd is not None:
                x = rnd.forward_in(x)  # eval mode: robomimic's test-time crop
            f = self.encoder.obs_nets[key].backbone(x)  # (B, C, h, w)
            out = with_mean_token(f)
        return {"tokens": out}


def main(argv=None) -> int:
    return server_main(RobomimicServer, "mobipi_pipeline.peers.robomimic_policy_server", argv)


if __name__ == "__main__":
    sys.exit(main())
