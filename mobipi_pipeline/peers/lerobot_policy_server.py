"""A LeRobot 0.4.4 policy (a ``pretrained_model`` folder of ``lerobot-train``: ACT, Diffusion, ...) served to this
project from LeRobot's own environment.

    <lerobot environment>/bin/python -m mobipi_pipeline.peers.lerobot_policy_server PRETRAINED_MODEL [--device cpu]
                                                                                          [--threads 1]

The policy is LeRobot's own, loaded as ``lerobot-eval`` loads it: its class by the config's ``type``
(``get_policy_class``, ``from_pretrained``), and its pre- and post-processor pipelines from the same folder
(``make_pre_post_processors``: batching, device, the normalisers with the training set's statistics, the
action's unnormaliser). An observation comes in as ``lerobot-eval``'s ``preprocess_observation`` hands one to the
pipeline: ``observation.images.<camera>`` (1, 3, H, W) float in [0, 1], ``observation.state`` (1, D), the task's
language string as ``task``. ``select_action`` keeps the policy's own queues (ACT's action chunk, Diffusion's
observation history). Requests and the loop: ``peers/serve.py``; ``reset`` (``seed``: torch's generator, which
Diffusion's noise is drawn from; ``language``), ``act`` (``obs``: those keys as numpy) -> ``action``, ``tokens``
(``camera``, ``images`` (B, H, W, 3) uint8) -> the vision backbone's feature map as (B, 1 + h*w, C) tokens.
"""

from __future__ import annotations

import sys

import numpy as np

from mobipi_pipeline.peers.serve import server_main, with_mean_token

IMAGES = "observation.images."


class LerobotServer:
    def __init__(self, path: str, device: str = "cpu", threads: int = 1):
        import torch

        torch.set_num_threads(max(1, int(threads)))
        import lerobot
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        self.torch = torch
        cfg = PreTrainedConfig.from_pretrained(path)
        cfg.device = device
        self.policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg).to(device).eval()
        self.pre, self.post = make_pre_post_processors(
            policy_cfg=cfg, pretrained_path=path, preprocessor_overrides={"device_processor": {"device": device}})
        self.language = ""
        self.keys = list(cfg.input_features)
        self.cameras = [k[len(IMAGES):] for k in self.keys if k.startswith(IMAGES)]
        channels = {}
        for c in self.cameras:
            shape = cfg.input_features[IMAGES + c].shape
            channels[c] = int(self._backbone(c, torch.zeros(1, *shape)).shape[1])
        self.info = {"lerobot": lerobot.__version__, "type": cfg.type, "encoder_channels": channels}

    def _backbone(self, camera: str, x):
        """The policy's vision backbone on normalised, cropped (B, 3, H, W) images: its feature map."""
        model = self.policy
        if hasattr(model, "diffusion"):
            enc = model.diffusion.rgb_encoder
            if isinstance(enc, self.torch.nn.ModuleList):
                enc = enc[self.cameras.index(camera)]
            if getattr(enc, "resize", None) is not None:
                x = enc.resize(x)
            if enc.do_crop:
                x = enc.center_crop(x)
            return enc.backbone(x)
        if hasattr(model, "model") and hasattr(model.model, "backbone"):  # ACT
            return model.model.backbone(x)["feature_map"]
        raise KeyError(f"no vision backbone known for a {type(model).__name__}")

    def op_reset(self, seed: int, language: str = "") -> dict:
        self.torch.manual_seed(int(seed))
        self.policy.reset()
        self.pre.reset()
        self.post.reset()
        self.language = language
        return {}

    def _batch(self, obs: dict) -> dict:
        torch = self.torch
        batch = {}
        for k in self.keys:
            if k not in obs:
                raise KeyError(f"the observation lacks {k}")
            v = torch.as_tensor(np.asarray(obs[k]))
            if k.startswith(IMAGES):  # (H, W, 3) uint8 -> (1, 3, H, W) in [0, 1], as lerobot-eval's
                v = v.permute(2, 0, 1).float().div(255.0)
            batch[k] = v.float()[None]
        batch["task"] = [self.language]
        return self.pre(batch)

    def op_act(self, obs: dict) -> dict:
        with self.torch.inference_mode():
            action = self.post(self.policy.select_action(self._batch(obs)))
        return {"action": action.reshape(-1).double().cpu().numpy()}

    def op_tokens(self, camera: str, images: np.ndarray) -> dict:
        torch = self.torch
        key = IMAGES + camera
        if camera not in self.cameras:
            raise KeyError(f"the policy reads no camera {camera!r} (it reads {', '.join(self.cameras)})")
        x = torch.as_tensor(np.asarray(images)).permute(0, 3, 1, 2).float().div(255.0)
        with torch.inference_mode():
            # the preprocessor's normaliser on this camera alone (the other features as zeros)
            batch = {k: torch.zeros(len(x), *self.policy.config.input_features[k].shape) for k in self.keys}
            batch[key] = x
            batch["task"] = [self.language] * len(x)
            f = self._backbone(camera, self.pre(batch)[key])
            out = with_mean_token(f)
        return {"tokens": out}


def main(argv=None) -> int:
    return server_main(LerobotServer, "mobipi_pipeline.peers.lerobot_policy_server", argv)


if __name__ == "__main__":
    sys.exit(main())
